"""``loadid validate``: does an estimate predict a log it was not fitted on?"""

from __future__ import annotations

from typing import Any

import click
import numpy as np

from ..compensate import ignored_reference, read_parameters
from ..errors import ValidationFailed
from ..io import load, load_mapping
from ..validate import RATIO_LIMIT, validate_recording
from ._common import (
    POSITIVE,
    check_outputs,
    derivative_options,
    derivative_settings,
    dumps,
    echo_warnings,
    emit,
    json_option,
    load_options,
    model_option,
    output_option,
    params_option,
    run_guarded,
    segment_option,
)

__all__ = ["validate", "format_validation", "format_holdout"]


def _rows(d: dict[str, Any]) -> list[str]:
    lines = [f"  {'axis':<12}{'residual RMS':>14}{'noise std':>12}{'ratio':>8}"
             f"{'var. explained':>16}{'motion R²':>11}"]
    for name, rms in d["residual_rms"].items():
        ve = d["variance_explained"][name]
        ve_s = "n/a" if ve is None or not np.isfinite(ve) else f"{ve:.5f}"
        r2 = d["motion_r2"][name]
        r2_s = "n/a" if r2 is None or not np.isfinite(r2) else f"{r2:.3f}"
        lines.append(f"  {name:<12}{rms:>14.4g}{d['noise_std'][name]:>12.4g}"
                     f"{d['ratio'][name]:>8.2f}{ve_s:>16}{r2_s:>11}")
    return lines


def format_validation(d: dict[str, Any]) -> str:
    """The text output of ``loadid validate``."""
    a, b = d["t_span"]
    lines = [f"validation of {d['params']} on {d['source']} ({d['model']} model, "
             f"{d['n_samples']} samples, {a:g} to {b:g} s)", *_rows(d)]
    if d["flags"]:
        lines.append("  misfit:")
        lines += [f"    {f}" for f in d["flags"]]
    else:
        lines.append(f"  no misfit: every ratio ≤ {d['ratio_limit']:g} and no residual follows "
                     "the motion")
    return "\n".join(lines)


def format_holdout(d: dict[str, Any]) -> str:
    """The held-out lines that ``loadid estimate --holdout F`` prints after the estimate."""
    head = (f"held out: {100 * d['fraction']:g} % of the log in {d['blocks']} contiguous "
            "blocks (the estimate above is fitted on the rest)")
    if not d["available"]:
        return f"{head}\n  not checked: {d['reason']}"
    lines = [head + f", {d['n_samples']} samples", *_rows(d)]
    lines += [f"  misfit: {f}" for f in d["flags"]] or ["  no misfit on the held-out samples"]
    return "\n".join(lines)


@click.command()
@click.argument("log", type=click.Path(exists=True))
@params_option
@load_options
@model_option
@segment_option
@derivative_options
@click.option("--require-ratio", type=POSITIVE, default=None, metavar="X",
              help="Exit with code 3 when an axis' residual RMS / noise ratio exceeds X.")
@click.option("--fill-unobservable/--no-fill-unobservable", default=True, show_default=True,
              help="Predict with unobservable (null) parameters set from the identifiable "
                   "combinations (with a warning), or fail.")
@json_option
@output_option
@run_guarded
def validate(log, params_path, mapping, reference, gravity, drop_nan, model, segment,
             sg_window, sg_order, require_ratio, fill_unobservable, as_json, output):
    """Predict the wrench of LOG from an estimate and compare it with the measurement.

    Use a log (or --segment) that the estimate was not fitted on. Per axis: the residual
    RMS, the noise level (third differences of the measurement), their ratio (near 1 when
    only noise is left), the variance explained, and the share of the residual variance
    that follows the motion (R² on the kinematic signals). A ratio above 1.5, or a residual
    that follows the motion, is flagged as a misfit.

    \b
    Examples:
      loadid estimate run.csv --segment :15 --json -o first.json
      loadid validate run.csv --params first.json --segment 15:
      loadid validate other_run.mcap --params report/results.json --require-ratio 1.5
    """
    check_outputs([output], inputs=[log, params_path, mapping])
    params = read_parameters(params_path)
    m = load_mapping(mapping)
    rec = load(log, m, reference=reference, gravity=gravity, drop_nan=drop_nan)
    settings = derivative_settings(m, sg_window, sg_order)
    index = None
    if segment is not None:
        a, b = segment
        index = np.flatnonzero((rec.t >= a) & (rec.t < b))
    val = validate_recording(rec, params, model=model, index=index, derivative=settings,
                             ratio_limit=RATIO_LIMIT if require_ratio is None else require_ratio,
                             fill_unobservable=fill_unobservable)
    d = val.to_dict()
    d["warnings"] = ignored_reference(params, reference) + d["warnings"]
    emit(dumps(d) if as_json else format_validation(d), output)
    echo_warnings(d["warnings"])
    if require_ratio is not None:
        bad = val.exceeding(require_ratio)
        if bad:
            worst = max(bad, key=lambda n: d["ratio"][n])
            raise ValidationFailed(
                f"{log}: residual/noise ratio of {', '.join(bad)} exceeds --require-ratio "
                f"{require_ratio:g} (worst {worst}: {d['ratio'][worst]:.2f})")
