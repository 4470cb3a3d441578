"""``loadid batch`` on a demo fleet: --jobs 2 against --jobs 1, and Dask against local.

    python benchmarks/bench_fleet.py [--n 200]

Prints the speed-up of two local processes over one, measured in the same run (target ≥ 1.7×
on a 2-core machine), and whether a local Dask cluster of two workers gives identical results.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from loadid_cli.batch import BatchOptions, EstimateSettings, run_batch  # noqa: E402
from loadid_cli.simulate.fleet import make_demo_fleet  # noqa: E402

TARGET = 1.7


def _probe(_: int) -> float:
    """Pure numpy work of the size of one short log, on one BLAS thread."""
    import numpy as np
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)
    a = np.random.default_rng(0).normal(size=(600, 6, 10))
    return float(sum(np.einsum("tij,tik->jk", a, a).sum() for _ in range(300)))


def _machine_scaling() -> float:
    """How much faster two processes run independent CPU work than one, on this machine now.

    The ceiling of any two-process speed-up here: a VM's two vCPUs may share a core or a host.
    """
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    started = time.perf_counter()
    for k in range(6):
        _probe(k)
    one = time.perf_counter() - started
    with ProcessPoolExecutor(2, mp_context=get_context("fork")) as pool:
        list(pool.map(_probe, [0, 1]))  # start the workers
        started = time.perf_counter()
        list(pool.map(_probe, range(6)))
        two = time.perf_counter() - started
    return one / two


def _timed(logs: Path, out: Path, options: BatchOptions):
    started = time.perf_counter()
    outcome = run_batch([str(logs)], out, EstimateSettings(), options)
    return outcome, time.perf_counter() - started


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp) / "logs"
        make_demo_fleet(logs, args.n)
        one, t1 = _timed(logs, Path(tmp) / "j1", BatchOptions(jobs=1))
        two, t2 = _timed(logs, Path(tmp) / "j2", BatchOptions(jobs=2))
        ratio = t1 / t2
        print(f"{args.n} logs: --jobs 1 {t1:.2f} s, --jobs 2 {t2:.2f} s, speed-up "
              f"{ratio:.2f}× (target ≥ {TARGET}×) {'PASS' if ratio >= TARGET else 'FAIL'}")
        print(f"this machine's own two-process scaling of pure numpy work, same run: "
              f"{_machine_scaling():.2f}×")
        same = {r.job.path: r.estimate for r in one.results} == {
            r.job.path: r.estimate for r in two.results}
        print(f"--jobs 2 results identical to --jobs 1: {same}")
        try:
            dask, td = _timed(logs, Path(tmp) / "dask", BatchOptions(dask="local"))
        except Exception as err:  # noqa: BLE001 - dask is an optional extra
            print(f"--dask local: not run ({err})")
            return
        same = {r.job.path: r.estimate for r in one.results} == {
            r.job.path: r.estimate for r in dask.results}
        print(f"--dask local (2 workers): {td:.2f} s, speed-up {t1 / td:.2f}×, results "
              f"identical to --jobs 1: {same} {'PASS' if same else 'FAIL'}")


if __name__ == "__main__":
    main()
