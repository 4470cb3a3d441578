"""Benchmark: recursive least squares — the replay of a log, the online update, end to end.

Run on demand (not part of the tests)::

    python benchmarks/bench_rls.py [--samples 300000] [--every 0.01 0.1] [--chunk 20000]
    python benchmarks/bench_rls.py --quick         # a third of the samples, one e2e repeat
    python benchmarks/bench_rls.py --doc-numbers   # the figures of docs/recursive.md

The log: two arms, the stacked model with offsets (22 parameters, 12 rows per sample), 1 kHz,
a load swung on three axes, wrenches ``Φθ + noise``. It is generated chunk by chunk, so that
nothing of the size of the log is ever held in memory; generating it is timed apart and left
out of the rates.

- **Baseline:** the textbook covariance form of (2.14), one ``numpy.linalg.solve`` per sample
  (:func:`loadid_cli.estimators.recursive.textbook_rls`), carried across the chunks.
- **loadid:** :func:`loadid_cli.estimators.recursive.replay_arrays` (the best of
  :data:`REPLAYS` runs), the same recursion
  evaluated exactly at the end of blocks of ``--every`` seconds, compiled with numba (one
  Gram matrix per block on the rows' nonzero columns; θ and ``diag P`` at every row, the
  offsets' diagonal block eliminated first, 32 rows' systems at once in vector lanes; the sums
  in the calling thread, the solves on a worker thread), the same in the calling thread alone
  (``LOADID_NUM_THREADS=1``: what the worker threads add on the machine), and its numpy
  reference path (``fast=False``). It is given the rows, as a caller of ``replay_arrays``
  is; the replay of a log from the command line sums the blocks from the rows' basis
  functions instead (the end-to-end run below).
- **OnlineRLS.update** (22 parameters, 12 rows of the same log), compiled and numpy, λ = 1 and
  λ = 0.99: the best time per call over repeated runs, the four cases taking turns.
- **First call:** the compilation of the kernels in a fresh process with an empty numba cache,
  and their loading from the cache (what every later run pays).
- **End to end:** ``loadid estimate`` of the 10-minute two-arm CSV
  (:func:`benchmarks._common.long_csv`) with ``--model stacked --method rls --trajectory
  --every 0.01``, against ``pandas.read_csv`` of the same file, each in a fresh process, the
  two taking turns, the best of :data:`E2E_RUNS` runs each (as ``bench_batch.py``).

BLAS runs one thread, as in the ``loadid`` program, unless the environment sets its threads.
It prints the ``TARGET`` lines of issue 13 (:func:`benchmarks._common.target`).
"""

from __future__ import annotations

import argparse
import os
import time
import tracemalloc

# one BLAS thread, as the ``loadid`` program runs (loadid_cli.cli.run), unless the caller
# chose: the log's generation between the chunks would otherwise leave OpenBLAS's threads
# spinning beside the replay's worker threads, and the textbook loop's 22 × 22 solves gain
# nothing from them. Set before numpy loads.
if not any(v in os.environ for v in ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS",
                                     "OMP_NUM_THREADS", "MKL_NUM_THREADS")):
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"

import numpy as np
from scipy.spatial.transform import Rotation

from loadid_cli._parallel import thread_count
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.recursive import replay_arrays, textbook_rls
from loadid_cli.identifiability import physical_scales
from loadid_cli.types import Recording, SensorStream

RATE = 1000.0
NOISE = np.sqrt(0.005)
#: runs of each timed replay, the best kept: a replay takes a fifth of a second, which the
#: shared two-core machine's slow spells can double (the best of two runs was 0.180 s in one
#: bench_all run and 0.279 s in the next, at commits with the same kernels), while the
#: textbook loop, 40 times longer, averages them out
REPLAYS = 5
#: fresh processes of each end-to-end case, interleaved, the best kept: five, as in
#: bench_batch.py (a run of two and a half seconds needs both cores free, which three turns
#: did not always find on the shared machine)
E2E_RUNS = 5


def _chunk_recording(t: np.ndarray, rng: np.random.Generator) -> Recording:
    w = np.column_stack([np.sin(2 * np.pi * t / p) for p in (5, 3, 2)])
    dw = np.column_stack([2 * np.pi / p * np.cos(2 * np.pi * t / p) for p in (5, 3, 2)])
    rot = Rotation.from_rotvec(0.8 * np.column_stack(
        [np.sin(2 * np.pi * t / p + k) for k, p in enumerate((7, 11, 13))]))
    sensors = []
    for k, offset in enumerate((np.array([0.5, 0, 0]), np.array([-0.5, 0, 0]))):
        pos = rot.apply(offset)
        zeros = np.zeros((t.size, 3))
        sensors.append(SensorStream(
            name=f"arm{k + 1}", force=zeros, torque=zeros, position=pos,
            rotation=rot * Rotation.from_euler("z", np.pi * k),
            linear_velocity=np.cross(w, pos), angular_velocity=w,
            linear_acceleration=np.cross(dw, pos) + np.cross(w, np.cross(w, pos)),
            angular_acceleration=dw))
    return Recording(t=t, sensors=tuple(sensors), reference="arm1")


class _Log:
    """Chunks ``(t, Φ/σ, y/σ)`` of the benchmark log, regenerated identically on every pass."""

    def __init__(self, samples: int, chunk: int, seed: int = 0) -> None:
        self.samples, self.chunk, self.seed = samples, chunk, seed
        self.generation_time = 0.0
        rec = _chunk_recording(np.arange(200) / RATE, np.random.default_rng(seed))
        self.names = make_problem(rec, model="stacked", offsets=True).model.parameter_names
        self.theta = np.r_[3.0, -1.5, 0.0, 0.0, 10.0, 0.0, 0.0, 10.75, 0.0, 10.75,
                           np.full(12, 0.1)]
        self.scales = physical_scales(self.names, mass=3.0, length=0.5)

    def __iter__(self):
        rng = np.random.default_rng(self.seed)
        for start in range(0, self.samples, self.chunk):
            t0 = time.perf_counter()
            t = np.arange(start, min(start + self.chunk, self.samples)) / RATE
            prob = make_problem(_chunk_recording(t, rng), model="stacked", offsets=True)
            phi, _ = prob.model.system(prob.recording, prob.kinematics, prob.index)
            y = phi @ self.theta + rng.normal(scale=NOISE, size=phi.shape[:2])
            phi /= NOISE
            y /= NOISE
            self.generation_time += time.perf_counter() - t0
            yield t, phi, y


def _run_textbook(log: _Log, p0: np.ndarray) -> tuple[np.ndarray, float]:
    theta, cov = np.zeros(p0.size), np.diag(p0)
    log.generation_time = 0.0
    t0 = time.perf_counter()
    for _, phi, y in log:
        theta, cov = textbook_rls(phi, y, theta0=theta, p0=cov)
    return theta, time.perf_counter() - t0 - log.generation_time


def _exact(log: _Log, p0: np.ndarray) -> np.ndarray:
    """The minimiser of ‖θ‖²_{P₀⁻¹} + Σ‖y − Φθ‖², by a tall-skinny QR over the chunks."""
    p = p0.size
    raug = np.hstack([np.diag(1.0 / np.sqrt(p0)), np.zeros((p, 1))])
    for _, phi, y in log:
        rows = np.hstack([phi.reshape(-1, p), y.reshape(-1, 1)])
        raug = np.linalg.qr(np.vstack([raug, rows]), mode="r")
    return np.linalg.solve(raug[:p, :p], raug[:p, p])


def _run_loadid(log: _Log, p0: np.ndarray, every: float, trace: bool = False,
                fast: bool | None = None):
    log.generation_time = 0.0
    if trace:
        tracemalloc.start()
    t0 = time.perf_counter()
    block = max(1, int(round(every * RATE)))
    state = replay_arrays(iter(log), n_parameters=p0.size, p0=p0, block=block,
                          every_blocks=1, scales=log.scales, fast=fast)
    elapsed = time.perf_counter() - t0 - log.generation_time
    peak = 0
    if trace:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return state, elapsed, peak


_COMPILE = """
import sys, time
import numpy as np
from loadid_cli.estimators.recursive import OnlineRLS, Trajectory, replay_arrays
t0 = time.perf_counter()
est = OnlineRLS(22, forgetting=0.99, fast=True)
est.update(np.ones((12, 22)), np.ones(12))
t = np.arange(30) * 1e-3
st = replay_arrays([(t, np.ones((30, 12, 22)), np.ones((30, 12)))], n_parameters=22, block=10,
                   fast=True)
st.trajectory(tuple(map(str, range(22)))).to_csv(fast=True)
print(time.perf_counter() - t0)
"""


def first_call_times() -> tuple[float, float]:
    """Seconds of the first calls of the kernels (numba's import included) in a new process.

    Once with an empty numba cache (compilation), once from the cache it filled (what every
    later run pays). The imports of numpy, scipy and loadid are not counted.
    """
    import os
    import subprocess
    import sys
    import tempfile

    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for _ in range(2):  # the first run compiles into the empty cache, the second loads
            res = subprocess.run([sys.executable, "-c", _COMPILE], capture_output=True,
                                 text=True, check=True, env=env)
            out.append(float(res.stdout.split()[-1]))
    return out[0], out[1]


def online_update_times(log: _Log, repeats: int = 60, calls: int = 500):
    """Best µs per ``OnlineRLS.update`` call, {(λ, fast): µs}, on rows of the benchmark log.

    The four cases take turns, one run of ``calls`` updates each, so that a slow spell of
    the machine falls on all of them alike; the best run of each is kept.
    """
    from loadid_cli.estimators.recursive import OnlineRLS

    _, phi, y = next(iter(_Log(calls, calls)))
    cases = [(lam, fast) for lam in (1.0, 0.99) for fast in (True, False)]
    ests = {c: OnlineRLS(phi.shape[2], forgetting=c[0], p0=log.scales**2, fast=c[1])
            for c in cases}
    best = dict.fromkeys(cases, np.inf)
    for _ in range(repeats):
        for c in cases:
            est = ests[c]
            t0 = time.perf_counter()
            for k in range(calls):
                est.update(phi[k], y[k])
            best[c] = min(best[c], (time.perf_counter() - t0) / calls)
    return {c: b * 1e6 for c, b in best.items()}


def block_sums_ways() -> list[str]:
    """``block_sums``' two ways on the rows of every model (20 000 samples of thesis-sim):
    the ratio of their multiply-adds, which decides between them, and their times (a
    heading line first)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from loadid_cli.estimators import _rls_kernels as kern
    from tests.helpers.payload_change import thesis_sim

    rec, _, _ = thesis_sim(20.0, rng=np.random.default_rng(3))
    lines = [f"block sums, the two ways (block_sums takes the shared Gram when its multiply-adds "
             f"are at most {kern._SHARED_FACTOR}x the rows' own):"]
    for kind, offsets in (("stacked", True), ("net", True), ("single", True),
                          ("single", False)):
        prob = make_problem(rec, model=kind, offsets=offsets)
        phi, y = prob.model.system(prob.recording, prob.kinematics, prob.index)
        phi, y = np.ascontiguousarray(phi[:20_000]), np.ascontiguousarray(y[:20_000])
        t, r, p = phi.shape
        cols, counts = np.empty((r, p), dtype=np.int64), np.empty(r, dtype=np.int64)
        kern.supports(phi, cols, counts)
        sh, pc = np.empty(p, dtype=np.int64), np.empty(r, dtype=np.int64)
        zbits = np.empty((r, p), dtype=np.uint64)
        ms = kern._shared_layout(cols, counts, p, sh, pc, zbits)
        shared, own = kern._multiply_adds(ms, counts)
        ratio = shared / own
        n, ell = 10, np.zeros(t)
        out = np.empty((t // n, p, p)), np.empty((t // n, p)), np.empty(t // n)
        ways = {"shared": (kern._block_sums_shared, (phi, y, ell, n, sh, ms, pc, zbits, *out)),
                "rows": (kern._block_sums_rows, (phi, y, ell, n, cols, counts, *out))}
        best = dict.fromkeys(ways, np.inf)
        for _ in range(7):  # the two take turns; the best of each
            for name, (way, args) in ways.items():
                t0 = time.perf_counter()
                way(*args)
                best[name] = min(best[name], time.perf_counter() - t0)
        chosen = "shared" if shared <= kern._SHARED_FACTOR * own else "rows"
        lines.append(f"  {kind}{'' if offsets else ' (no offsets)'}: multiply-adds shared/rows "
                     f"{ratio:.2f}, shared {best['shared'] * 1e3:.2f} ms, rows "
                     f"{best['rows'] * 1e3:.2f} ms per 20000 samples; block_sums takes "
                     f"{chosen}")
    return lines


def end_to_end(repeats: int) -> tuple[float, float, float, float]:
    """Best wall seconds and peak RSS (MiB): RLS end to end, and ``pandas.read_csv``."""
    import sys
    import tempfile
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import fresh_process, long_csv

    csv = str(long_csv())
    with tempfile.TemporaryDirectory() as tmp:
        traj = str(Path(tmp) / "t.csv")
        rls = [sys.executable, "-m", "loadid_cli", "estimate", csv,
               "--model", "stacked", "--method", "rls", "--trajectory", traj, "--every", "0.01"]
        base = [sys.executable, "-c", "import sys, pandas; pandas.read_csv(sys.argv[1])", csv]
        runs_rls, runs_base = [], []
        for _ in range(repeats):  # interleaved, so that load spikes hit both
            runs_base.append(fresh_process(base))
            runs_rls.append(fresh_process(rls))
    (t_rls, m_rls), (t_base, m_base) = min(runs_rls), min(runs_base)
    return t_rls, m_rls, t_base, m_base


def doc_numbers() -> None:
    """The figures quoted in ``docs/recursive.md`` (``--doc-numbers``)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from loadid_cli.estimators.gradient import GradientEstimator
    from loadid_cli.estimators.recursive import OnlineRLS, RecursiveLeastSquares
    from loadid_cli.estimators.sequences import convergence_times, reference_from_truth
    from tests.helpers.payload_change import payload_change_log, thesis_sim

    # 1. the textbook covariance form with λ = 0.99 on a still load (weak excitation)
    rec, _, _ = thesis_sim(10.0, rng=np.random.default_rng(1), rates=(0.0, 0.0, 0.0))
    prob = make_problem(rec, model="stacked", offsets=True)
    phi, y = prob.model.system(prob.recording, prob.kinematics, prob.index)
    theta, cov = np.zeros(22), 1e2 * np.eye(22)
    lost = None
    with np.errstate(all="ignore"):
        for k in range(0, phi.shape[0], 100):
            theta, cov = textbook_rls(phi[k:k + 100], y[k:k + 100], forgetting=0.99,
                                      theta0=theta, p0=cov)
            ev = np.linalg.eigvalsh(0.5 * (cov + cov.T)) if np.all(np.isfinite(cov)) else [-1]
            if ev[0] < 0:
                lost = (k + 100) / RATE
                break
    est = OnlineRLS(22, forgetting=0.99, p0=1e2)
    worst = np.inf
    for k in range(phi.shape[0]):
        est.update(phi[k], y[k])
        if k % 100 == 99:
            worst = min(worst, np.linalg.eigvalsh(est.covariance)[0])
    print(f"still load, λ = 0.99, P0 = 100 I, 1 kHz: textbook covariance indefinite after "
          f"{lost} s; square-root form: smallest eigenvalue over 10 s {worst:.3g}, largest "
          f"{np.linalg.eigvalsh(est.covariance)[-1]:.4g} (bound 100)")

    # 2. P0 = 1e6 I with λ = 1
    rec, truth, _ = thesis_sim(3.0, rng=np.random.default_rng(2))
    prob = make_problem(rec, model="stacked", offsets=True)
    phi, y = prob.model.system(prob.recording, prob.kinematics, prob.index)
    ols = np.linalg.lstsq(phi.reshape(-1, 22), y.ravel(), rcond=None)[0]
    with np.errstate(all="ignore"):
        th_tb, _ = textbook_rls(phi, y, p0=1e6)
    est = OnlineRLS(22, p0=1e6)
    est.update_many(phi, y)
    print(f"P0 = 1e6 I, λ = 1, 3 s: textbook mass {th_tb[0]:.6g} kg, relative distance to "
          f"least squares {np.linalg.norm(th_tb - ols) / np.linalg.norm(ols):.3g}; "
          f"square-root form {np.linalg.norm(est.theta - ols) / np.linalg.norm(ols):.3g}")

    # 3. the report's simulation: convergence to the truth
    rec, truth, _ = thesis_sim(10.0, rng=np.random.default_rng(3))
    prob = make_problem(rec, model="stacked", offsets=True)
    ref = reference_from_truth(truth, prob.model.parameter_names)
    for label, estimator in (("RLS λ=1", RecursiveLeastSquares()),
                             ("gradient μ=0.5", GradientEstimator())):
        conv = convergence_times(estimator.replay(prob).trajectory, ref, t_start=0.0)
        shown = ", ".join(f"{k} {conv[k]['time']}" for k in ("m", "c_x", "c_y", "c_z",
                                                             "I_xx", "I_yy", "I_zz"))
        print(f"thesis-sim (default tolerances), {label}: convergence times (s): {shown}")

    # 4. a payload change: 1 kg added at t = 30 s
    rec, _, after = payload_change_log(np.random.default_rng(4), duration=36.0)
    prob = make_problem(rec, model="stacked", offsets=True)
    for label, estimator in (("--reset detect", RecursiveLeastSquares(reset="detect")),
                             ("--memory 1", RecursiveLeastSquares(memory=1.0)),
                             ("--memory 0.5", RecursiveLeastSquares(memory=0.5))):
        rp = estimator.replay(prob)
        tr = rp.trajectory
        m = tr.column("m")
        late = tr.t >= 33.0
        err = np.max(np.abs(m[late] - after["mass"])) / after["mass"]
        resets = ", ".join(f"{r.t:.3f}" for r in rp.resets) or "none"
        print(f"payload change, {label}: resets at {resets} s; largest mass error after "
              f"33 s {100 * err:.2f} %")

    # 5. false alarms on a log without change
    rec, _, _ = thesis_sim(120.0, rng=np.random.default_rng(5))
    rp = RecursiveLeastSquares(reset="detect").replay(
        make_problem(rec, model="stacked", offsets=True))
    print(f"no change, 120 s at 1 kHz, --reset detect: {len(rp.resets)} reset(s)")


def main() -> None:  # noqa: C901 - one report, section by section
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import target

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--doc-numbers", action="store_true",
                    help="print the figures quoted in docs/recursive.md and exit")
    ap.add_argument("--quick", action="store_true",
                    help="100 000 samples and one end-to-end run of each command")
    ap.add_argument("--samples", type=int, default=None, help="default 300000 (quick 100000)")
    ap.add_argument("--every", type=float, nargs="+", default=[0.01, 0.1],
                    help="trajectory steps (= block lengths) to time, seconds "
                         "(default 0.01 0.1)")
    ap.add_argument("--chunk", type=int, default=20_000,
                    help="samples per chunk (default 20000, the estimator's chunk_size)")
    ap.add_argument("--no-end-to-end", action="store_true",
                    help="skip the CLI run on the 10-minute CSV")
    args = ap.parse_args()
    if args.doc_numbers:
        doc_numbers()
        return
    n = args.samples or (100_000 if args.quick else 300_000)
    log = _Log(n, args.chunk)
    p0 = log.scales**2

    t_compile, t_cached = first_call_times()
    _run_loadid(_Log(2 * args.chunk, args.chunk), p0, args.every[0])  # warm (cached kernels)
    runs = []
    for every in args.every:
        best = min((_run_loadid(log, p0, every) for _ in range(REPLAYS)), key=lambda r: r[1])
        runs.append((every, *best[:2]))
    # the same replay in the calling thread alone: what the worker threads add on this machine
    threads = os.environ.get("LOADID_NUM_THREADS")
    os.environ["LOADID_NUM_THREADS"] = "1"
    try:
        t_one = min(_run_loadid(log, p0, args.every[0])[1] for _ in range(REPLAYS))
    finally:
        if threads is None:
            del os.environ["LOADID_NUM_THREADS"]
        else:
            os.environ["LOADID_NUM_THREADS"] = threads
    _, t_numpy, _ = _run_loadid(log, p0, args.every[0], fast=False)
    theta_tb, t_tb = _run_textbook(log, p0)
    gen = log.generation_time
    exact = _exact(log, p0)

    def rel(a, b):
        return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-3 * log.scales)))

    print(f"{n} samples at {RATE:.0f} Hz, stacked model with offsets: "
          f"{len(log.names)} parameters, 12 rows per sample; chunks of {args.chunk}")
    print(f"first call of the compiled kernels (numba's import, compilation, one call each): "
          f"{t_compile:.2f} s with an empty numba cache, {t_cached:.2f} s from the cache")
    print(f"log generation (not counted)     : {gen:8.2f} s per pass")
    print(f"textbook RLS loop (2.14)         : {t_tb:8.2f} s  {n / t_tb:10.0f} samples/s")
    for every, state, t_ours in runs:
        rows = len(state.trajectory(log.names))
        print(f"loadid block RLS, rows {every:<5g} s  : {t_ours:8.3f} s  "
              f"{n / t_ours:10.0f} samples/s  ({rows} trajectory rows)  "
              f"ratio {t_tb / t_ours:.1f}")
    print(f"  compiled, rows {args.every[0]:g} s, one thread (LOADID_NUM_THREADS=1): "
          f"{t_one:8.3f} s  ratio {t_tb / t_one:.1f}  (threads now: {thread_count()})")
    print(f"  numpy reference path, rows {args.every[0]:g} s: {t_numpy:8.3f} s  "
          f"{n / t_numpy:10.0f} samples/s  ratio {t_tb / t_numpy:.1f}")
    state = runs[0][1]
    print("largest relative difference of the final estimates "
          "(denominator max(|θ|, 1e-3 × scale)):")
    for every, st, _ in runs:
        print(f"  loadid (rows {every:g} s) vs exact (QR of all rows and the prior): "
              f"{rel(st.theta, exact):.2e}")
    print(f"  textbook vs exact: {rel(theta_tb, exact):.2e};  "
          f"loadid vs textbook: {rel(state.theta, theta_tb):.2e}")
    z = np.abs(state.theta - log.theta) / np.sqrt(np.diag(state.cov))
    print(f"  loadid vs the true parameters: largest |error| / std = {z.max():.2f}")

    small = _Log(max(n // 10, args.chunk), args.chunk)
    _, _, peak_small = _run_loadid(small, p0, args.every[0], trace=True)
    _, _, peak_full = _run_loadid(log, p0, args.every[0], trace=True)
    print(f"peak traced memory of the loadid replay: {peak_small / 2**20:.1f} MiB for "
          f"{small.samples} samples, {peak_full / 2**20:.1f} MiB for {n} samples "
          "(the chunk plus the trajectory)")

    traj = runs[0][1].trajectory(log.names)
    traj.to_csv(fast=True)  # the kernel loaded
    t_csv = {}
    for fast in (True, False):
        t0 = time.perf_counter()
        traj.to_csv(fast=fast)
        t_csv[fast] = time.perf_counter() - t0
    numbers = traj.theta.size * 2 + traj.t.size * 2
    print(f"trajectory CSV text ({len(traj)} rows, {numbers} numbers): compiled "
          f"{t_csv[True]:.3f} s, Python's formatting {t_csv[False]:.3f} s "
          f"({t_csv[False] / t_csv[True]:.1f}x)")

    for line in block_sums_ways():
        print(line)

    upd = online_update_times(log, repeats=10 if args.quick else 30)
    for lam in (1.0, 0.99):
        print(f"OnlineRLS.update, λ = {lam:g}: compiled {upd[lam, True]:.2f} µs per call, numpy "
              f"reference {upd[lam, False]:.2f} µs ({upd[lam, False] / upd[lam, True]:.1f}x)")

    target("RLS replay core vs textbook (10 ms rows)", t_tb / runs[0][2], ">=", 50)
    for lam in (1.0, 0.99):  # the ratio to the numpy reference is printed above
        target(f"OnlineRLS.update (p=22, 12 rows, lambda={lam:g})", upd[lam, True], "<=", 10,
               unit="us")
    if not args.no_end_to_end:
        t_rls, m_rls, t_base, m_base = end_to_end(1 if args.quick else E2E_RUNS)
        print(f"end to end, 10-minute two-arm CSV: loadid estimate --model stacked --method rls "
              f"--trajectory --every 0.01 {t_rls:.2f} s ({m_rls:.0f} MiB); pandas.read_csv "
              f"{t_base:.2f} s ({m_base:.0f} MiB)")
        target("RLS end to end / read_csv", t_rls / t_base, "<=", 2)


if __name__ == "__main__":
    main()
