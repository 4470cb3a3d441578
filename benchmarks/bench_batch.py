"""Benchmark: ``loadid estimate`` (batch) of the 10-minute CSV against ``pandas.read_csv``.

Run on demand (not part of the tests)::

    python benchmarks/bench_batch.py [--repeat 5] [--quick] [--minutes 10]

Issue 13's target: a batch estimate with any model (``net``, ``stacked``, ``single``) of the
10-minute two-arm 1 kHz canonical CSV (``_common.long_csv()``, generated once and cached) takes
at most 1.5× the time of ``pandas.read_csv`` of the same file, with at most 1.5× its peak RSS.
Every figure is a fresh process (start-up and imports included, as a user sees them), measured
by ``_common.fresh_process``; the runs are interleaved and the best of ``--repeat`` is kept for
each, because the machine is shared. ``--quick`` runs the net model once.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from _common import fresh_process, long_csv, target  # benchmarks/ is on a script's path

#: The floor: a fresh interpreter that imports pandas and reads the file.
READ_CSV = "import sys, pandas; pandas.read_csv(sys.argv[1])"
LIMIT = 1.5


def _loadid() -> list[str]:
    exe = Path(sys.executable).with_name("loadid")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "loadid_cli"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="net model only, one run")
    args = ap.parse_args()
    models = ["net"] if args.quick else ["net", "stacked", "single"]
    repeat = 1 if args.quick else max(1, args.repeat)
    path = long_csv(args.minutes)
    print(f"{path}: {path.stat().st_size / 1e6:.0f} MB; best of {repeat} fresh processes")
    cases = {"read_csv": [sys.executable, "-c", READ_CSV, str(path)]}
    cases.update({m: [*_loadid(), "estimate", str(path), "--model", m] for m in models})
    best = {name: (float("inf"), float("inf")) for name in cases}
    for _ in range(repeat):
        for name, argv in cases.items():  # interleaved, so that load spikes hit every case
            wall, rss = fresh_process(argv)
            best[name] = (min(best[name][0], wall), min(best[name][1], rss))
    t0, m0 = best["read_csv"]
    print(f"{'pandas.read_csv':<34}{t0:7.2f} s {m0:8.0f} MiB")
    for m in models:
        wall, rss = best[m]
        print(f"{'loadid estimate --model ' + m:<34}{wall:7.2f} s {rss:8.0f} MiB")
    for m in models:
        wall, rss = best[m]
        target(f"batch estimate {m} time/read_csv", wall / t0, "<=", LIMIT)
        target(f"batch estimate {m} peak RSS/read_csv", rss / m0, "<=", LIMIT)


if __name__ == "__main__":
    main()
