"""Shared pieces of the benchmarks: the long canonical logs and the PASS/FAIL target lines.

Every benchmark prints its targets as lines of the form::

    TARGET <name>: <measured> (target <op> <limit>) PASS

which ``benchmarks/bench_all.py`` collects. The figures are ratios against a baseline measured
in the same run (these machines are noisy); the absolute times are printed beside them.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

__all__ = ["CACHE", "target", "long_csv", "fresh_process", "tiled_recording"]

#: Where generated logs are kept between runs (``LOADID_BENCH_CACHE`` overrides it).
CACHE = Path(os.environ.get("LOADID_BENCH_CACHE", "/tmp/loadid-bench"))


def _write_bytecode() -> None:
    """Write loadid's bytecode (``__pycache__``), as its first import or ``pip install`` does.

    Python writes it at the first import unless ``PYTHONDONTWRITEBYTECODE`` is set, as it is
    on the development machines; there every fresh process of a benchmark would compile
    loadid's modules from source, a cost that a user's runs pay only once. The libraries
    (numpy, pandas, ...) have theirs from ``pip install``, so both sides of a ratio load
    bytecode.
    """
    import compileall

    import loadid_cli

    compileall.compile_dir(Path(loadid_cli.__file__).parent, quiet=1)


_write_bytecode()


def target(name: str, measured: float, op: str, limit: float, unit: str = "x") -> bool:
    """Print one ``TARGET`` line and return whether it passes (``op`` is ``<=`` or ``>=``)."""
    ok = measured <= limit if op == "<=" else measured >= limit
    print(f"TARGET {name}: {measured:.3g}{unit} (target {op} {limit:g}{unit}) "
          f"{'PASS' if ok else 'FAIL'}", flush=True)
    return ok


def tiled_recording(minutes: float = 10.0, rate: float = 1000.0):
    """The thesis-sim motion simulated at ``rate`` and tiled to ``minutes`` (two arms)."""
    from scipy.spatial.transform import Rotation

    from loadid_cli.simulate.engine import simulate
    from loadid_cli.simulate.scenario import load_scenario
    from loadid_cli.types import Recording, SensorStream

    rec = simulate(load_scenario("thesis-sim", output_rate=rate)).recording
    n = rec.t.size
    reps = int(np.ceil(minutes * 60.0 * rate / n))
    dt = 1.0 / rate
    t = (np.arange(n * reps) * dt)[: int(round(minutes * 60.0 * rate))]
    size = t.size
    sensors = []
    for s in rec.sensors:
        kw = {}
        for f in dataclasses.fields(s):
            v = getattr(s, f.name)
            if isinstance(v, np.ndarray) and v.shape[:1] == (n,):
                kw[f.name] = np.concatenate([v] * reps)[:size]
            elif isinstance(v, Rotation):
                kw[f.name] = Rotation.from_quat(np.concatenate([v.as_quat()] * reps)[:size])
            else:
                kw[f.name] = v
        sensors.append(SensorStream(**kw))
    return Recording(t=t, sensors=tuple(sensors), reference=rec.reference, gravity=rec.gravity)


def long_csv(minutes: float = 10.0) -> Path:
    """The canonical CSV of :func:`tiled_recording` (cached: about 400 MB for 10 minutes)."""
    from loadid_cli.io.csv import write_csv

    CACHE.mkdir(parents=True, exist_ok=True)
    path = CACHE / f"tiled-{minutes:g}min.csv"
    if not path.exists():
        tmp = path.with_suffix(".tmp")
        write_csv(tiled_recording(minutes), tmp, extras=False)
        tmp.replace(path)
    return path


def fresh_process(argv: list[str], env: dict | None = None) -> tuple[float, float]:
    """Wall seconds and peak RSS (MiB) of ``argv`` run in a new process.

    The peak RSS is the child's ``ru_maxrss``, measured by a tiny wrapper so that only that
    one child is counted.
    """
    wrapper = ("import resource, subprocess, sys, time\n"
               "t0 = time.perf_counter()\n"
               "r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL)\n"
               "dt = time.perf_counter() - t0\n"
               "m = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss\n"
               "print(dt, m / 1024, r.returncode)\n")
    out = subprocess.run([sys.executable, "-c", wrapper, *argv], capture_output=True,
                         text=True, check=True, env=env)
    dt, mib, rc = out.stdout.split()
    if int(rc) != 0:
        raise RuntimeError(f"{' '.join(argv)} exited with {rc}")
    return float(dt), float(mib)

