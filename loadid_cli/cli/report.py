"""``loadid report``: an experiment report (HTML, figures, JSON, URDF) from a log."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import click

from ..estimators.sequences import Tolerances
from ..identifiability import DEFAULT_THRESHOLD
from ..io import load, load_mapping
from ..report import ReportSettings, build_report, check_report_folder, write_report
from ..report.browser import find_browser, print_pdf
from ..report.build import DEFAULT_HOLDOUT, HOLDOUT_BLOCKS, STEPS, Progress
from ._common import (
    POSITIVE,
    FiniteFloat,
    SequenceType,
    derivative_options,
    derivative_settings,
    load_options,
    model_option,
    offsets_option,
    read_truth,
    run_guarded,
    segment_option,
)
from ._consistent import consistent_options, prior_input

__all__ = ["report"]


def _check_tolerances(ctx: Any, param: Any, value: str | None) -> str | None:
    try:
        Tolerances.parse(value)
    except ValueError as err:
        raise click.BadParameter(str(err)) from err
    return value


@contextmanager
def _progress(enabled: bool) -> Iterator[Progress | None]:
    """click's progress bar on stderr, on a terminal only; None otherwise and under --quiet."""
    if not (enabled and sys.stderr.isatty()):
        yield None
        return
    # loading, the steps of build_report, writing
    with click.progressbar(length=len(STEPS) + 2, label="report", file=sys.stderr,
                           show_eta=False, item_show_func=lambda item: item) as bar:

        def update(stage: str, done: int, total: int) -> None:
            if stage == "loading":
                pos, item = 0, stage
            elif stage in STEPS or stage == "done":
                pos, item = 1 + done, stage
            else:  # the writing stages of write_report
                pos, item = len(STEPS) + 1, f"{stage} {done}/{total}" if total > 1 else stage
            bar.update(max(pos - bar.pos, 0), item)

        update("loading", 0, 1)
        yield update
        bar.update(max(bar.length - bar.pos, 0), "written")


@click.command()
@click.argument("log", type=click.Path(exists=True))
@load_options
@model_option
@offsets_option
@segment_option
@click.option("--truth", type=click.Path(exists=True, dir_okay=False), default=None,
              help="True parameters (JSON with the keys of loadid estimate --json, e.g. a "
                   "simulator's *.truth.json): adds true values, errors and dashed lines.")
@click.option("--sequence", "sequences", type=SequenceType(), multiple=True,
              help="Identify NAME=START:END (s) on its own, e.g. --sequence static=0:50 "
                   "--sequence dynamic=50: (repeatable); boundaries are marked in the figures.")
@click.option("--lambda", "forgetting", type=FiniteFloat(0, 1, min_open=True),
              default=1.0, show_default=True,
              help="RLS forgetting factor of the convergence figures (per sample).")
@click.option("--memory", type=POSITIVE, default=None,
              help="RLS forgetting as a time constant in seconds instead of --lambda "
                   "(λ = exp(−Δt/τ)).")
@click.option("--tolerance", "tolerances", default=None, metavar="KEY=V,…",
              callback=_check_tolerances,
              help="Convergence tolerances, e.g. mass=0.01,com=0.005,inertia=0.05,offset=0.05 "
                   "(mass and inertia relative, com in m and offsets absolute).")
@click.option("--every", type=POSITIVE, default=0.05,
              show_default=True, help="Time step (s) of the plotted RLS trajectory.")
@click.option("--window", type=POSITIVE, default=None,
              help="Window (s) of the persistent-excitation series [default: 2 s, at most a "
                   "quarter of the shortest sequence].")
@click.option("--pe-ratio", type=FiniteFloat(min=0), default=1e-4, show_default=True,
              help="A window is shaded as not exciting when its smallest eigenvalue per "
                   "sample (columns equilibrated) is below this fraction of the whole "
                   "segment's, or its rank is deficient.")
@click.option("--baseline", type=click.Path(exists=True), default=None,
              help="A second log of the same task without the estimator (e.g. loadid simulate "
                   "--estimator off --nominal-error 0.2), for the tracking figure 2.6.")
@click.option("--study", type=click.Choice(["excitation"]), default=None,
              help="Add the excitation-study table of the report (2.3.1).")
@click.option("--holdout", type=FiniteFloat(0, 1, max_open=True), default=DEFAULT_HOLDOUT,
              show_default=True, metavar="F",
              help=f"Validation section: fit on all but a fraction F of the samples used "
                   f"({HOLDOUT_BLOCKS} contiguous blocks, as loadid estimate --holdout) and "
                   "compare the predicted with the measured wrench on the held-out blocks; "
                   "0: no validation section. The other sections use every sample.")
@derivative_options
@click.option("--threshold", type=POSITIVE, default=DEFAULT_THRESHOLD,
              show_default=True, help="Unobservability threshold, as for loadid estimate.")
@click.option("--title", default=None, help="Title of the report.")
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Output folder: new, empty, or a previous report of loadid, whose own "
                   "files (listed in its .loadid-report.json) are replaced; checked first.")
@click.option("--pdf", is_flag=True,
              help="Also write report.pdf, printed from the page by a headless Chromium "
                   "(chromium, chromium-headless-shell or google-chrome on the PATH, or "
                   "$LOADID_BROWSER).")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar and no summary line.")
@consistent_options
@run_guarded
def report(  # noqa: PLR0913 - a click command takes one parameter per option
    log, mapping, reference, gravity, drop_nan, model, offsets, segment, truth, sequences,
    forgetting, memory, tolerances, every, window, pe_ratio, baseline, study, holdout,
    sg_window, sg_order, threshold, title, out_dir, pdf, quiet, consistent, prior,
):
    """Write the experiment report of LOG into the folder OUTPUT.

    OUTPUT gets index.html (self-contained, figures embedded, printable), figures/ (every
    figure as PNG and SVG), results.json (every number; but for its "report" key it is the
    output of loadid estimate --json with the same options) and payload.urdf.xml (the payload
    as a URDF <inertial> element, origin at the centre of mass, in the reference sensor's
    frame; written when the mass, centre of mass and inertia are observable and physically
    consistent, or, with --consistent or --prior, from the consistent estimate whenever it
    is complete, with a comment naming the entries that the prior set).

    The validation section (--holdout F, default 0.2; 0 turns it off) fits on all but a
    fraction F of the samples, held out in 5 contiguous blocks as loadid estimate --holdout
    does, and compares the measured with the predicted wrench on them; every other section
    uses all the samples.

    \b
    Examples:
      loadid report data/thesis-sim.csv --truth data/thesis-sim.truth.json -o reports/sim
      loadid report data/thesis-experiment.csv --truth data/thesis-experiment.truth.json \\
          --sequence static=0:50 --sequence dynamic=50: --model stacked -o reports/exp
      loadid report data/thesis-experiment.csv --prior box:0.12,0.84,0.10 -o reports/exp
    """
    if memory is not None and forgetting != 1.0:
        raise click.UsageError("give --lambda or --memory, not both")
    # every check of the output before the long work
    check_report_folder(out_dir, [log, mapping, truth, baseline, *prior_input(prior)])
    browser = find_browser() if pdf else None
    m = load_mapping(mapping)
    settings = ReportSettings(
        model=model, offsets=offsets, segment=segment,
        derivative=derivative_settings(m, sg_window, sg_order),
        threshold=threshold, sequences=tuple((s.name, s.start, s.end) for s in sequences),
        forgetting=forgetting, memory=memory,
        tolerances=tolerances, every=every,
        window=window, study=study, title=title, pe_ratio=pe_ratio,
        consistent=consistent, prior=prior, holdout=holdout,
    )
    truth_d = read_truth(truth, required=("mass",)) if truth else None
    with _progress(not quiet) as bar:
        rec = load(log, m, reference=reference, gravity=gravity, drop_nan=drop_nan)
        base = (load(baseline, m, reference=reference, gravity=gravity, drop_nan=drop_nan)
                if baseline else None)
        rep = build_report(rec, settings=settings, truth=truth_d, baseline=base, progress=bar)
        files = write_report(rep, out_dir, progress=bar, pdf=(
            None if browser is None else lambda page, out: print_pdf(page, out, browser)))
    if not quiet:
        click.echo(f"wrote {out_dir}/index.html and {len(files) - 1} more files", err=True)
    for w in rep.results["warnings"]:
        click.echo(f"warning: {w}", err=True)
    skipped = rep.results["report"]["omitted"].get("validation")
    if skipped is not None:
        click.echo(f"warning: no validation section: {skipped}", err=True)
