"""``loadid batch``: many logs at once, on this machine or a Dask cluster, with a fleet view."""

from __future__ import annotations

import os
import sys
import time
from typing import Any

import click

from ..batch import BatchOptions, EstimateSettings, Progress, run_batch
from ..errors import LoadidError
from ..identifiability import DEFAULT_THRESHOLD
from ..io import load_mapping
from ..priors import parse_prior
from ..report.fleet import write_fleet_page
from ._common import (
    POSITIVE,
    SequenceType,
    derivative_options,
    dumps,
    json_option,
    load_options,
    model_option,
    offsets_option,
    run_guarded,
    segment_option,
)

__all__ = ["batch"]


def _prior(ctx: Any, param: Any, value: str | None) -> str | None:
    """Check the ``--prior`` now; keep its text (a file made absolute) for the workers."""
    if value is None:
        return None
    try:
        parse_prior(value)
    except LoadidError as err:
        raise click.BadParameter(str(err)) from err
    return value if value.startswith("box:") else os.path.abspath(value)


class _ProgressBar:
    """``click.progressbar`` on a terminal (stderr), with done / failed / running counts."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self.bar: Any = None
        self.label = ""

    def start(self, todo: int, done: int) -> None:
        if done:
            click.echo(f"{done} logs already done (use --force to redo them)", err=True)
        if self.enabled and todo:
            self.bar = click.progressbar(length=todo, label="estimating", file=sys.stderr,
                                         show_eta=True, show_percent=True,
                                         item_show_func=lambda _: self.label)
            self.bar.__enter__()

    def update(self, result: Any, p: Progress) -> None:
        if self.bar is not None:
            self.label = f"done {p.done}, failed {p.failed}, running {p.running}"
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)


@click.command()
@click.argument("paths", nargs=-1, required=True)
@click.option("-o", "--output", required=True, type=click.Path(file_okay=False),
              help="Output folder: results.parquet, results.csv, index.html, runs/.")
@load_options
@model_option
@offsets_option
@segment_option
@derivative_options
@click.option("--threshold", type=POSITIVE, default=DEFAULT_THRESHOLD,
              show_default=True, help="Identifiability threshold, as in `loadid estimate`.")
@click.option("--sequence", "sequences", type=SequenceType(), multiple=True,
              help="Also identify NAME=A:B of every log (repeatable): a row per sequence.")
@click.option("--poses/--no-poses", default=None,
              help="Treat every log as a set of static poses (or not) [default: recognised].")
@click.option("--consistent", is_flag=True,
              help="Also give each log's physically consistent estimate (as `estimate`).")
@click.option("--prior", default=None, metavar="FILE|box:LX,LY,LZ", callback=_prior,
              help="Prior payload for the consistent estimate, as in `estimate` (implies "
                   "--consistent); a file must be visible to every worker.")
@click.option("--robot-pattern", default=None, metavar="REGEX",
              help="Regular expression with a group 'robot' searched in each log's path "
                   "[default: the log's folder name].")
@click.option("--jobs", "jobs_n", type=click.IntRange(min=1), default=1, show_default=True,
              help="Local worker processes.")
@click.option("--dask", default=None, metavar="ADDRESS",
              help="Run on a Dask cluster: tcp://scheduler:8786, or 'local' for a local "
                   "cluster of two workers (needs pip install 'loadid[dask]').")
@click.option("--force", is_flag=True, help="Redo the logs that already have a result.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@json_option
@run_guarded
def batch(paths, output, mapping, reference, gravity, drop_nan, model, offsets, segment,
          sg_window, sg_order, threshold, sequences, poses, consistent, prior, robot_pattern,
          jobs_n, dask, force, quiet, as_json):
    """Estimate every log of PATHS (files, folders, glob patterns) and write a fleet view.

    Each log is estimated exactly as `loadid estimate --json` would (batch method) and gets a
    row in results.parquet/results.csv: path, content hash, robot, start time, duration, mass,
    com, inertia, their standard errors, O, σ_min, unobservable names, warnings, and the
    failure reason of a log that could not be read. index.html shows the parameters over time
    per robot and flags changes (a jump beyond 4σ between consecutive logs) and drifts.

    Results are keyed by the logs' content hash: a rerun skips what is done. With --map one
    mapping file applies to every log; without it, a loadid.toml beside the logs applies to
    that folder. With --dask, the workers read the logs themselves: the paths must be visible
    to them under the same names.

    \b
    Examples:
      loadid batch logs/ -o fleet/ --jobs 2
      loadid batch 'cell*/2026-*/**/*.mcap' -o fleet/ --model net --dask local
      loadid batch logs/ -o fleet/ --robot-pattern 'robots/(?P<robot>[^/]+)/'
    """
    if mapping is not None:
        load_mapping(mapping)  # one file for every log: a bad one is the user's, before any log
    settings = EstimateSettings(
        model=model, offsets=offsets, segment=segment, threshold=threshold,
        sg_window=sg_window, sg_order=sg_order, reference=reference,
        gravity=None if gravity is None else tuple(float(g) for g in gravity),
        drop_nan=drop_nan, sequences=tuple((q.name, q.start, q.end) for q in sequences),
        poses=poses, consistent=consistent, prior=prior)
    options = BatchOptions(mapping=mapping, robot_pattern=robot_pattern, jobs=jobs_n,
                           dask=dask, force=force)
    bar = _ProgressBar(not quiet)
    started = time.perf_counter()
    try:
        outcome = run_batch(list(paths), output, settings, options, on_start=bar.start,
                            on_progress=bar.update)
    finally:
        bar.close()
    write_fleet_page(outcome.frame, outcome.flags, output)
    elapsed = time.perf_counter() - started
    summary = {
        "logs": len(outcome.results),
        "computed": len(outcome.computed),
        "skipped": len(outcome.results) - len(outcome.computed),
        "failed": [{"path": r.job.path, "error": r.error} for r in outcome.failed],
        "flags": [{"robot": f.robot, "path": f.path, "kind": f.kind,
                   "quantities": list(f.quantities), "z": list(f.z)} for f in outcome.flags],
        "output": str(output),
        "seconds": elapsed,
    }
    if as_json:
        click.echo(dumps(summary))
    else:
        click.echo(f"{summary['logs']} logs ({summary['computed']} estimated now, "
                   f"{summary['skipped']} already done), {len(outcome.failed)} failed, "
                   f"{len(outcome.flags)} flagged, in {elapsed:.1f} s → {output}/index.html")
        for f in outcome.flags:
            click.echo(f"  {f.kind:<6} {f.robot}: {f.path} ({', '.join(f.quantities)})")
    for r in outcome.failed:
        # a log's error names the log already (the readers' convention)
        error = str(r.error)
        named = error.startswith(f"{r.job.path}:")
        click.echo(f"warning: {error}" if named else f"warning: {r.job.path}: {error}",
                   err=True)
