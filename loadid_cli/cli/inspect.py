"""``loadid inspect``: which streams does this log hold, at what rates, with which gaps?"""

from __future__ import annotations

import click

from ..io.inspect import format_inspection, inspect_log, suggest_mapping
from ._common import (
    check_outputs,
    dumps,
    echo_warnings,
    emit,
    json_option,
    map_option,
    output_option,
    run_guarded,
)

__all__ = ["inspect"]


@click.command()
@click.argument("log", type=click.Path(exists=True))
@map_option
@json_option
@click.option("--suggest-map", "suggest", is_flag=True,
              help="Print a proposed --map file (TOML) for the topics found, instead of the "
                   "table.")
@output_option
@run_guarded
def inspect(log, mapping, as_json, suggest, output):
    """List the streams of LOG: topic or column group, type, message count, rate (median and
    jitter), time span, gaps, and the arms detected.

    LOG is an MCAP file, a rosbag2 bag folder (MCAP or sqlite3, split or not), a ROS 1 bag, a
    CSV log (canonical or PlotJuggler export) or a folder of ``ros2 topic echo --csv`` files.
    It also prints the tree of ``/tf`` and ``/tf_static`` links. Warnings go to stderr. Run it
    before writing a --map file.

    \b
    Examples:
      loadid inspect run.mcap
      loadid inspect run.mcap --json -o streams.json
      loadid inspect echo_folder/
      loadid inspect bag/ --suggest-map -o map.toml
    """
    check_outputs([output], inputs=[log, mapping])
    result = inspect_log(log, mapping)
    if suggest:
        text = suggest_mapping(result)
    else:
        text = dumps(result.to_dict()) if as_json else format_inspection(result)
    emit(text, output)
    echo_warnings(result.warnings)
