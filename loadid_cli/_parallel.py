"""Worker threads for the passes over a long log's chunks.

numpy's elementwise loops and BLAS products release the GIL, so the chunks of one pass (the
kinematic basis and the moments of a batch fit, its residual pass) run concurrently on
threads, without copying the arrays into other processes. Results come back in the order of
the chunks and every sum over them is taken in that order, so a fit gives the same numbers,
bit for bit, with any number of threads.

``LOADID_NUM_THREADS`` sets the number of threads (1: everything in the calling thread);
by default it is the number of CPUs the process may use, at most :data:`MAX_THREADS`.
"""

from __future__ import annotations

import os
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

from .errors import OptionError

__all__ = ["MAX_THREADS", "THREADS_VARIABLE", "ordered_map", "thread_count"]

#: Default ceiling of the worker threads: the passes are memory-bound beyond a few cores.
MAX_THREADS = 4
#: The environment variable that sets the number of worker threads.
THREADS_VARIABLE = "LOADID_NUM_THREADS"

_T = TypeVar("_T")
_R = TypeVar("_R")

_lock = threading.Lock()
_pools: dict[int, ThreadPoolExecutor] = {}
_WORKER_PREFIX = "loadid-worker"


def thread_count() -> int:
    """The number of worker threads: ``LOADID_NUM_THREADS``, or the usable CPUs (≤ 4).

    Raises
    ------
    OptionError
        ``LOADID_NUM_THREADS`` is set to something other than a positive integer.
    """
    text = os.environ.get(THREADS_VARIABLE, "").strip()
    if text:
        try:
            n = int(text)
        except ValueError:
            n = 0
        if n < 1:
            raise OptionError(f"{THREADS_VARIABLE}={text!r}: expected a positive integer "
                              "(the number of worker threads)")
        return n
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count() or 1
    return max(1, min(MAX_THREADS, usable))


def _pool(workers: int) -> ThreadPoolExecutor:
    with _lock:
        if workers not in _pools:
            _pools[workers] = ThreadPoolExecutor(max_workers=workers,
                                                 thread_name_prefix=_WORKER_PREFIX)
        return _pools[workers]


def ordered_map(fn: Callable[[_T], _R], items: Iterable[_T]) -> Iterator[_R]:
    """``fn(item)`` for every item, computed by worker threads, yielded in the items' order.

    Parameters
    ----------
    fn : callable
        Must be safe to run concurrently on different items (it may write disjoint parts of
        a shared array).
    items : iterable
        Consumed lazily, in the calling thread: at most two items per thread are in flight,
        so a generator of chunks is never read far ahead.

    Returns
    -------
    iterator
        The results, in order. An exception of ``fn`` is raised when its result is reached.

    Notes
    -----
    Called from one of the worker threads (an ``fn`` that maps in turn), it runs in that
    thread: a worker waiting for work queued behind itself would wait for ever.
    """
    workers = thread_count()
    if workers == 1 or threading.current_thread().name.startswith(_WORKER_PREFIX):
        yield from map(fn, items)
        return
    pool = _pool(workers)
    pending: deque[Future[_R]] = deque()
    try:
        for item in items:
            pending.append(pool.submit(fn, item))
            if len(pending) >= 2 * workers:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:  # an abandoned or failed pass leaves no work queued behind it
        for f in pending:
            f.cancel()
