"""``loadid observability``: did the motion excite every parameter?"""

from __future__ import annotations

import math
from typing import Any

import click

from ..estimators.base import make_problem
from ..identifiability import DEFAULT_THRESHOLD
from ..io import load, load_mapping
from ..observability import SCALINGS, analyze, check_excitation, excitation_series
from ._common import (
    FINITE,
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
    offsets_option,
    output_option,
    run_guarded,
    segment_option,
    write_text_atomic,
)

__all__ = ["observability"]

_POSITIVE = POSITIVE


def _fmt(x: float) -> str:
    return "inf" if not math.isfinite(x) else f"{x:.4g}"


def format_observability(d: dict[str, Any], source: str, series: dict[str, Any] | None) -> str:
    """The readable report of ``loadid observability`` from its JSON dictionary."""
    t0, t1 = d["t_span"]
    lines = [
        f"observability of {source}: model {d['model']} "
        f"({'with' if d['offsets'] else 'without'} offsets), {d['scaling']} scaling",
        f"  samples M = {d['n_samples']} ({t0:.6g} to {t1:.6g} s), rows {d['n_rows']}, "
        f"parameters L = {d['n_parameters']}, rank {d['rank']}"
        + (f" (structural {d['structural_rank']}; the noise hides the rest)"
           if d["structural_rank"] != d["rank"] else ""),
        f"  sigma_max = {_fmt(d['sigma_max'])}   sigma_min = {_fmt(d['sigma_min'])}   "
        f"condition number = {_fmt(d['condition_number'])}",
        f"  observability index O = {_fmt(d['O'])}",
        "  singular values: " + " ".join(_fmt(s) for s in d["singular_values"]),
    ]
    if d["unobservable"]:
        lines.append("  unobservable: " + ", ".join(d["unobservable"]))
        for c in d["unobservable_combinations"]:
            lines.append(f"    cannot be told apart: {c['expression']}")
        for c in d["identifiable_combinations"]:
            lines.append(f"    still determined: {c['expression']}")
    else:
        lines.append("  unobservable: none")
    if series is not None:
        n = len(series["O"])
        full = sum(1 for r in series["rank"] if r == d["n_parameters"])
        lines.append(
            f"  windows of {series['window']:.4g} s every {series['step']:.4g} s: {n}, "
            f"{full} of full rank")
        if n:
            lines.append(
                f"    lambda_min from {_fmt(min(series['lambda_min']))} to "
                f"{_fmt(max(series['lambda_min']))}, O from {_fmt(min(series['O']))} to "
                f"{_fmt(max(series['O']))}")
    return "\n".join(lines)


@click.command("observability")
@click.argument("log", type=click.Path(exists=True))
@load_options
@model_option
@offsets_option
@segment_option
@click.option("--poses/--no-poses", default=None,
              help="The log is a static pose set: average the samples of each held pose into "
                   "one [default: recognised by itself].")
@click.option("--scaling", type=click.Choice(SCALINGS), default="raw", show_default=True,
              help="raw: SI units, as in the report; normalized: columns equilibrated "
                   "(unit-independent O and condition number).")
@click.option("--window", type=_POSITIVE, default=None, metavar="T",
              help="Also compute the persistent-excitation series over windows of T s.")
@click.option("--step", type=_POSITIVE, default=None, metavar="S",
              help="Shift between windows (s) [default: T/2].")
@click.option("--series", type=click.Path(dir_okay=False), default=None, metavar="FILE.csv",
              help="Write the window series (t_start, t_end, lambda_min, O, ...) to FILE.csv.")
@click.option("--require-O", "require_o", type=FINITE, default=None, metavar="X",
              help="Exit with code 3 when O is below X.")
@click.option("--require-sigma-min", type=FINITE, default=None, metavar="X",
              help="Exit with code 3 when the smallest singular value is below X.")
@derivative_options
@click.option("--threshold", type=_POSITIVE, default=DEFAULT_THRESHOLD, show_default=True,
              help="As for loadid estimate: a parameter is reported when its standard "
                   "error is at most this fraction of its physical scale.")
@json_option
@output_option
@run_guarded
def observability(  # noqa: PLR0913 - click passes one parameter per option
    log, mapping, reference, gravity, drop_nan, model, offsets, segment, poses,
    scaling, window, step, series, require_o, require_sigma_min, sg_window,
    sg_order, threshold, as_json, output):
    """Singular values, observability index O and unobservable parameters of LOG.

    O = (σ₁⋯σ_L)^(1/L)/√M of the stacked regressor (report, 2.23); it is 0 when some
    direction is not excited. The unobservable parameters are judged against the noise,
    as loadid estimate does. With --window, the persistent-excitation condition (2.17) is
    evaluated over sliding windows.

    \b
    Examples:
      loadid observability run.csv
      loadid observability run.csv --model stacked --scaling normalized --json
      loadid observability run.csv --window 5 --series pe.csv
      loadid observability run.csv --require-O 0.5   # exit code 3 if not exciting
    """
    if (step is not None or series is not None) and window is None:
        raise click.UsageError("--step and --series need --window")
    check_outputs([output, series], inputs=[log, mapping])
    m = load_mapping(mapping)
    rec = load(log, m, reference=reference, gravity=gravity, drop_nan=drop_nan)
    settings = derivative_settings(m, sg_window, sg_order)
    problem = make_problem(rec, model=model, offsets=offsets, segment=segment, poses=poses,
                           derivative=settings)
    obs = analyze(problem, scaling=scaling, threshold=threshold)
    result = obs.to_dict()
    ser = None
    if window is not None:
        es = excitation_series(problem, window, step, scaling=scaling,
                               column_scale_=obs.column_scale)
        ser = es.to_dict()
        if series is not None:
            write_text_atomic(series, es.to_csv())
        result["excitation_series"] = ser
    text = dumps(result) if as_json else format_observability(result, str(log), ser)
    emit(text, output)
    echo_warnings(result["warnings"])
    check_excitation(obs, require_O=require_o, require_sigma_min=require_sigma_min,
                     source=str(log))

