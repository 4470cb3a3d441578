"""Benchmark: ``loadid simulate --preset thesis-sim``, compiled loop against the numpy reference.

Run on demand (not part of the tests)::

    python benchmarks/bench_simulate.py                  # cached kernels (as users run it)
    python benchmarks/bench_simulate.py --cold           # count the numba compilation too
    python benchmarks/bench_simulate.py --reference-seconds 30   # the full reference run

The target of issue 13: two arms at 1 kHz with the estimator in the loop at least 20× faster
than real time, so that thesis-sim's 30 s take at most 1.5 s.

1. **First call, fresh process:** the 30 s run through the library in a new Python process:
   interpreter start, imports, loading (or, with ``--cold``, compiling) the numba kernels and
   the run; then the CLI command ``loadid simulate --preset thesis-sim -o OUT.csv``, which
   also writes the CSV. With ``--cold`` the kernels are compiled into an empty temporary
   ``NUMBA_CACHE_DIR``, so the compile time is in the figures.
2. **The loop, warm:** the 30 s run in this process, compiled (``fast=True``).
3. **The numpy reference** (``fast=False``), measured in this run over
   ``--reference-seconds`` of the same scenario (its cost is linear in the number of steps),
   and the largest difference between the two logs over that span.

It prints the times, the speed-ups against the reference, the real-time factors and PASS or
FAIL against the target. Wall-clock figures depend on the other load of the machine; the
process CPU times are printed beside them.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from loadid_cli.simulate import fast
from loadid_cli.simulate.engine import simulate
from loadid_cli.simulate.scenario import load_scenario

PRESET = "thesis-sim"
TARGET = 20.0  # × real time


_LIBRARY_RUN = (
    "from loadid_cli.simulate.engine import simulate\n"
    "from loadid_cli.simulate.scenario import load_scenario\n"
    f"simulate(load_scenario({PRESET!r}))\n"
)


def _fresh(argv: list[str], cold: bool) -> tuple[float, float]:
    """Wall and CPU seconds of ``python argv`` in a fresh process."""
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as tmp:
        if cold:
            env["NUMBA_CACHE_DIR"] = str(Path(tmp) / "numba-cache")
        argv = [a.replace("{tmp}", tmp) for a in argv]
        before = os.times()
        t0 = time.perf_counter()
        subprocess.run([sys.executable, *argv], check=True, env=env)
        wall = time.perf_counter() - t0
        after = os.times()
    return wall, (after.children_user - before.children_user
                  + after.children_system - before.children_system)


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cold", action="store_true",
                        help="compile the kernels in the end-to-end run (empty cache)")
    parser.add_argument("--reference-seconds", type=float, default=5.0,
                        help="simulated seconds of the numpy reference run (default 5)")
    args = parser.parse_args()
    if not fast.AVAILABLE:
        sys.exit("numba is not installed: pip install 'loadid[fast]'")

    full = load_scenario(PRESET)
    steps = int(round(full.duration * full.control.rate))
    kernels = " (kernels compiled: empty cache)" if args.cold else " (cached kernels)"
    wall_lib, cpu_lib = _fresh(["-c", _LIBRARY_RUN], args.cold)
    print(f"1. simulate(load_scenario({PRESET!r})) in a fresh process{kernels}: "
          f"{wall_lib:.2f} s wall, {cpu_lib:.2f} s CPU for {full.duration:g} s simulated, "
          f"imports included -> {full.duration / wall_lib:.1f}x real time (wall), "
          f"{full.duration / cpu_lib:.1f}x (CPU)")
    wall_e2e, cpu_e2e = _fresh(["-m", "loadid_cli", "simulate", "--preset", PRESET, "-q",
                                "-o", "{tmp}/sim.csv"], args.cold)
    print(f"   loadid simulate --preset {PRESET} -o sim.csv (the CLI, writing the 6001-row "
          f"CSV): {wall_e2e:.2f} s wall, {cpu_e2e:.2f} s CPU -> "
          f"{full.duration / wall_e2e:.1f}x real time (wall)")

    simulate(load_scenario(PRESET, duration=0.01), fast=True)  # load the kernels
    res_fast, wall_f, cpu_f = _timed(full, True)
    print(f"2. compiled loop, {steps} steps: {wall_f:.2f} s wall ({1e6 * wall_f / steps:.1f} us "
          f"per step), {cpu_f:.2f} s CPU ({1e6 * cpu_f / steps:.1f} us per step) -> "
          f"{full.duration / wall_f:.1f}x real time (wall)")

    ref_sc = load_scenario(PRESET, duration=args.reference_seconds)
    ref_steps = int(round(ref_sc.duration * ref_sc.control.rate))
    res_ref, wall_r, cpu_r = _timed(ref_sc, False)
    same, _, _ = _timed(ref_sc, True)
    print(f"3. numpy reference, {ref_steps} steps: {wall_r:.2f} s wall "
          f"({1e6 * wall_r / ref_steps:.0f} us per step), {cpu_r:.2f} s CPU "
          f"({1e6 * cpu_r / ref_steps:.0f} us per step); largest log difference compiled vs "
          f"reference {_max_difference(same, res_ref):.1e} (relative to the largest wrench)")
    speed_wall = (wall_r / ref_steps) / (wall_f / steps)
    speed_cpu = (cpu_r / ref_steps) / (cpu_f / steps)
    print(f"   speed-up of the loop against the reference: {speed_wall:.1f}x (wall), "
          f"{speed_cpu:.1f}x (CPU)")
    factor = full.duration / wall_lib
    verdict = "PASS" if factor >= TARGET else "FAIL"
    print(f"target: the {PRESET} run >= {TARGET:g}x real time in a fresh process (imports and "
          f"kernel {'compilation' if args.cold else 'loading'} included): {factor:.1f}x "
          f"-> {verdict}; warm loop {full.duration / wall_f:.1f}x; CLI with the CSV "
          f"{full.duration / wall_e2e:.1f}x")
    del res_fast


if __name__ == "__main__":
    main()
