"""Benchmark: the time per call of payload compensation in a control loop.

Run on demand (not part of the tests)::

    python benchmarks/bench_compensate.py [--calls 20000] [--samples 100000]

Three ways to compensate one sample of a single-sensor wrench, on the same random samples:

- **baseline:** :func:`loadid_cli.compensate.compensate` called with one sample (arrays of
  length 1), the vectorised code path used per sample;
- **per sample:** :class:`loadid_cli.compensate.Compensator`, the plain-float Newton–Euler
  form meant for a 1 kHz loop, called with numpy rows and with Python lists;
- **vectorised:** :func:`~loadid_cli.compensate.compensate` over ``--samples`` samples at
  once, divided by the number of samples (offline logs).

Each is timed in the same run (best of five repeats); the script prints µs per call, the ratio
of each against the baseline, the share of a 1 ms control period that one call takes, and the
largest difference between the per-sample and the vectorised results.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial.transform import Rotation

from loadid_cli.compensate import Compensator, PayloadParameters, compensate


def _params() -> PayloadParameters:
    m, c = 3.0, np.array([-0.5, 0.02, 0.01])
    ic = np.diag([0.2, 0.3, 0.4])
    io = ic + m * (c @ c * np.eye(3) - np.outer(c, c))
    theta = np.r_[m, m * c, io[0, 0], io[0, 1], io[0, 2], io[1, 1], io[1, 2], io[2, 2]]
    return PayloadParameters(theta=theta, offsets={"ft": np.full(6, 0.1)}, reference="ft")


def _best(fn, repeats: int = 5) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=20000, help="per-sample calls per repeat")
    ap.add_argument("--samples", type=int, default=100000, help="samples of the vectorised call")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    p = _params()
    n = max(args.calls, 1)
    wrench = rng.normal(size=(n, 6))
    rot = Rotation.random(n, random_state=1).as_matrix()
    twist = rng.normal(size=(n, 6))
    accel = rng.normal(size=(n, 6))
    comp = Compensator(p)
    lists = [(wrench[k].tolist(), rot[k].tolist(), twist[k].tolist(), accel[k].tolist())
             for k in range(n)]

    def per_sample_numpy() -> None:
        for k in range(n):
            comp(wrench[k], rot[k], twist[k], accel[k])

    def per_sample_lists() -> None:
        for w, r, tw, ac in lists:
            comp(w, r, tw, ac)

    m = args.samples
    big = [rng.normal(size=(m, 6)), Rotation.random(m, random_state=2).as_matrix(),
           rng.normal(size=(m, 6)), rng.normal(size=(m, 6))]

    def vectorised() -> None:
        compensate(p, *big)

    # the baseline is slow: time it on a tenth of the calls
    n_base = max(n // 10, 1)
    t_base = _best(lambda: [compensate(p, wrench[k:k + 1], rot[k:k + 1], twist[k:k + 1],
                                       accel[k:k + 1]) for k in range(n_base)]) / n_base
    rows = [
        ("compensate(), one sample per call (baseline)", t_base),
        ("Compensator, numpy rows", _best(per_sample_numpy) / n),
        ("Compensator, Python lists", _best(per_sample_lists) / n),
        (f"compensate(), {m} samples at once, per sample", _best(vectorised, 3) / m),
    ]
    diff = max(float(np.max(np.abs(comp(wrench[k], rot[k], twist[k], accel[k])
                                   - compensate(p, wrench[k], rot[k], twist[k], accel[k]))))
               for k in range(0, n, max(n // 200, 1)))
    print(f"{'method':<52}{'µs/call':>10}{'vs baseline':>13}{'of 1 ms':>10}")
    for name, sec in rows:
        print(f"{name:<52}{sec * 1e6:>10.2f}{t_base / sec:>12.1f}×{100 * sec / 1e-3:>9.2f}%")
    print(f"largest difference, per-sample against vectorised: {diff:.2e} (N, N·m)")


if __name__ == "__main__":
    main()
