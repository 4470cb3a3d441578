"""Benchmark: the wall time of the README's default test command, ``pytest``.

Run on demand (not part of the tests)::

    python benchmarks/bench_tests.py            # best of two runs (about two minutes)
    python benchmarks/bench_tests.py --quick    # one run
    python benchmarks/bench_tests.py --cold     # and one run with an empty numba cache

The target of issue 13: ``pytest`` (the default set: every test not marked
``@pytest.mark.slow``) within 60 s on a two-core machine. Each run is a fresh process started
from the repository's root, as a developer runs it; the numba kernels are those cached on disk
by earlier runs (``--cold`` adds a run with an empty ``NUMBA_CACHE_DIR``, what the very first
run on a machine costs). Printed beside the wall time: the CPU time of the run (user + system,
of pytest and its pytest-xdist workers, one per core: ``-n auto`` in pyproject.toml), and that
time divided by the number of workers, the least wall time the run could take on an idle
machine (a second TARGET line holds it to the same limit, for a machine that others load); the
load average, and the number of tests in the default and the slow set (the slow set is what the
default run deselects; CI runs it with ``pytest -m slow``).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: the README's test command (``-q`` only shortens what it prints)
COMMAND = [sys.executable, "-m", "pytest", "-q"]


def _run(env: dict | None = None) -> tuple[float, float, dict[str, int], int]:
    """Wall and CPU seconds of one default run, the counts of its summary line, its exit code."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(COMMAND, cwd=ROOT, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    lines = proc.stdout.strip().splitlines()
    summary = lines[-1] if lines else ""
    counts = {k: int(n) for n, k in re.findall(r"(\d+) (passed|failed|skipped|deselected|"
                                               r"errors?|xfailed|xpassed)", summary)}
    if proc.returncode != 0:
        print(f"  the run exited with {proc.returncode}: {summary.strip('= ')}", flush=True)
    return wall, cpu, counts, proc.returncode


def _collected(marker: str) -> int:
    """Number of tests that ``pytest -m marker`` selects (collected in one process)."""
    proc = subprocess.run([*COMMAND, "--collect-only", "-n", "0", "-m", marker], cwd=ROOT,
                          capture_output=True, text=True)
    found = re.findall(r"(\d+)(?:/\d+)? tests? collected", proc.stdout)
    return int(found[-1]) if found else -1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one run instead of the best of two")
    ap.add_argument("--repeat", type=int, default=2, help="runs; the best wall time counts")
    ap.add_argument("--cold", action="store_true",
                    help="also one run with an empty numba cache (first run on a machine)")
    args = ap.parse_args()
    repeat = 1 if args.quick else max(1, args.repeat)

    print(f"command: {' '.join(['python', *COMMAND[1:]])} (in {ROOT}); "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores", flush=True)
    runs = []
    for k in range(repeat):
        wall, cpu, counts, rc = _run()
        runs.append((wall, cpu, counts))
        print(f"  run {k + 1}: {wall:.1f} s wall, {cpu:.1f} s CPU; {counts}", flush=True)
    wall, _, counts = min(runs, key=lambda r: r[0])
    cpu = min(r[1] for r in runs)
    ran = sum(v for k, v in counts.items() if k != "deselected")
    slow = _collected("slow")
    workers = os.cpu_count() or 1
    print(f"default set: {ran} tests; slow set (deselected, `pytest -m slow`): {slow} tests; "
          f"load average now {os.getloadavg()[0]:.2f}")
    print(f"best: {wall:.1f} s wall; least CPU: {cpu:.1f} s over {workers} workers, "
          f"{cpu / workers:.1f} s each (the least wall time on an idle machine)")
    if args.cold:
        with tempfile.TemporaryDirectory(prefix="loadid-numba-") as cache:
            cold_wall, cold_cpu, _, _ = _run(dict(os.environ, NUMBA_CACHE_DIR=cache))
        print(f"cold numba cache: {cold_wall:.1f} s wall, {cold_cpu:.1f} s CPU")
    _common.target("pytest default set wall", wall, "<=", 60, "s")
    # the same limit on the CPU time of that run per worker: the least wall time it could take
    # on an idle machine, which the others' load does not change
    _common.target("pytest default set CPU per worker (idle wall, lower bound)", cpu / workers,
                   "<=", 60, "s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
