"""``loadid report``: an experiment report (HTML, figures, JSON, URDF) from a log."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from ..errors import DataFormatError
from ..estimators.sequences import Tolerances, parse_sequence
from ..io import load, load_mapping
from ..report import ReportSettings, build_report, write_report
from ._common import (
    derivative_options,
    derivative_settings,
    load_options,
    model_option,
    offsets_option,
    run_guarded,
    segment_option,
)

__all__ = ["report"]


class _SequenceType(click.ParamType):
    """``NAME=START:END`` in seconds; either end may be empty (``dynamic=50:``)."""

    name = "NAME=A:B"

    def convert(self, value: Any, param: Any, ctx: Any) -> tuple[str, float, float]:
        if isinstance(value, tuple):
            return value
        try:
            seq = parse_sequence(str(value))
        except ValueError as err:
            self.fail(str(err), param, ctx)
        return (seq.name, seq.start, seq.end)


def _check_tolerances(ctx: Any, param: Any, value: str | None) -> str | None:
    try:
        Tolerances.parse(value)
    except ValueError as err:
        raise click.BadParameter(str(err)) from err
    return value


def _read_truth(path: str) -> dict:
    try:
        truth = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DataFormatError(f"{path}: not a JSON file ({err}); expected the true "
                              "parameters with the keys of loadid estimate --json") from err
    if not isinstance(truth, dict) or "mass" not in truth:
        raise DataFormatError(f"{path}: key 'mass' missing; expected the true parameters with "
                              "the keys of loadid estimate --json (mass, com, inertia_com, "
                              "offsets)")
    truth["_source"] = str(path)
    return truth


class _Bar:
    """A progress bar on stderr, drawn only on a terminal."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self.last = ""

    def __call__(self, stage: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        width = 24
        fill = int(width * done / max(total, 1))
        line = f"\r{stage:<18} [{'#' * fill}{'.' * (width - fill)}] {done}/{total}"
        click.echo(line.ljust(len(self.last)), err=True, nl=False)
        self.last = line

    def close(self) -> None:
        if self.enabled and self.last:
            click.echo("\r" + " " * len(self.last) + "\r", err=True, nl=False)


@click.command()
@click.argument("log", type=click.Path(exists=True))
@load_options
@model_option
@offsets_option
@segment_option
@click.option("--truth", type=click.Path(exists=True, dir_okay=False), default=None,
              help="True parameters (JSON with the keys of loadid estimate --json, e.g. a "
                   "simulator's *.truth.json): adds true values, errors and dashed lines.")
@click.option("--sequence", "sequences", type=_SequenceType(), multiple=True,
              help="Identify NAME=START:END (s) on its own, e.g. --sequence static=0:50 "
                   "--sequence dynamic=50: (repeatable); boundaries are marked in the figures.")
@click.option("--lambda", "forgetting", type=click.FloatRange(0, 1, min_open=True),
              default=1.0, show_default=True,
              help="RLS forgetting factor of the convergence figures (per sample).")
@click.option("--memory", type=click.FloatRange(min=0, min_open=True), default=None,
              help="RLS forgetting as a time constant in seconds instead of --lambda "
                   "(λ = exp(−Δt/τ)).")
@click.option("--tolerance", "tolerances", default=None, metavar="KEY=V,…",
              callback=_check_tolerances,
              help="Convergence tolerances, e.g. mass=0.01,com=0.005,inertia=0.05,offset=0.05 "
                   "(mass and inertia relative, com in m and offsets absolute).")
@click.option("--every", type=click.FloatRange(min=0, min_open=True), default=0.05,
              show_default=True, help="Time step (s) of the plotted RLS trajectory.")
@click.option("--window", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Window (s) of the persistent-excitation series [default: 2 s, at most a "
                   "quarter of the shortest sequence].")
@click.option("--pe-ratio", type=click.FloatRange(min=0), default=1e-4, show_default=True,
              help="A window is shaded as not exciting when its smallest eigenvalue per "
                   "sample (columns equilibrated) is below this fraction of the whole "
                   "segment's, or its rank is deficient.")
@click.option("--baseline", type=click.Path(exists=True), default=None,
              help="A second log of the same task without the estimator (e.g. loadid simulate "
                   "--estimator off --nominal-error 0.2), for the tracking figure 2.6.")
@click.option("--study", type=click.Choice(["excitation"]), default=None,
              help="Add the excitation-study table of the report (2.3.1).")
@derivative_options
@click.option("--threshold", type=click.FloatRange(min=0, min_open=True), default=1.0,
              show_default=True, help="Unobservability threshold, as for loadid estimate.")
@click.option("--title", default=None, help="Title of the report.")
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Output folder (created; a previous report there is replaced).")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar and no summary line.")
@run_guarded
def report(log, mapping, reference, gravity, drop_nan, model, offsets, segment, truth,
           sequences, forgetting, memory, tolerances, every, window, pe_ratio, baseline, study,
           sg_window, sg_order, threshold, title, out_dir, quiet):
    """Write the experiment report of LOG into the folder OUTPUT.

    OUTPUT gets index.html (self-contained, figures embedded, printable), figures/ (every
    figure as PNG and SVG), results.json (every number; but for its "report" key it is the
    output of loadid estimate --json with the same options) and payload.urdf.xml (the payload
    as a URDF <inertial> element, origin at the centre of mass, in the reference sensor's
    frame; written when the mass, centre of mass and inertia are observable and physically
    consistent).

    \b
    Examples:
      loadid report data/thesis-sim.csv --truth data/thesis-sim.truth.json -o reports/sim
      loadid report data/thesis-experiment.csv --truth data/thesis-experiment.truth.json \\
          --sequence static=0:50 --sequence dynamic=50: --model stacked -o reports/exp
    """
    if memory is not None and forgetting != 1.0:
        raise click.UsageError("give --lambda or --memory, not both")
    m = load_mapping(mapping)
    bar = _Bar(not quiet)
    bar("loading", 0, 1)
    rec = load(log, m, reference=reference, gravity=gravity, drop_nan=drop_nan)
    base = (load(baseline, m, reference=reference, gravity=gravity, drop_nan=drop_nan)
            if baseline else None)
    settings = ReportSettings(
        model=model, offsets=offsets, segment=segment,
        derivative=derivative_settings(m, sg_window, sg_order),
        threshold=threshold, sequences=tuple(sequences), forgetting=forgetting, memory=memory,
        tolerances=tolerances, every=every,
        window=window, study=study, title=title, pe_ratio=pe_ratio,
    )
    truth_d = _read_truth(truth) if truth else None
    try:
        rep = build_report(rec, settings=settings, truth=truth_d, baseline=base, progress=bar)
        files = write_report(rep, out_dir, progress=bar)
    finally:
        bar.close()
    if not quiet:
        click.echo(f"wrote {out_dir}/index.html and {len(files) - 1} more files", err=True)
    for w in rep.results["warnings"]:
        click.echo(f"warning: {w}", err=True)
