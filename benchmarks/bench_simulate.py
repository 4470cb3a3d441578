"""Benchmark: ``loadid simulate --preset thesis-sim``, compiled loop against the numpy reference.

Run on demand (not part of the tests)::

    python benchmarks/bench_simulate.py            # everything (about 2 minutes)
    python benchmarks/bench_simulate.py --quick    # no cold compile, a short reference run

The target of issue 13: two arms at 1 kHz with the estimator in the loop at least 20× faster
than real time, so that thesis-sim's 30 s take at most 1.5 s, judged on the first call in a
fresh process as a user runs it (the numba kernels cached on disk by an earlier run).

1. **Floor:** a fresh Python that only imports numpy, click and scipy.spatial (which every run
   needs for its rotations), with BLAS's default threads and with one BLAS thread (as the
   ``loadid`` program runs, ``loadid_cli.cli.run``), then also numba: what no change to loadid
   can remove.
2. **First call, fresh process** (the target): ``loadid simulate --preset thesis-sim -o
   OUT.csv`` in a new process, best of ``--repeat`` runs: interpreter start, imports, loading
   the cached kernels, the 30 000 control steps and writing the 6001-row CSV. Beside it the
   same run through the library (``simulate(load_scenario("thesis-sim"))``, no CSV).
3. **Cold:** the CLI run with an empty ``NUMBA_CACHE_DIR``, so the first-call compilation of
   the kernels is in the figure (what the very first run on a machine costs).
4. **Several seeds:** ``--seeds 0-4`` in one process (set-up and kernels shared): time per run.
5. **The loop, warm**, in this process, and **the numpy reference** (``fast=False``) over
   ``--reference-seconds`` of the same scenario (its cost is linear in the steps): the
   speed-up, and the largest difference between the two logs over that span.

Wall-clock figures depend on the other load of the machine (printed, as the load average);
the process CPU times are printed beside them. The real-time factors are 30 s divided by the
best wall time.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np
from _common import target  # benchmarks/ is on the path of a script run from it

from loadid_cli.simulate import fast
from loadid_cli.simulate.engine import simulate
from loadid_cli.simulate.scenario import load_scenario

PRESET = "thesis-sim"
TARGET = 20.0  # × real time

_FLOOR = "import numpy, click\nfrom scipy.spatial.transform import Rotation\n"
_FLOOR_NUMBA = _FLOOR + "import numba\n"
_LIBRARY_RUN = (
    "from loadid_cli.simulate.engine import simulate\n"
    "from loadid_cli.simulate.scenario import load_scenario\n"
    f"simulate(load_scenario({PRESET!r}))\n"
)


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _fresh(argv: list[str], cache: str | None = None,
           extra: dict[str, str] | None = None) -> tuple[float, float]:
    """Wall and CPU seconds of ``python argv`` in a new process (``{tmp}``: a fresh folder).

    ``cache`` sets ``NUMBA_CACHE_DIR`` (an empty folder: the kernels are compiled); ``extra``
    adds variables to the environment.
    """
    env = dict(os.environ, **(extra or {}))
    with tempfile.TemporaryDirectory() as tmp:
        if cache is not None:
            env["NUMBA_CACHE_DIR"] = cache.replace("{tmp}", tmp)
        argv = [a.replace("{tmp}", tmp) for a in argv]
        c0, t0 = _children_cpu(), time.perf_counter()
        subprocess.run([sys.executable, *argv], check=True, env=env,
                       stdout=subprocess.DEVNULL)
        return time.perf_counter() - t0, _children_cpu() - c0


def _best(argv: list[str], repeat: int,
          extra: dict[str, str] | None = None) -> tuple[float, float]:
    """The best wall time of ``repeat`` fresh runs and the best CPU time."""
    runs = [_fresh(argv, extra=extra) for _ in range(repeat)]
    return min(w for w, _ in runs), min(c for _, c in runs)


def _timed(scenario, use_fast: bool):
    c0, t0 = time.process_time(), time.perf_counter()
    result = simulate(scenario, fast=use_fast)
    return result, time.perf_counter() - t0, time.process_time() - c0


def _max_difference(a, b) -> float:
    worst = 0.0
    for sa, sb in zip(a.recording.sensors, b.recording.sensors, strict=True):
        scale = max(1.0, np.abs(sb.wrench).max())
        worst = max(worst, np.abs(sa.wrench - sb.wrench).max() / scale)
    return worst


def _blas_threads() -> str:
    names = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    chosen = [f"{v}={os.environ[v]}" for v in names if v in os.environ]
    return ", ".join(chosen) if chosen else "BLAS threads: the library's default"


def _load() -> str:
    return "load average " + ", ".join(f"{x:.1f}" for x in os.getloadavg()) + \
        f" on {os.cpu_count()} cores"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="skip the cold compile; 1 s of reference; 3 repeats")
    parser.add_argument("--repeat", type=int, default=None,
                        help="fresh-process runs per figure, the best is kept (default 5, "
                             "--quick 3)")
    parser.add_argument("--reference-seconds", type=float, default=None,
                        help="simulated seconds of the numpy reference run (default 5, "
                             "--quick 1)")
    args = parser.parse_args()
    if not fast.AVAILABLE:
        sys.exit("numba is not installed: pip install 'loadid[fast]'")
    repeat = args.repeat or (3 if args.quick else 5)
    ref_seconds = args.reference_seconds or (1.0 if args.quick else 5.0)

    full = load_scenario(PRESET)
    steps = int(round(full.duration * full.control.rate))
    print(f"bench_simulate: {PRESET}, {full.duration:g} s at {full.control.rate:g} Hz "
          f"({steps} steps), {len(full.arms)} arms, estimator "
          f"{'on' if full.control.estimator else 'off'}; {_load()}; best of {repeat}")
    simulate(load_scenario(PRESET, duration=0.01))  # make sure the kernels are cached

    one = {"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}  # as the loadid program runs
    floor_w, floor_c = _best(["-c", _FLOOR], repeat)
    floor_1w, floor_1c = _best(["-c", _FLOOR], repeat, extra=one)
    floor_nw, floor_nc = _best(["-c", _FLOOR_NUMBA], repeat, extra=one)
    print(f"1. floor, a fresh python importing numpy, click, scipy.spatial: {floor_w:.2f} s "
          f"wall, {floor_c:.2f} s CPU ({_blas_threads()}); with one BLAS thread, as loadid "
          f"runs: {floor_1w:.2f} s wall, {floor_1c:.2f} s CPU; with numba too: "
          f"{floor_nw:.2f} s wall, {floor_nc:.2f} s CPU")

    cli = ["-m", "loadid_cli", "simulate", "--preset", PRESET, "-q", "-o", "{tmp}/sim.csv"]
    cli_w, cli_c = _best(cli, repeat)
    lib_w, lib_c = _best(["-c", _LIBRARY_RUN], repeat)
    print(f"2. loadid simulate --preset {PRESET} -o sim.csv, fresh process, cached kernels: "
          f"{cli_w:.2f} s wall, {cli_c:.2f} s CPU -> {full.duration / cli_w:.1f}x real time "
          f"(wall), {full.duration / cli_c:.1f}x (CPU); of which the floor with numba "
          f"{floor_nc:.2f} s CPU")
    print(f"   the library call simulate(load_scenario({PRESET!r})), fresh process: "
          f"{lib_w:.2f} s wall, {lib_c:.2f} s CPU -> {full.duration / lib_w:.1f}x real time")

    cold = None
    if not args.quick:
        cold = _fresh(cli, cache="{tmp}/numba-cache")
        print(f"3. the same CLI run with an empty numba cache (kernels compiled first): "
              f"{cold[0]:.1f} s wall, {cold[1]:.1f} s CPU -> {full.duration / cold[0]:.2f}x "
              "real time; once per machine and numba version")
    else:
        print("3. cold compile skipped (--quick)")

    n_seeds = 5
    seeds_w, seeds_c = _fresh(cli[:-2] + ["--seeds", f"0-{n_seeds - 1}", "-o",
                                          "{tmp}/sim-{seed}.csv"])
    print(f"4. --seeds 0-{n_seeds - 1} in one fresh process: {seeds_w:.2f} s wall, "
          f"{seeds_c:.2f} s CPU, {seeds_w / n_seeds:.2f} s per run -> "
          f"{n_seeds * full.duration / seeds_w:.1f}x real time")

    res_fast, wall_f, cpu_f = _timed(full, True)
    print(f"5. compiled loop, warm, {steps} steps, set-up and assembly included: {wall_f:.2f} s "
          f"wall ({1e6 * wall_f / steps:.1f} us per step), {cpu_f:.2f} s CPU "
          f"-> {full.duration / wall_f:.1f}x real time (wall)")
    ref_sc = load_scenario(PRESET, duration=ref_seconds)
    ref_steps = int(round(ref_sc.duration * ref_sc.control.rate))
    res_ref, wall_r, cpu_r = _timed(ref_sc, False)
    same, _, _ = _timed(ref_sc, True)
    print(f"   numpy reference, {ref_steps} steps: {wall_r:.2f} s wall "
          f"({1e6 * wall_r / ref_steps:.0f} us per step), {cpu_r:.2f} s CPU; largest log "
          f"difference compiled vs reference {_max_difference(same, res_ref):.1e} (relative "
          "to the largest wrench)")
    speed_wall = (wall_r / ref_steps) / (wall_f / steps)
    speed_cpu = (cpu_r / ref_steps) / (cpu_f / steps)
    print(f"   speed-up of the compiled run against the reference: {speed_wall:.1f}x (wall), "
          f"{speed_cpu:.1f}x (CPU)")
    print(f"   ({_load()})")

    target(f"simulate {PRESET} {full.duration:g} s, fresh process (CLI, cached kernels, "
           f"wall, best of {repeat})", full.duration / cli_w, ">=", TARGET)
    target(f"simulate {PRESET} {full.duration:g} s, fresh process (CLI, cached kernels, "
           "CPU time)", full.duration / cli_c, ">=", TARGET)
    if cold is not None:
        print(f"(cold, kernels compiled in the run: {full.duration / cold[0]:.2f}x real time, "
              f"{cold[0]:.1f} s wall; not a target)")
    del res_fast


if __name__ == "__main__":
    main()
