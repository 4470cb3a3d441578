"""Run the tasks of a batch: in this process, on a local process pool, or on a Dask cluster.

Every engine runs the same task function (:func:`~loadid_cli.batch.jobs.run_job`) on the same
arguments and yields the results as they complete, so the results of a log do not depend on the
engine. Dask (``dask.distributed``) is the existing distributed engine; it is an optional extra,
``pip install 'loadid[dask]'``, imported only when asked for.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_all_start_methods, get_context
from typing import Any

from threadpoolctl import threadpool_limits

from .._parallel import THREADS_VARIABLE
from ..errors import LoadidError
from .jobs import LogJob, LogResult, run_job
from .store import ResultStore

__all__ = ["Progress", "EngineError", "run_jobs", "dask_client"]

#: ``--dask local`` starts this many single-threaded workers (one per core of a laptop).
LOCAL_DASK_WORKERS = 2
#: How long to wait for a remote scheduler before giving up (Dask's own syntax).
SCHEDULER_TIMEOUT = "10s"


class EngineError(LoadidError):
    """The requested engine cannot run (Dask not installed, scheduler unreachable)."""


@dataclass(frozen=True)
class Progress:
    """Counts after a task completes, for a progress bar."""

    done: int
    failed: int
    running: int
    total: int


def _run_and_store(job: LogJob, root: str | None) -> LogResult:
    """The task of this machine's processes: estimate, and write the result where it runs.

    Writing in the worker keeps the parent free: with two workers on two cores, the parent's
    JSON encoding of every result was a third of the batch's time.
    """
    result = run_job(job)
    if root is not None:
        ResultStore(root).put(result)
    return result


def _serial(jobs: list[LogJob], root: str | None) -> Iterator[LogResult]:
    for job in jobs:
        yield _run_and_store(job, root)


def _one_blas_thread() -> None:
    """Worker initializer: one BLAS thread in this process, and no worker threads of loadid's
    own (``LOADID_NUM_THREADS=1`` unless the user set it).

    N processes that each keep a BLAS pool as wide as the machine oversubscribe it, and
    OpenBLAS threads inherited through ``fork`` spin: on two cores ``--jobs 2`` ran four times
    slower than one process. threadpoolctl sets the limit of the BLAS already loaded, so the
    workers can be forked (no re-import, milliseconds to start) instead of spawned (about a
    second of imports each, as long as a hundred short logs take). The logs already run in
    parallel processes, so the passes of each fit stay in its process's one thread.
    """
    threadpool_limits(limits=1)
    os.environ.setdefault(THREADS_VARIABLE, "1")


def _pool(jobs: list[LogJob], n: int, root: str | None,
          running: Callable[[int], None]) -> Iterator[LogResult]:
    method = "fork" if "fork" in get_all_start_methods() else "spawn"
    with ProcessPoolExecutor(max_workers=n, mp_context=get_context(method),
                             initializer=_one_blas_thread) as pool:
        pending = {pool.submit(_run_and_store, job, root) for job in jobs}
        while pending:
            running(min(n, len(pending)))
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                yield fut.result()


def dask_client(address: str) -> Any:
    """A ``dask.distributed.Client``: ``local`` starts a :class:`LocalCluster` of two workers.

    Raises
    ------
    EngineError
        When ``dask.distributed`` is not installed or the scheduler cannot be reached.
    """
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as err:
        raise EngineError("--dask needs dask.distributed: pip install 'loadid[dask]'") from err
    try:
        if address == "local":
            cluster = LocalCluster(n_workers=LOCAL_DASK_WORKERS, threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            return Client(cluster)
        return Client(address, timeout=SCHEDULER_TIMEOUT)
    except (OSError, TimeoutError) as err:
        raise EngineError(f"--dask {address}: cannot reach the scheduler ({err})") from err


def _dask(jobs: list[LogJob], client: Any, root: str | None,
          running: Callable[[int], None]) -> Iterator[LogResult]:
    from dask.distributed import as_completed

    # pure=False: a task is a file read that the cluster must not deduplicate by arguments.
    futures = client.map(run_job, jobs, pure=False)
    workers = max(1, len(client.scheduler_info().get("workers", {})))
    left = len(futures)
    for fut in as_completed(futures):
        left -= 1
        running(min(workers, left))
        result = fut.result()
        # the client writes: the output folder need not be visible to the workers
        if root is not None:
            ResultStore(root).put(result)
        yield result


def run_jobs(
    jobs: list[LogJob],
    *,
    jobs_n: int = 1,
    dask: str | None = None,
    on_progress: Callable[[LogResult, Progress], None] | None = None,
    store: ResultStore | None = None,
) -> Iterator[LogResult]:
    """Run ``jobs``, yielding each :class:`LogResult` as it completes (not in input order).

    Parameters
    ----------
    jobs : list of LogJob
    jobs_n : int
        Processes of the local pool; 1 runs in this process.
    dask : str, optional
        A scheduler address (``tcp://host:8786``) or ``local``. The workers read the logs
        themselves, so the paths must be visible to them under the same names.
    on_progress : callable, optional
        Called after every result with the counts so far.
    store : ResultStore, optional
        Where every result is written the moment it completes (by the local worker that
        computed it, or by this process for a Dask cluster), before it is yielded.

    Raises
    ------
    EngineError
        When the engine cannot run.
    """
    if jobs_n < 1:
        raise EngineError(f"--jobs {jobs_n}: expected a whole number >= 1")
    state = {"done": 0, "failed": 0, "running": 0}
    root = None if store is None else str(store.root)

    def running(n: int) -> None:
        state["running"] = n

    if dask is not None:
        client = dask_client(dask)
        source = _dask(jobs, client, root, running)
    elif jobs_n == 1 or len(jobs) <= 1:
        client = None
        state["running"] = 1 if jobs else 0
        source = _serial(jobs, root)
    else:
        client = None
        source = _pool(jobs, jobs_n, root, running)
    try:
        for result in source:
            state["done" if result.ok else "failed"] += 1
            if on_progress is not None:
                left = len(jobs) - state["done"] - state["failed"]
                on_progress(result, Progress(state["done"], state["failed"],
                                             min(state["running"], left), len(jobs)))
            yield result
    finally:
        if client is not None:
            cluster = getattr(client, "cluster", None)
            client.close()
            if cluster is not None:
                cluster.close()
