"""Run every benchmark of issue 13 and print each target's figure with PASS or FAIL.

Run on demand (not part of the tests)::

    python benchmarks/bench_all.py            # every benchmark, in turn
    python benchmarks/bench_all.py --quick    # the benchmarks' quick variants
    python benchmarks/bench_all.py --only bench_rls bench_simulate

Each benchmark script runs in its own process, one after the other (running them side by side
would make them measure each other). A script reports a target as a line
``TARGET <name>: <figure> (target <op> <limit>) PASS|FAIL``
(:func:`benchmarks._common.target`); every figure is a ratio against a baseline measured in the
same run, or an absolute limit the issue sets. The summary at the end lists every such line; the
exit code is 1 when a target fails or a script crashes.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: The scripts, in the order they run, and whether each takes ``--quick``.
SCRIPTS = ("bench_batch", "bench_rls", "bench_mcap", "bench_simulate", "bench_tests")


def _run(name: str, quick: bool) -> tuple[list[str], int, float]:
    path = HERE / f"{name}.py"
    argv = [sys.executable, str(path)]
    if quick and "--quick" in path.read_text(encoding="utf-8"):
        argv.append("--quick")
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=HERE.parent)
    lines = []
    assert proc.stdout is not None
    for line in proc.stdout:
        print(f"  {line}", end="", flush=True)
        if line.startswith("TARGET "):
            lines.append(line.strip())
    rc = proc.wait()
    return lines, rc, time.perf_counter() - t0


def machine() -> str:
    """One line naming the machine a run measured: its CPU model, the CPUs the run may use, the
    load average, and the versions of Python and the libraries that set the floors.

    The absolute targets (µs per call, seconds, real-time factors) depend on the hardware, and
    the ratios somewhat too (a slower core stretches Python's share of a run more than a C
    parse): two runs' figures compare only on the same line.
    """
    import os
    import platform
    from importlib import metadata

    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            first = fh.read().split("\n\n", 1)[0]  # the first CPU's fields
        info = dict(ln.split(":", 1) for ln in first.splitlines() if ":" in ln)
        info = {k.strip(): v.strip() for k, v in info.items()}
        # a virtual machine's model name may be only the vendor's ("AMD EPYC"): the family
        # and model numbers tell the generation
        model = (f"{info.get('model name', model)} (family {info.get('cpu family', '?')}, "
                 f"model {info.get('model', '?')}, {info.get('cpu MHz', '?')} MHz)")
    except (OSError, ValueError):
        pass
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    versions = []
    for dist in ("numpy", "pandas", "scipy", "numba"):  # from the metadata: nothing imported
        try:
            versions.append(f"{dist} {metadata.version(dist)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{dist} missing")
    return (f"{model}; {cpus} usable CPUs; load average {load}; Python "
            f"{platform.python_version()}, {', '.join(versions)}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the benchmarks' quick variants")
    ap.add_argument("--only", nargs="+", choices=SCRIPTS, help="run only these scripts")
    args = ap.parse_args()
    summary: list[str] = []
    failed = False
    host = machine()
    print(f"== machine: {host}", flush=True)
    for name in args.only or SCRIPTS:
        if not (HERE / f"{name}.py").exists():
            summary.append(f"{name}: script missing")
            failed = True
            continue
        print(f"== {name}", flush=True)
        lines, rc, dt = _run(name, args.quick)
        print(f"== {name}: exit {rc}, {dt:.0f} s", flush=True)
        if rc != 0:
            summary.append(f"{name}: exit code {rc}")
            failed = True
        if not lines:
            summary.append(f"{name}: printed no TARGET line")
        summary.extend(f"{name}: {line}" for line in lines)
        failed |= any(line.endswith("FAIL") for line in lines)
    print(f"\nSummary of the targets ({host}):")
    for line in summary:
        print(f"  {line}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
