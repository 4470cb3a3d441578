"""Benchmark: batch identification of a long two-arm log against a one-shot lstsq baseline.

Run on demand (not part of the tests)::

    python benchmarks/bench_batch.py [--minutes 10] [--rate 1000]

The baseline builds the whole stacked regressor in memory and calls ``numpy.linalg.lstsq`` on
it, which is what a hand-written script does. loadid's batch estimator works in chunks, so its
peak memory does not grow with the log. Both are timed in the same run and the ratio is printed,
since these machines are noisy; peak memory is measured with ``tracemalloc``.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np
from scipy.spatial.transform import Rotation

from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.types import Recording, SensorStream


def _log(minutes: float, rate: float, seed: int = 0) -> Recording:
    """A two-arm log of a load swung on three axes (kinematics only need to be plausible)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, minutes * 60, 1 / rate)
    w = np.column_stack([np.sin(2 * np.pi * t / p) for p in (5, 3, 2)])
    dw = np.column_stack([2 * np.pi / p * np.cos(2 * np.pi * t / p) for p in (5, 3, 2)])
    rot = Rotation.from_rotvec(0.3 * w)
    sensors = []
    for k, offset in enumerate((np.array([0.4, 0, 0]), np.array([-0.4, 0, 0]))):
        pos = rot.apply(offset)
        sensors.append(SensorStream(
            name=f"arm{k + 1}", force=rng.normal(size=(t.size, 3)),
            torque=rng.normal(size=(t.size, 3)), position=pos, rotation=rot,
            linear_velocity=np.cross(w, pos), angular_velocity=w,
            linear_acceleration=np.cross(dw, pos) + np.cross(w, np.cross(w, pos)),
            angular_acceleration=dw))
    return Recording(t=t, sensors=tuple(sensors), reference="arm1")


def _baseline(problem) -> np.ndarray:
    phi, y = problem.model.system(problem.recording, problem.kinematics, problem.index)
    return np.linalg.lstsq(phi.reshape(-1, phi.shape[2]), y.reshape(-1), rcond=None)[0]


def _measure(fn, *args):
    tracemalloc.start()
    t0 = time.perf_counter()
    out = fn(*args)
    dt = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return out, dt, peak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--model", default="stacked")
    args = ap.parse_args()
    rec = _log(args.minutes, args.rate)
    problem = make_problem(rec, model=args.model, offsets=True)
    n = problem.n_samples
    base, t_base, m_base = _measure(_baseline, problem)
    est, t_ours, m_ours = _measure(BatchLeastSquares(weighting="none").fit, problem)
    agree = np.max(np.abs(est.theta - base) / np.maximum(np.abs(base), 1e-6))
    print(f"{n} samples, model {args.model}, {problem.model.n_parameters} parameters")
    print(f"baseline lstsq   : {t_base:7.2f} s  {n / t_base:12.0f} samples/s  "
          f"peak {m_base / 2**20:8.1f} MiB")
    print(f"loadid batch     : {t_ours:7.2f} s  {n / t_ours:12.0f} samples/s  "
          f"peak {m_ours / 2**20:8.1f} MiB  (includes standard errors and observability)")
    print(f"speed ratio (baseline time / loadid time): {t_base / t_ours:.2f}")
    print(f"memory ratio (baseline peak / loadid peak): {m_base / m_ours:.2f}")
    print(f"largest relative difference of the estimates: {agree:.2e}")


if __name__ == "__main__":
    main()
