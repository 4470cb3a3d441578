"""Worker threads for the passes over a long log's chunks.

numpy's elementwise loops and BLAS products release the GIL, so the chunks of one pass (the
kinematic basis and the moments of a batch fit, its residual pass) run concurrently on
threads, without copying the arrays into other processes. Results come back in the order of
the chunks and every sum over them is taken in that order, so a fit gives the same numbers,
bit for bit, with any number of threads.

``LOADID_NUM_THREADS`` sets the number of threads (1: everything in the calling thread);
by default it is the number of CPUs the process may use, at most :data:`MAX_THREADS`. The
``loadid`` program also keeps all threads on one malloc arena (:func:`share_malloc_arena`),
makes malloc reuse freed arrays (:func:`keep_freed_memory`), writes heap memory ahead of a
large read on an idle core (:func:`warm_heap`) and starts the BLAS with one thread, which
:func:`one_blas_thread` then need not ask threadpoolctl for.
"""

from __future__ import annotations

import itertools
import os
import sys
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Generic, TypeVar

from .errors import OptionError

if TYPE_CHECKING:  # concurrent.futures is imported with the first pool (start-up time)
    from concurrent.futures import Future, ThreadPoolExecutor

__all__ = ["MAX_THREADS", "MMAP_THRESHOLD", "THREADS_VARIABLE", "TRIM_THRESHOLD", "Pending",
           "background", "for_each", "keep_freed_memory", "note_one_blas_thread",
           "one_blas_thread", "ordered_map", "share_malloc_arena", "thread_count", "warm_heap"]

#: Default ceiling of the worker threads: the passes are memory-bound beyond a few cores.
MAX_THREADS = 4
#: The environment variable that sets the number of worker threads.
THREADS_VARIABLE = "LOADID_NUM_THREADS"

#: the end of an iterator (:func:`ordered_map`)
_END = object()
_T = TypeVar("_T")
_R = TypeVar("_R")

_lock = threading.Lock()
_pools: dict[int, ThreadPoolExecutor] = {}
_WORKER_PREFIX = "loadid-worker"


def _forget_pools() -> None:
    """In a forked child: the parent's pools have no threads there (their work would wait
    for ever), so the child starts its own."""
    global _lock, _pools
    _lock, _pools = threading.Lock(), {}


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pools)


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
    return max(1, min(MAX_THREADS, _usable_cpus()))


#: glibc's ``mallopt`` parameter for the largest number of malloc arenas
_M_ARENA_MAX = -8
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: blocks up to this size come from the heap, not from mmap (glibc's largest on 64 bits)
MMAP_THRESHOLD = 32 * 1024 * 1024
#: freed memory kept at the top of the heap before glibc gives it back to the system
TRIM_THRESHOLD = 256 * 1024 * 1024


def share_malloc_arena() -> bool:
    """Make glibc's malloc serve every thread from one arena, unless ``MALLOC_ARENA_MAX`` is set.

    Returns
    -------
    bool
        Whether the setting was made (False off glibc, or when the user chose).

    Notes
    -----
    glibc gives threads that allocate their own arenas, and a block freed into one arena is
    reused only from it: the worker threads' arenas keep the blocks of one pass (numpy's
    mid-sized arrays come from the arenas once glibc's dynamic mmap threshold has risen)
    while the next pass allocates afresh. On a long log the peak memory then grows with the
    number of threads (``python benchmarks/bench_mcap.py`` measures the one-hour log). loadid
    allocates few, large arrays, so one arena costs no measurable lock contention. This is a
    setting of the whole process (``mallopt(M_ARENA_MAX, 1)``): the ``loadid`` program makes
    it (:func:`loadid_cli.cli.run`), the library does not.
    """
    if "MALLOC_ARENA_MAX" in os.environ:
        return False
    mallopt = _mallopt()
    global _arena_shared
    _arena_shared = mallopt is not None and bool(mallopt(_M_ARENA_MAX, 1))
    return _arena_shared


#: whether :func:`share_malloc_arena` made its setting (:func:`warm_heap` relies on it)
_arena_shared = False


def keep_freed_memory() -> bool:
    """Make glibc's malloc reuse the memory of freed arrays instead of mapping it afresh.

    Returns
    -------
    bool
        Whether the settings were made (False off glibc, or when the user chose one of
        ``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_`` or their ``GLIBC_TUNABLES``).

    Notes
    -----
    By default glibc maps every block above its mmap threshold (128 KiB, raised by itself
    up to the size of the largest block freed) straight from the system and unmaps it when
    it is freed, and gives the top of the heap back once more than twice that threshold is
    free there. A pass over a long log allocates and frees arrays of tens of MB one after
    the other (a column per sensor axis: 14 MB for 600,000 samples), so each new array was
    mapped afresh and the kernel zeroed its pages again, one page fault per 4 KiB. With
    ``mallopt(M_MMAP_THRESHOLD, 32 MiB)`` and ``mallopt(M_TRIM_THRESHOLD, 256 MiB)`` blocks up
    to 32 MiB come from the heap and the freed ones are reused. The cost: up to 256 MiB of
    freed memory stay with the process until it ends, which raises the peak memory of the
    streamed one-hour MCAP fit (``python benchmarks/bench_mcap.py`` prints it). A setting of
    the whole process: the ``loadid`` program makes it (:func:`loadid_cli.cli.run`), the
    library does not.
    """
    tunables = os.environ.get("GLIBC_TUNABLES", "")
    if any(k in os.environ for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")) or (
            "mmap_threshold" in tunables or "trim_threshold" in tunables):
        return False
    mallopt = _mallopt()
    if mallopt is None:
        return False
    # the trim threshold first: setting either turns off glibc's own raising of both
    trimmed = bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    global _freed_memory_kept
    _freed_memory_kept = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and trimmed
    return _freed_memory_kept


#: whether :func:`keep_freed_memory` made its settings (:func:`warm_heap` relies on them)
_freed_memory_kept = False
#: the blocks that :func:`warm_heap` touches: below :data:`MMAP_THRESHOLD`, so from the heap
_WARM_BLOCK = 16 * 1024 * 1024
#: below this, warming is not worth a thread
_MIN_WARM_BYTES = 2 * _WARM_BLOCK


def warm_heap(nbytes: int) -> threading.Thread | None:
    """Write ``nbytes`` of heap memory on a background thread and free it again, for a large
    read that follows.

    Parameters
    ----------
    nbytes : int
        The memory to prepare, taken at most ``TRIM_THRESHOLD − 16 MiB`` (what glibc keeps).

    Returns
    -------
    threading.Thread or None
        The (daemon) thread, for a caller that wants to wait for it; None when nothing was
        started: without the settings of :func:`keep_freed_memory` (freed blocks would go back
        to the system) and :func:`share_malloc_arena` (they would stay in the thread's own
        arena), with fewer than two usable CPUs, or for less than 32 MiB.

    Notes
    -----
    The first write to a page of new memory costs a page fault in which the kernel finds and
    zeroes the page (and, for the huge pages that numpy asks for on large arrays, may first
    compact memory): on the two-core virtual machines of ``benchmarks/`` a first touch of
    fresh memory costs about as much as the product that fills it, and the parse of a long
    CSV and the passes after it take a few hundred MB of it. While the program imports pandas
    (on one core) the other core is idle. So the ``loadid`` program, before a large read,
    writes that memory there: blocks of 16 MiB (below the mmap threshold, so they come from
    the heap), written by ``memset`` through ctypes (which releases the GIL: the imports go on
    meanwhile) and then freed. With :func:`keep_freed_memory`'s trim threshold glibc keeps
    them, and the parse's and the fit's arrays reuse written pages instead of faulting in new
    ones. Moving the faults changes no number, and the memory is reused, so the peak does not
    grow (``python benchmarks/bench_batch.py`` prints both). A setting of the process, like
    the others: the ``loadid`` program makes it (:func:`loadid_cli.cli._common.warm_for_read`),
    the library does not.
    """
    nbytes = min(int(nbytes), TRIM_THRESHOLD - _WARM_BLOCK)
    if (not (_freed_memory_kept and _arena_shared) or nbytes < _MIN_WARM_BYTES
            or _usable_cpus() < 2):
        return None
    import ctypes

    malloc = _libc_function("malloc", [ctypes.c_size_t], ctypes.c_void_p)
    free = _libc_function("free", [ctypes.c_void_p], None)
    if malloc is None or free is None:
        return None

    def write() -> None:
        blocks = []
        try:
            for _ in range(nbytes // _WARM_BLOCK):
                p = malloc(_WARM_BLOCK)
                if not p:
                    break
                ctypes.memset(p, 0, _WARM_BLOCK)
                blocks.append(p)
        finally:
            for p in reversed(blocks):  # into one free run at the top of the heap
                free(p)

    thread = threading.Thread(target=write, name="loadid-warm-heap", daemon=True)
    thread.start()
    return thread


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


#: whether the BLAS was started with one thread (:func:`note_one_blas_thread`)
_one_blas_thread = False


def note_one_blas_thread() -> None:
    """Record that the BLAS threads were set to one before numpy loaded.

    The ``loadid`` program calls this when it sets ``OPENBLAS_NUM_THREADS`` and
    ``MKL_NUM_THREADS`` to 1 before importing numpy (:func:`loadid_cli.cli.run`).
    """
    global _one_blas_thread
    _one_blas_thread = True


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """One BLAS thread inside the block.

    Notes
    -----
    loadid's products have a few dozen columns, where BLAS threads only cost
    synchronisation (several times the work on a loaded two-core machine). threadpoolctl
    limits the BLAS that numpy and scipy loaded; finding those libraries costs it a few
    milliseconds (a walk over the loaded libraries, ``realpath`` of each), so when the BLAS
    was started with one thread (:func:`note_one_blas_thread`) the block runs as it is, and
    otherwise the libraries found are kept (:func:`_blas_controller`) until a module is
    imported.
    """
    if _one_blas_thread:
        yield
        return
    with _blas_controller().limit(limits=1, user_api="blas"):
        yield


#: threadpoolctl's view of the loaded libraries, and ``len(sys.modules)`` when it was taken
_controller: tuple[object, int] | None = None


def _blas_controller():
    """A ``threadpoolctl.ThreadpoolController`` of the libraries loaded now.

    A BLAS is loaded by importing an extension module (numpy's, scipy's), so the controller
    is made again only when ``sys.modules`` has grown since the last one.
    """
    global _controller
    with _lock:
        if _controller is None or _controller[1] != len(sys.modules):
            from threadpoolctl import ThreadpoolController

            controller = ThreadpoolController()
            _controller = (controller, len(sys.modules))
        return _controller[0]


def _libc_function(name: str, argtypes: list, restype: object):
    """The C library's function ``name`` through ctypes, typed, or None where the process has
    no such symbol (``mallopt`` off glibc: macOS, Windows)."""
    import ctypes

    try:
        func = getattr(ctypes.CDLL(None), name)
    except (OSError, AttributeError, TypeError):
        return None
    func.argtypes, func.restype = argtypes, restype
    return func


def _mallopt():
    """glibc's ``mallopt`` through ctypes, or None off glibc (macOS, Windows)."""
    import ctypes

    return _libc_function("mallopt", [ctypes.c_int, ctypes.c_int], ctypes.c_int)


def _pool(workers: int) -> ThreadPoolExecutor:
    from concurrent.futures import ThreadPoolExecutor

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
    thread: a worker waiting for work queued behind itself would wait for ever. A single
    item is computed in the calling thread.
    """
    workers = thread_count()
    if workers == 1 or threading.current_thread().name.startswith(_WORKER_PREFIX):
        yield from map(fn, items)
        return
    items = iter(items)
    first = next(items, _END)
    if first is _END:
        return
    second = next(items, _END)
    if second is _END:  # one item (a short log): a thread would only add its hand-off
        yield fn(first)
        return
    pool = _pool(workers)
    pending: deque[Future[_R]] = deque()
    try:
        for item in itertools.chain((first, second), items):
            pending.append(pool.submit(fn, item))
            if len(pending) >= 2 * workers:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:  # an abandoned or failed pass leaves no work queued behind it
        for f in pending:
            f.cancel()


def for_each(fn: Callable[[_T], object], items: Iterable[_T]) -> None:
    """:func:`ordered_map` for an ``fn`` that works by its side effects (it writes its own part
    of an output array): every item done, the first error raised, the results dropped."""
    for _ in ordered_map(fn, items):
        pass


class Pending(Generic[_R]):
    """The result of a call started by :func:`background`."""

    def __init__(self, future: Future[_R] | None, fn: Callable[..., _R], args: tuple) -> None:
        self._future, self._fn, self._args = future, fn, args

    def result(self) -> _R:
        """The call's return value (waiting for it); its exception is raised here."""
        if self._future is not None:
            return self._future.result()
        return self._fn(*self._args)

    def wait(self) -> None:
        """Wait until a call that a worker thread runs has ended, dropping its outcome; a call
        left to the calling thread (one thread, or started from a worker) is not run.

        For a caller that no longer needs the result (it fails, or has another way): no work
        is left running behind it, and none is done for nothing.
        """
        if self._future is not None:
            from concurrent.futures import wait

            wait([self._future])


def background(fn: Callable[..., _R], *args: object) -> Pending[_R]:
    """Start ``fn(*args)`` on a worker thread; its result is taken by ``.result()``.

    For work that the caller needs later and that does not depend on what it does meanwhile
    (the worker threads are otherwise idle then). With one thread, or called from a worker
    thread (see :func:`ordered_map`), the call runs in the calling thread when its result is
    asked for.
    """
    workers = thread_count()
    if workers == 1 or threading.current_thread().name.startswith(_WORKER_PREFIX):
        return Pending(None, fn, args)
    return Pending(_pool(workers).submit(fn, *args), fn, args)
