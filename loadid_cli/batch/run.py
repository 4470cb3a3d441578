"""A whole batch: discover the logs, skip the finished ones, run the rest, build the table."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from .._atomic import write_text_atomic
from ..errors import DataFormatError
from .engine import Progress, run_jobs
from .fleet import Flag, detect_flags
from .jobs import EstimateSettings, LogResult, discover_logs, make_jobs
from .store import ResultStore
from .table import results_frame, write_table

__all__ = ["BatchOutcome", "BatchOptions", "check_batch_output", "run_batch", "MARKER"]

#: A batch output folder holds this file; loadid writes into no other non-empty folder.
MARKER = ".loadid-batch.json"


@dataclass(frozen=True)
class BatchOptions:
    """How to run a batch (the engine and the per-log rules), beside the estimate settings.

    Attributes
    ----------
    mapping : str or None
        One mapping file for every log; else a ``loadid.toml`` beside the logs applies.
    robot_pattern : str or None
        Regular expression with a group ``robot`` searched in each log's path.
    jobs : int
        Local processes.
    dask : str or None
        A Dask scheduler address, or ``local``.
    force : bool
        Redo the logs that have a stored result.
    """

    mapping: str | None = None
    robot_pattern: str | None = None
    jobs: int = 1
    dask: str | None = None
    force: bool = False


@dataclass(frozen=True)
class BatchOutcome:
    """What a batch did.

    Attributes
    ----------
    results : tuple of LogResult
        Every log, stored or computed now.
    computed : tuple of str
        The paths estimated by this run (the others were already done).
    frame : DataFrame
        The fleet table.
    flags : tuple of Flag
    written : tuple of Path
    """

    results: tuple[LogResult, ...]
    computed: tuple[str, ...]
    frame: pd.DataFrame
    flags: tuple[Flag, ...]
    written: tuple[Path, ...]

    @property
    def failed(self) -> tuple[LogResult, ...]:
        return tuple(r for r in self.results if not r.ok)


def check_batch_output(out: str | Path, inputs: list[str] | tuple[str, ...]) -> Path:
    """Refuse an output folder that would overwrite a log or a folder that is not a batch's.

    Raises
    ------
    DataFormatError
        When ``out`` is an existing file, one of the inputs, or a non-empty folder without the
        batch marker.
    """
    out = Path(out)
    real = os.path.realpath(out)
    for item in inputs:
        if os.path.exists(item) and os.path.realpath(item) == real:
            raise DataFormatError(f"{out}: is an input of the batch; choose another -o folder")
    if out.exists() and not out.is_dir():
        raise DataFormatError(f"{out}: exists and is not a folder; expected a folder for the "
                              "batch's results")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise DataFormatError(f"{out}: is a folder that loadid batch did not write (no "
                              f"{MARKER}); choose an empty or new folder")
    return out


def _exclude_output(logs: list[Path], out: Path) -> list[Path]:
    root = os.path.realpath(out) + os.sep
    return [p for p in logs if not os.path.realpath(p).startswith(root)]


def run_batch(
    paths: list[str] | tuple[str, ...],
    out: str | Path,
    settings: EstimateSettings,
    options: BatchOptions = BatchOptions(),  # noqa: B008 - a frozen dataclass
    *,
    on_start: Callable[[int, int], None] | None = None,
    on_progress: Callable[[LogResult, Progress], None] | None = None,
) -> BatchOutcome:
    """Estimate every log of ``paths`` and write the fleet table into ``out``.

    Parameters
    ----------
    paths : list of str
        Files, folders or glob patterns.
    out : path
        The output folder: ``runs/`` (one result per log), ``results.parquet``,
        ``results.csv``. The fleet page is written by :func:`loadid_cli.report.fleet`.
    settings : EstimateSettings
    options : BatchOptions
    on_start : callable, optional
        Called with (logs to run, logs already done) before the tasks start.
    on_progress : callable, optional
        Called after every task.

    Raises
    ------
    DataFormatError
        On a bad output folder or when no log is found.
    """
    out = check_batch_output(out, paths)
    logs = _exclude_output(discover_logs(paths), out)
    if not logs:
        raise DataFormatError(f"{', '.join(paths)}: no log found outside the output folder")
    jobs = make_jobs(logs, settings, mapping=options.mapping,
                     robot_pattern=options.robot_pattern)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / MARKER, json.dumps({"written_by": "loadid batch"}) + "\n")
    store = ResultStore(out)
    todo, done = store.split(jobs, force=options.force)
    if on_start is not None:
        on_start(len(todo), len(done))
    computed = []
    for result in run_jobs(todo, jobs_n=options.jobs, dask=options.dask,
                           on_progress=on_progress, store=store):
        computed.append(result.job.path)
        done.append(result)
    frame = results_frame(done)
    flags = detect_flags(frame)
    written = write_table(frame, out)
    return BatchOutcome(tuple(done), tuple(computed), frame, tuple(flags), tuple(written))
