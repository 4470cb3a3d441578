"""``loadid estimate``: what is this payload, and how sure are we?"""

from __future__ import annotations

import click

from ..estimators.base import make_problem
from ..estimators.batch import BatchLeastSquares
from ..frames import DerivativeSettings
from ..io import load, load_mapping
from ._common import (
    dumps,
    emit,
    json_option,
    load_options,
    model_option,
    offsets_option,
    output_option,
    run_guarded,
    segment_option,
)
from ._format import format_estimate

__all__ = ["estimate"]


@click.command()
@click.argument("log", type=click.Path(exists=True))
@load_options
@model_option
@offsets_option
@segment_option
@click.option("--sg-window", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Savitzky–Golay window (s) for accelerations derived from the twist "
                   "[default: mapping file, else 0.05].")
@click.option("--sg-order", type=click.IntRange(1, 6), default=None,
              help="Savitzky–Golay polynomial order [default: mapping file, else 3].")
@click.option("--threshold", type=click.FloatRange(min=0, min_open=True), default=1.0,
              show_default=True,
              help="A direction is unobservable when its standard error exceeds this "
                   "fraction of the parameter's physical scale.")
@json_option
@output_option
@run_guarded
def estimate(log, mapping, reference, gravity, drop_nan, model, offsets, segment, sg_window,
             sg_order, threshold, as_json, output):
    """Estimate the payload's inertial parameters and the sensor offsets from LOG.

    LOG is a CSV log in the canonical format (see the README), an MCAP file or a folder of
    per-topic CSV exports. The inertia is about the reference sensor's origin and, for the
    centre-of-mass quantities, about the centre of mass, in the reference sensor's axes.
    Parameters the data cannot determine are reported as unobservable.

    \b
    Examples:
      loadid estimate data/thesis-sim.csv
      loadid estimate run.csv --model stacked --segment 50: --json -o est.json
      loadid estimate run.mcap --map robot.toml --reference left
    """
    m = load_mapping(mapping)
    rec = load(log, m, reference=reference, gravity=gravity, drop_nan=drop_nan)
    settings = DerivativeSettings(
        window=sg_window if sg_window is not None else m.derivative.window,
        order=sg_order if sg_order is not None else m.derivative.order,
    )
    problem = make_problem(rec, model=model, offsets=offsets, segment=segment,
                           derivative=settings)
    result = BatchLeastSquares(threshold=threshold).fit(problem).to_dict()
    text = dumps(result) if as_json else format_estimate(result, str(log))
    emit(text, output)
    if not as_json or output:
        for w in result["warnings"]:
            click.echo(f"warning: {w}", err=True)
