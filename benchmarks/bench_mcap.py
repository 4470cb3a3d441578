"""Benchmark: reading ROS 2 MCAP logs, loadid's reader against mcap-ros2-support's decoding.

    python benchmarks/bench_mcap.py            # 60 s comparison, 10-minute estimate, 1-hour stream
    python benchmarks/bench_mcap.py --quick    # without the 1-hour log

The logs have two arms, the wrench at 1 kHz and the pose and twist at 500 Hz (written by
:func:`loadid_cli.io.mcap_write.write_mcap`, zstd chunks of 1 MiB, as ``ros2 bag record -s mcap``
writes by default). The baseline is the generic path of the ``mcap`` reader with
mcap-ros2-support's ``DecoderFactory`` (``iter_decoded_messages``, every message decoded to
Python objects, then the fields copied into arrays, the least a reader must do). loadid's
figure is the whole :func:`~loadid_cli.io.mcap.read_mcap`: decoding, sorting, alignment of
the 500 Hz streams onto the 1 kHz wrench stamps, and conversion to a Recording. Both are
timed in the same run, best of ``--repeat``.

Issue-13 targets (``TARGET`` lines):

* ``loadid estimate`` of the 10-minute log, end to end in a fresh process: <= 5 s, and >= 25x
  faster than the generic decode of the same log. The generic decode runs at a constant rate
  per message, so it is timed on the 60 s log and scaled by the message counts (about two
  minutes on the 10-minute log itself; ``--full-baseline`` times it there).
* Peak RSS of ``loadid estimate`` of the one-hour log in a fresh process (18 M messages, with
  accel topics): the CLI streams it (:func:`~loadid_cli.io.mcap_stream.stream_mcap` into
  :meth:`~loadid_cli.estimators.batch.BatchLeastSquares.fit_stream`, the log read again for
  each pass over its samples): <= 1.5 GB. Printed beside it, not targets: the same stream into
  ``fit_stream`` keeping the reduced samples, and into bare normal equations.

The 10-minute and one-hour logs are cached in ``benchmarks/_common.CACHE``; the one-hour log is
written a minute at a time (:func:`~loadid_cli.io.mcap_write.write_mcap_pieces`), so its
writer stays small too.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import CACHE, fresh_process, target  # benchmarks/ is on a script's path
from scipy.spatial.transform import Rotation

from loadid_cli.io.mcap import read_mcap, scan_mcap
from loadid_cli.io.mcap_stream import stream_mcap
from loadid_cli.io.mcap_write import write_mcap, write_mcap_pieces
from loadid_cli.models import regressor
from loadid_cli.types import Recording, SensorStream

THETA = np.array([2.0, 0.02, -0.01, 0.15, 0.03, 0.001, -0.002, 0.04, 0.0015, 0.02])


def make_log(duration: float, rate: float = 1000.0, seed: int = 0, start: float = 0.0,
             accel: bool = False) -> Recording:
    """Two arms holding a load that swings about two axes, with wrench noise.

    ``start`` (s) shifts the motion (pieces of one long log); ``accel`` also gives each sensor
    its accelerations (written as ``/<arm>/accel``).
    """
    rng = np.random.default_rng(seed)
    t = start + np.arange(int(round(duration * rate))) / rate
    a1, f1, a2, f2 = 0.6, 1.3, 0.4, 2.1
    th1, d1, dd1 = a1 * np.sin(f1 * t), a1 * f1 * np.cos(f1 * t), -a1 * f1**2 * np.sin(f1 * t)
    th2, d2, dd2 = (a2 * np.sin(f2 * t + 0.5), a2 * f2 * np.cos(f2 * t + 0.5),
                    -a2 * f2**2 * np.sin(f2 * t + 0.5))
    rx = Rotation.from_rotvec(np.outer(th1, [1.0, 0, 0]))
    rot = rx * Rotation.from_rotvec(np.outer(th2, [0, 1.0, 0]))
    u2 = rx.apply([0, 1.0, 0])
    w = np.outer(d1, [1.0, 0, 0]) + u2 * d2[:, None]
    dw = np.outer(dd1, [1.0, 0, 0]) + u2 * dd2[:, None] + np.cross(np.outer(d1, [1.0, 0, 0]),
                                                                    u2 * d2[:, None])
    g = np.tile([0.0, 0.0, -9.81], (t.size, 1))
    sensors = []
    for k in range(2):
        r = rot * Rotation.from_rotvec([0, 0, 0.7 * k])
        p = rot.apply([0.0, 0.2 * k, 0.0])
        v = np.cross(w, p)
        a = np.cross(dw, p) + np.cross(w, np.cross(w, p))
        inv = r.inv()
        y = regressor(inv.apply(a), inv.apply(w), inv.apply(dw), inv.apply(g)) @ (THETA / 2)
        y += np.sqrt(0.005) * rng.standard_normal(y.shape)
        acc = (a, dw) if accel else (None, None)
        sensors.append(SensorStream(f"arm{k + 1}", y[:, :3], y[:, 3:], p, r, v, w, *acc))
    return Recording(t=t, sensors=tuple(sensors), reference="arm1")


RATES = {"pose": 500.0, "twist": 500.0, "accel": 500.0}


def ten_minute_log() -> Path:
    """The 10-minute two-arm log (cached)."""
    path = CACHE / "two-arm-10min.mcap"
    if not path.exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        write_mcap(make_log(600.0), path, rates=RATES)
    return path


def hour_log(minutes: int = 60) -> Path:
    """The one-hour two-arm log with accel topics (cached), written a minute at a time."""
    path = CACHE / f"two-arm-{minutes}min-accel.mcap"
    if not path.exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        write_mcap_pieces((make_log(60.0, seed=k, start=60.0 * k, accel=True)
                           for k in range(minutes)), path, rates=RATES)
    return path


#: The child process of the streamed-RSS target: ``argv = [log, out, mode]``; mode ``fit``
#: streams into the chunked batch fit, ``normal`` sums the normal equations of the reference
#: sensor's regressor window by window (the least an estimator must do).
STREAM_FIT = """
import sys, numpy as np
from loadid_cli.io.mcap_stream import stream_mcap
path, out, mode = sys.argv[1:4]
log = stream_mcap(path)
if mode == "fit":
    from loadid_cli.estimators.batch import BatchLeastSquares
    est = BatchLeastSquares().fit_stream(log, model="net")
    mass = est.theta[0]
else:
    from loadid_cli.frames import reference_kinematics
    from loadid_cli.models import regressor
    aa, ab = 0.0, 0.0
    for rec in log:
        k = reference_kinematics(rec)
        a = regressor(k.acceleration, k.angular_velocity, k.angular_acceleration, k.gravity)
        y = rec.reference_stream.wrench  # the reference sensor's share of the load
        a = a.reshape(-1, a.shape[-1])
        aa = aa + a.T @ a
        ab = ab + a.T @ y.reshape(-1)
    mass = 2.0 * np.linalg.lstsq(aa, ab, rcond=None)[0][0]  # the sensor holds half
open(out, "w").write(f"{log.streamed} {len(log)} {mass}")
"""


def baseline(path: Path) -> int:
    """mcap-ros2-support's generic decoding, fields copied into arrays."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    rows: dict[str, list] = {}
    n = 0
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, ch, _, m in reader.iter_decoded_messages(log_time_order=False):
            n += 1
            st = m.header.stamp
            if ch.topic.endswith("wrench"):
                f, tq = m.wrench.force, m.wrench.torque
                vals = (f.x, f.y, f.z, tq.x, tq.y, tq.z)
            elif ch.topic.endswith("pose"):
                p, q = m.pose.position, m.pose.orientation
                vals = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
            else:
                a, b = m.twist.linear, m.twist.angular
                vals = (a.x, a.y, a.z, b.x, b.y, b.z)
            rows.setdefault(ch.topic, []).append((st.sec * 1_000_000_000 + st.nanosec,) + vals)
    arrays = {k: np.asarray(v) for k, v in rows.items()}
    assert sum(a.shape[0] for a in arrays.values()) == n
    return n


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def estimate_seconds(path: Path, repeat: int) -> tuple[float, float]:
    """Best wall time of ``loadid estimate path --json`` in a fresh process, and its CPU time.

    The CPU time (user + system, of the run with the best wall time) does not grow with the
    load of a shared machine as the wall time does; on an idle machine the two agree.
    """
    import resource

    runs = []
    argv = [sys.executable, "-m", "loadid_cli", "estimate", str(path), "--json"]
    for _ in range(repeat):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        dt, _ = fresh_process(argv)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        runs.append((dt, cpu))
    return min(runs)


def compare(duration: float, repeat: int) -> tuple[float, int]:
    """The 60 s comparison of the readers; the generic decode's seconds and message count."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        write_mcap(make_log(duration), path, rates=RATES)
        n = scan_mcap(path).messages
        print(f"log: 2 arms, {duration:g} s, wrench 1 kHz, pose and twist 500 Hz: "
              f"{n} messages, {path.stat().st_size / 2**20:.1f} MiB (zstd)")
        t_base = best(lambda: baseline(path), repeat)
        t_scan = best(lambda: scan_mcap(path), repeat)
        t_read = best(lambda: read_mcap(path), repeat)
        t_stream = best(lambda: list(stream_mcap(path, window=10.0)), repeat)
        print(f"mcap-ros2-support generic decode : {n / t_base:12,.0f} msgs/s ({t_base:.3f} s)")
        print(f"loadid scan_mcap (decode only)   : {n / t_scan:12,.0f} msgs/s ({t_scan:.3f} s)")
        print(f"loadid read_mcap (to Recording)  : {n / t_read:12,.0f} msgs/s ({t_read:.3f} s)")
        print(f"loadid stream_mcap (10 s windows): {n / t_stream:12,.0f} msgs/s "
              f"({t_stream:.3f} s, two passes)")
        print(f"ratio read_mcap / generic        : {t_base / t_read:.1f}x")
        print(f"ratio scan_mcap / generic        : {t_base / t_scan:.1f}x")
        # memory: peak of Python allocations while reading, against the decoded arrays
        import tracemalloc

        tracemalloc.start()
        scan = scan_mcap(path)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        decoded = sum(v.nbytes for ch in scan.channels.values()
                      for v in list(ch.fields.values()) + [ch.log_time])
        print(f"scan_mcap peak memory            : {peak / 2**20:.1f} MiB for "
              f"{decoded / 2**20:.1f} MiB of decoded arrays (file {path.stat().st_size / 2**20:.1f}"
              " MiB)")
    return t_base, n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0,
                    help="seconds of the comparison log (60)")
    # five, as bench_batch.py: the end-to-end run (two seconds, both cores) and the decodes alike
    ap.add_argument("--repeat", type=int, default=5, help="runs of each reader and of the "
                    "end-to-end estimate, the best kept (5)")
    ap.add_argument("--quick", action="store_true", help="skip the one-hour log")
    ap.add_argument("--estimate", action="store_true",
                    help=argparse.SUPPRESS)  # the estimate always runs now; kept for old commands
    ap.add_argument("--full-baseline", action="store_true",
                    help="time the generic decode on the 10-minute log itself (~2 min)")
    args = ap.parse_args()
    t_base, n = compare(args.duration, args.repeat)
    ten = ten_minute_log()
    n10 = scan_mcap(ten).messages
    if args.full_baseline:
        base10 = baseline_seconds = best(lambda: baseline(ten), 1)
        how = "timed on it"
    else:
        base10 = t_base * n10 / n
        baseline_seconds = base10
        how = f"{t_base:.2f} s for {n} messages, scaled to {n10}"
    dt, cpu = estimate_seconds(ten, max(1, args.repeat))
    print(f"10-minute log: {n10} messages, {ten.stat().st_size / 2**20:.0f} MiB; generic "
          f"decode {baseline_seconds:.1f} s ({how}); `loadid estimate` end to end {dt:.2f} s "
          f"(CPU {cpu:.2f} s)")
    target("MCAP 10-min estimate end to end", dt, "<=", 5, "s")
    target("MCAP 10-min generic decode / loadid end to end", base10 / dt, ">=", 25)
    if args.quick:
        return
    hour = hour_log()
    print(f"1-hour log: {hour.stat().st_size / 2**20:.0f} MiB, {scan_mcap(hour).messages} "
          "messages")
    found = {}
    for mode, what in (("normal", "normal equations of the regressor"),
                       ("fit", "BatchLeastSquares.fit_stream (reduced samples kept)")):
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "out.txt"
            dt, mib = fresh_process([sys.executable, "-c", STREAM_FIT, str(hour), str(out), mode])
            streamed, windows, mass = out.read_text().split()
        found[mode] = mib
        print(f"stream_mcap -> {what}: streamed={streamed}, {windows} windows, mass "
              f"{float(mass):.4g} kg, {dt:.1f} s, peak RSS {mib:.0f} MiB")
    # what a user runs: the CLI streams a file this large, reading it again for each pass
    dt, mib = fresh_process([sys.executable, "-m", "loadid_cli", "estimate", str(hour),
                             "--json"])
    print(f"loadid estimate (streamed, read again per pass): {dt:.1f} s, peak RSS {mib:.0f} MiB")
    target("1-hour MCAP streamed peak RSS (loadid estimate)", mib / 1024, "<=", 1.5, " GB")


if __name__ == "__main__":
    main()
