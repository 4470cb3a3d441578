"""Many logs at once: ``loadid batch``.

One task per log (:func:`~loadid_cli.batch.jobs.run_job`), run in this process, on a local
process pool or on a Dask cluster (:mod:`~loadid_cli.batch.engine`); results stored per log and
keyed by content hash so that a rerun resumes (:mod:`~loadid_cli.batch.store`); a fleet table
(:mod:`~loadid_cli.batch.table`) and the changes and drifts across each robot's logs
(:mod:`~loadid_cli.batch.fleet`). The fleet page is drawn by :mod:`loadid_cli.report.fleet`.
"""

from __future__ import annotations

from .engine import EngineError, Progress, run_jobs
from .fleet import Flag, detect_flags
from .jobs import (
    EstimateSettings,
    LogJob,
    LogResult,
    content_hash,
    discover_logs,
    estimate_log,
    make_jobs,
    run_job,
)
from .run import BatchOptions, BatchOutcome, check_batch_output, run_batch
from .store import ResultStore
from .table import result_rows, results_frame, write_table

__all__ = [
    "EngineError",
    "Progress",
    "run_jobs",
    "Flag",
    "detect_flags",
    "EstimateSettings",
    "LogJob",
    "LogResult",
    "content_hash",
    "discover_logs",
    "estimate_log",
    "make_jobs",
    "run_job",
    "BatchOptions",
    "BatchOutcome",
    "check_batch_output",
    "run_batch",
    "ResultStore",
    "result_rows",
    "results_frame",
    "write_table",
]
