"""``loadid inspect``: which streams does this log hold, at what rates, with which gaps?"""

from __future__ import annotations

import click

from ..io.inspect import format_inspection, inspect_log
from ._common import dumps, emit, json_option, map_option, output_option, run_guarded

__all__ = ["inspect"]


@click.command()
@click.argument("log", type=click.Path(exists=True))
@map_option
@json_option
@output_option
@run_guarded
def inspect(log, mapping, as_json, output):
    """List the streams of LOG: topic or column group, type, message count, rate (median and
    jitter), time span, gaps, and the arms detected.

    LOG is an MCAP file, a CSV log (canonical or PlotJuggler export) or a folder of
    ``ros2 topic echo --csv`` files. Run it before writing a --map file.

    \b
    Examples:
      loadid inspect run.mcap
      loadid inspect run.mcap --json -o streams.json
      loadid inspect echo_folder/
    """
    result = inspect_log(log, mapping)
    emit(dumps(result.to_dict()) if as_json else format_inspection(result), output)
