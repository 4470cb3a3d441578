"""The worker threads of the chunk passes: order, errors, the thread setting, same numbers."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
import time
import types
from pathlib import Path

import numpy as np
import pytest

from loadid_cli._parallel import (
    MAX_THREADS,
    THREADS_VARIABLE,
    background,
    for_each,
    ordered_map,
    thread_count,
)
from loadid_cli.errors import EstimationError, OptionError
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.io import load

DATA = Path(__file__).resolve().parents[1] / "data"


@pytest.fixture
def threads(monkeypatch):
    def set_threads(n: int | str | None) -> None:
        if n is None:
            monkeypatch.delenv(THREADS_VARIABLE, raising=False)
        else:
            monkeypatch.setenv(THREADS_VARIABLE, str(n))
    return set_threads


def test_results_come_in_the_order_of_the_items(threads, rng):
    threads(3)
    delays = rng.uniform(0, 2e-3, size=40)  # later items often finish first

    def slow_square(i: int) -> int:
        time.sleep(delays[i])
        return i * i

    assert list(ordered_map(slow_square, range(40))) == [i * i for i in range(40)]


def test_work_runs_on_several_threads_and_reads_the_items_lazily(threads):
    threads(2)
    names, pulled = set(), []

    def items():
        for i in range(20):
            pulled.append(i)
            yield i

    def work(i: int) -> int:
        names.add(threading.current_thread().name)
        time.sleep(1e-3)
        return i

    results = ordered_map(work, items())
    assert next(results) == 0
    assert len(pulled) <= 2 * 2 + 1  # at most two items per thread in flight
    assert list(results) == list(range(1, 20))
    assert len(names) == 2 and all(n.startswith("loadid") for n in names)


def test_a_map_inside_the_work_runs_in_its_worker(threads):
    """Nested maps finish: with every worker waiting on queued work they would not."""
    threads(2)

    def inner(i: int) -> list[int]:
        return list(ordered_map(lambda j: i * 100 + j, range(5)))

    assert list(ordered_map(inner, range(8))) == [[i * 100 + j for j in range(5)]
                                                  for i in range(8)]


def test_one_thread_runs_in_the_caller(threads):
    threads(1)
    names = {n for n in ordered_map(lambda _: threading.current_thread().name, range(5))}
    assert names == {threading.current_thread().name}


def test_one_item_runs_in_the_caller_and_two_on_the_workers(threads):
    threads(2)
    me = threading.current_thread().name
    assert list(ordered_map(lambda _: threading.current_thread().name, [0])) == [me]
    assert list(ordered_map(lambda _: 1, [])) == []
    names = list(ordered_map(lambda _: threading.current_thread().name, range(2)))
    assert me not in names


def test_an_error_of_the_work_reaches_the_caller(threads):
    threads(2)

    def work(i: int) -> int:
        if i == 7:
            raise ValueError("item 7")
        return i

    got = []
    with pytest.raises(ValueError, match="item 7"):
        for r in ordered_map(work, range(30)):
            got.append(r)
    assert got == list(range(7))


def test_background_work_runs_on_a_worker_while_the_caller_goes_on(threads):
    threads(2)
    started = threading.Event()
    release = threading.Event()

    def work(x: int) -> tuple[int, str]:
        started.set()
        assert release.wait(5.0)  # the caller must get here first: it did not wait
        return x * 2, threading.current_thread().name

    pending = background(work, 21)
    assert started.wait(5.0)
    release.set()
    value, name = pending.result()
    assert value == 42 and name.startswith("loadid") and pending.result()[0] == 42


def test_background_error_is_raised_by_result(threads):
    threads(2)

    def fail() -> None:
        raise ValueError("in the background")

    pending = background(fail)
    with pytest.raises(ValueError, match="in the background"):
        pending.result()


def test_background_with_one_thread_or_from_a_worker_runs_when_asked(threads):
    threads(1)
    calls = []
    pending = background(lambda: calls.append(threading.current_thread().name) or 7)
    assert calls == [] and pending.result() == 7
    assert calls == [threading.current_thread().name]
    threads(2)

    def nested(_: int) -> bool:  # a worker waiting on work queued behind it would hang
        me = threading.current_thread().name
        return background(lambda: threading.current_thread().name).result() == me

    assert all(ordered_map(nested, range(4)))


def test_for_each_does_every_item_and_raises_the_first_error(threads):
    threads(2)
    out = np.zeros(30)

    def fill(i: int) -> None:  # each item its own element, as the passes write their columns
        out[i] = i + 1.0

    for_each(fill, range(30))
    np.testing.assert_array_equal(out, np.arange(1.0, 31.0))

    def fail(i: int) -> None:
        if i in (4, 9):
            raise ValueError(f"item {i}")

    with pytest.raises(ValueError, match="item 4"):
        for_each(fail, range(30))


@pytest.mark.parametrize("text", ["0", "-2", "two", "1.5"])
def test_a_bad_thread_setting_is_an_option_error(threads, text):
    threads(text)
    with pytest.raises(OptionError, match=f"{THREADS_VARIABLE}='{text}'.*positive integer"):
        thread_count()


def test_the_default_is_the_usable_cpus_capped(threads):
    threads(None)
    assert 1 <= thread_count() <= MAX_THREADS
    threads(" 6 ")
    assert thread_count() == 6


@pytest.mark.parametrize("model", ["net", "stacked"])
def test_a_batch_fit_gives_the_same_numbers_with_any_number_of_threads(threads, model):
    """Every sum over the chunks is taken in their order: bit-identical estimates."""
    rec = load(DATA / "thesis-sim.csv")
    fits = []
    for n in (1, 2, 3):
        threads(n)
        problem = make_problem(rec, model=model)
        fits.append(BatchLeastSquares(chunk_size=1700).fit(problem))
    for est in fits[1:]:
        np.testing.assert_array_equal(est.theta, fits[0].theta)
        np.testing.assert_array_equal(est.covariance, fits[0].covariance)
        assert est.details == fits[0].details


@pytest.mark.parametrize("n", [1, 2])
def test_wait_ends_a_started_call_and_runs_no_inline_one(threads, n):
    """Pending.wait: a call on a worker thread has ended when it returns, its error dropped;
    a call left to the calling thread (one thread) is not run at all."""
    threads(n)
    ended = []

    def slow_failure():
        time.sleep(0.1)
        ended.append(True)
        raise RuntimeError("dropped")

    background(slow_failure).wait()
    assert ended == ([True] if n == 2 else [])


def test_a_failed_stacked_fit_leaves_no_net_fit_running(threads, monkeypatch):
    """The net fit that a stacked fit runs beside itself has ended when the stacked fit's
    error reaches the caller (no work is left running behind a failed fit)."""
    threads(2)
    fit_measured = BatchLeastSquares._fit_measured
    ended = []

    def measured(self, data, y_all, net):
        if data.model.kind == "stacked":
            raise RuntimeError("stacked fit failed")
        time.sleep(0.2)  # the net fit, on its worker: slower than the failure
        est = fit_measured(self, data, y_all, net)
        ended.append(data.model.kind)
        return est

    monkeypatch.setattr(BatchLeastSquares, "_fit_measured", measured)
    problem = make_problem(load(DATA / "thesis-sim.csv"), model="stacked")
    with pytest.raises(RuntimeError, match="stacked fit failed"):
        BatchLeastSquares().fit(problem)
    assert ended == ["net"]


def test_a_failed_make_problem_leaves_no_kinematics_running(threads, monkeypatch):
    """make_problem computes the reference kinematics on a worker while it builds the model:
    when the model fails, the kinematics have ended by the time the error reaches the
    caller."""
    from loadid_cli.estimators import base

    threads(2)
    ended = []
    kinematics = base.reference_kinematics

    def slow(recording, settings=None):
        time.sleep(0.2)
        out = kinematics(recording, settings)
        ended.append(True)
        return out

    monkeypatch.setattr(base, "reference_kinematics", slow)
    with pytest.raises(EstimationError, match="model must be one of"):
        make_problem(load(DATA / "thesis-sim.csv"), model="bogus")
    assert ended == [True]


@pytest.mark.parametrize("fast", [False, True])
def test_a_replay_gives_the_same_trajectory_with_any_number_of_threads(threads, fast):
    """RecursiveLeastSquares.replay: the workers build the chunks' rows ahead of the
    recursion, which still takes them in order (compiled and numpy paths)."""
    if fast:
        pytest.importorskip("numba")
    from loadid_cli.estimators.recursive import RecursiveLeastSquares

    rec = load(DATA / "thesis-sim.csv")
    runs = []
    for n in (1, 2, 3):
        threads(n)
        problem = make_problem(rec, model="stacked")
        runs.append(RecursiveLeastSquares(chunk_size=1700, fast=fast).replay(problem))
    for run in runs[1:]:
        np.testing.assert_array_equal(run.estimate.theta, runs[0].estimate.theta)
        np.testing.assert_array_equal(run.trajectory.theta, runs[0].trajectory.theta)
        np.testing.assert_array_equal(run.trajectory.std, runs[0].trajectory.std)


def test_the_cli_names_a_bad_thread_setting(threads):
    from click.testing import CliRunner

    from loadid_cli.cli import main

    threads("many")
    res = CliRunner().invoke(main, ["estimate", str(DATA / "thesis-sim.csv")])
    assert res.exit_code == 2, res.output
    assert f"{THREADS_VARIABLE}='many'" in res.output
    assert "Traceback" not in res.output


_ARENAS = """
import ctypes, os, sys, tempfile, threading
from loadid_cli._parallel import share_malloc_arena
shared = share_malloc_arena() if sys.argv[1] == "share" else False

def work():  # allocate and free in every thread, as the passes do
    for _ in range(50):
        bytearray(1 << 16)

threads = [threading.Thread(target=work) for _ in range(4)]
for t in threads: t.start()
for t in threads: t.join()
libc = ctypes.CDLL(None)
libc.fopen.restype = ctypes.c_void_p
path = tempfile.mktemp()
fp = ctypes.c_void_p(libc.fopen(path.encode(), b"w"))
libc.malloc_info(0, fp)
libc.fclose(fp)
print(shared, open(path).read().count("<heap nr="))
os.remove(path)
"""


def _malloc_probe(script: str, mode: str, unset: tuple[str, ...], **env: str
                  ) -> tuple[str, int]:
    """``script`` in a fresh process without the variables ``unset`` (and with ``env``):
    the two words it prints, the second as an int."""
    clean = {k: v for k, v in os.environ.items() if k not in unset}
    out = subprocess.run([sys.executable, "-c", script, mode], capture_output=True,
                         text=True, check=True, env={**clean, **env})
    made, count = out.stdout.split()
    return made, int(count)


def _arenas(mode: str, **env: str) -> tuple[str, int]:
    return _malloc_probe(_ARENAS, mode, ("MALLOC_ARENA_MAX",), **env)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc arenas")
def test_the_program_keeps_the_threads_on_one_malloc_arena():
    """share_malloc_arena (called by loadid_cli.cli.run): threads that allocate use one arena
    (glibc's malloc_info lists one heap), where they would get their own; a user's
    MALLOC_ARENA_MAX is left alone."""
    shared, own = _arenas("own")
    if own < 2:
        pytest.skip("this malloc gives threads no arenas of their own")
    assert _arenas("share") == ("True", 1)
    assert _arenas("share", MALLOC_ARENA_MAX="4")[0] == "False"


_REFAULTS = """
import resource, sys
import numpy as np
from loadid_cli._parallel import keep_freed_memory
kept = keep_freed_memory() if sys.argv[1] == "keep" else False

def rounds(n):  # the arrays of a pass over a long log: several columns alive, then all freed
    for _ in range(n):
        columns = [np.ones(600_000 * 3) for _ in range(4)]  # 14 MB each, every page written
        del columns

rounds(1)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
rounds(20)
print(kept, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _refaults(mode: str, **env: str) -> tuple[str, int]:
    return _malloc_probe(_REFAULTS, mode, ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_",
                                           "GLIBC_TUNABLES"), **env)


@pytest.mark.slow  # fresh interpreters: seconds
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_the_program_reuses_freed_arrays_instead_of_new_pages():
    """keep_freed_memory (called by loadid_cli.cli.run): arrays of 14 MB freed and allocated
    again reuse the heap's memory, where glibc's defaults map new pages again (a page fault
    per 4 KiB); a user's setting is left alone."""
    kept, faults = _refaults("keep")
    _, default = _refaults("default")
    pages = 20 * 4 * 600_000 * 3 * 8 // 4096  # the faults of mapping every round afresh
    if default < pages // 20:
        pytest.skip("this malloc reuses the freed arrays by itself")
    assert kept == "True"
    assert faults < default // 10, (faults, default)
    assert _refaults("keep", MALLOC_TRIM_THRESHOLD_="1048576")[0] == "False"
    assert _refaults("keep", GLIBC_TUNABLES="glibc.malloc.mmap_threshold=65536")[0] == "False"


_WARMED = """
import resource, sys
import numpy as np
from loadid_cli._parallel import keep_freed_memory, share_malloc_arena, warm_heap
share_malloc_arena()
keep_freed_memory()
thread = warm_heap(64 << 20) if sys.argv[1] == "warm" else None
if thread is not None:
    thread.join()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
columns = [np.ones(600_000 * 3) for _ in range(4)]  # 14 MB each, every page written
print(thread is not None, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _warmed(mode: str, **env: str) -> tuple[str, int]:
    return _malloc_probe(_WARMED, mode, ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_",
                                         "GLIBC_TUNABLES", "MALLOC_ARENA_MAX"), **env)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_warmed_heap_serves_the_arrays_that_follow_without_page_faults():
    """warm_heap (called by the loadid program before a large read): the arrays allocated
    after it reuse the pages it wrote, where new heap memory faults a page at a time."""
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("warm_heap needs a second CPU")
    warmed, faults = _warmed("warm")
    _, cold = _warmed("cold")
    pages = 4 * 600_000 * 3 * 8 // 4096
    if cold < pages // 20:
        pytest.skip("this system maps new memory without a fault per page")
    assert warmed == "True"
    assert faults < cold // 10, (faults, cold)


def test_warm_heap_starts_nothing_it_cannot_use(monkeypatch):
    """No thread without keep_freed_memory's settings (freed blocks would go back to the
    system) or share_malloc_arena's (they would stay in the thread's arena), with one usable
    CPU (it would slow the imports it runs beside), or for a small read."""
    import loadid_cli._parallel as par

    monkeypatch.setattr(par, "_arena_shared", True)
    monkeypatch.setattr(par, "_freed_memory_kept", False)
    assert par.warm_heap(1 << 30) is None
    monkeypatch.setattr(par, "_freed_memory_kept", True)
    monkeypatch.setattr(par, "_arena_shared", False)
    assert par.warm_heap(1 << 30) is None
    monkeypatch.setattr(par, "_arena_shared", True)
    assert par.warm_heap(par._MIN_WARM_BYTES - 1) is None
    monkeypatch.setattr(par, "_usable_cpus", lambda: 1)
    assert par.warm_heap(1 << 30) is None
    monkeypatch.setattr(par, "_usable_cpus", lambda: 2)
    started = []

    class Thread:  # records the start, writes nothing
        def __init__(self, target, name, daemon):
            self.target, self.daemon = target, daemon

        def start(self):
            started.append(self.target)

    monkeypatch.setattr(par.threading, "Thread", Thread)
    thread = par.warm_heap(1 << 40)
    assert isinstance(thread, Thread) and thread.daemon and len(started) == 1


_FORK = """
import os, sys
os.environ["LOADID_NUM_THREADS"] = "2"
from loadid_cli._parallel import ordered_map
assert list(ordered_map(abs, range(-5, 0))) == [5, 4, 3, 2, 1]  # the parent's pool exists
pid = os.fork()
if pid == 0:  # the child maps too (a process pool's worker, loadid batch --jobs)
    ok = list(ordered_map(lambda i: i * i, range(20))) == [i * i for i in range(20)]
    os._exit(0 if ok else 3)
_, status = os.waitpid(pid, 0)
print(os.waitstatus_to_exitcode(status))
"""


@pytest.mark.skipif(not hasattr(os, "fork"), reason="fork")
def test_a_forked_child_maps_on_threads_of_its_own():
    out = subprocess.run([sys.executable, "-c", _FORK], capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout.split() == ["0"]


def test_one_blas_thread_limits_the_blas_unless_it_was_started_with_one(monkeypatch):
    """_parallel.one_blas_thread: threadpoolctl's limit of one BLAS thread, skipped when the
    program started the BLAS with one thread (note_one_blas_thread)."""
    import loadid_cli._parallel as par

    calls = []

    class Controller:
        @contextlib.contextmanager
        def limit(self, **kwargs):
            calls.append(kwargs)
            yield

    monkeypatch.setattr(par, "_blas_controller", Controller)
    monkeypatch.setattr(par, "_one_blas_thread", False)
    with par.one_blas_thread():
        pass
    assert calls == [{"limits": 1, "user_api": "blas"}]
    par.note_one_blas_thread()
    with par.one_blas_thread():
        pass
    assert len(calls) == 1


def test_the_blas_libraries_are_found_again_after_an_import(monkeypatch):
    """_blas_controller keeps threadpoolctl's controller until sys.modules grows, and its
    limit is threadpoolctl's own (the BLAS at one thread inside, as before after)."""
    import threadpoolctl

    import loadid_cli._parallel as par

    monkeypatch.setattr(par, "_controller", None)
    first = par._blas_controller()
    assert isinstance(first, threadpoolctl.ThreadpoolController)
    assert par._blas_controller() is first
    monkeypatch.setitem(sys.modules, "loadid_test_fake_module", types.ModuleType("fake"))
    again = par._blas_controller()
    assert again is not first and par._blas_controller() is again
    monkeypatch.setattr(par, "_one_blas_thread", False)
    before = [i["num_threads"] for i in threadpoolctl.threadpool_info()
              if i["user_api"] == "blas"]
    with par.one_blas_thread():
        inside = [i["num_threads"] for i in threadpoolctl.threadpool_info()
                  if i["user_api"] == "blas"]
    after = [i["num_threads"] for i in threadpoolctl.threadpool_info()
             if i["user_api"] == "blas"]
    assert inside == [1] * len(before) and after == before
