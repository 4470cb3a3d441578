"""Benchmark: reading a ROS 2 MCAP log, loadid's reader against mcap-ros2-support's decoding.

    python benchmarks/bench_mcap.py                 # 2 arms, 60 s: ~240,000 messages
    python benchmarks/bench_mcap.py --estimate      # also `loadid estimate` on 10 minutes

The log has two arms, the wrench at 1 kHz and the pose and twist at 500 Hz (written by
:func:`loadid_cli.io.mcap_write.write_mcap`, zstd chunks of 1 MiB, as ``ros2 bag record -s mcap``
writes by default). The baseline is the generic path of the ``mcap`` reader with
mcap-ros2-support's ``DecoderFactory`` (``iter_decoded_messages``, every message decoded to
Python objects, then the fields copied into arrays, the least a reader must do). loadid's
figure is the whole :func:`~loadid_cli.io.mcap.read_mcap`: decoding, sorting, alignment of
the 500 Hz streams onto the 1 kHz wrench stamps, and conversion to a Recording. Both are
timed in the same run, best of ``--repeat``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from loadid_cli.io.mcap import read_mcap, scan_mcap
from loadid_cli.io.mcap_write import write_mcap
from loadid_cli.models import regressor
from loadid_cli.types import Recording, SensorStream

THETA = np.array([2.0, 0.02, -0.01, 0.15, 0.03, 0.001, -0.002, 0.04, 0.0015, 0.02])


def make_log(duration: float, rate: float = 1000.0, seed: int = 0) -> Recording:
    """Two arms holding a load that swings about two axes, with wrench noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * rate)) / rate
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
        sensors.append(SensorStream(f"arm{k + 1}", y[:, :3], y[:, 3:], p, r, v, w))
    return Recording(t=t, sensors=tuple(sensors), reference="arm1")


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of log (60)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each reader (3)")
    ap.add_argument("--estimate", action="store_true",
                    help="also time `loadid estimate` on a 10-minute 2-arm log")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        rec = make_log(args.duration)
        write_mcap(rec, path, rates={"pose": 500.0, "twist": 500.0})
        n = scan_mcap(path).messages
        print(f"log: 2 arms, {args.duration:g} s, wrench 1 kHz, pose and twist 500 Hz: "
              f"{n} messages, {path.stat().st_size / 2**20:.1f} MiB (zstd)")
        t_base = best(lambda: baseline(path), args.repeat)
        t_scan = best(lambda: scan_mcap(path), args.repeat)
        t_read = best(lambda: read_mcap(path), args.repeat)
        print(f"mcap-ros2-support generic decode : {n / t_base:12,.0f} msgs/s ({t_base:.3f} s)")
        print(f"loadid scan_mcap (decode only)   : {n / t_scan:12,.0f} msgs/s ({t_scan:.3f} s)")
        print(f"loadid read_mcap (to Recording)  : {n / t_read:12,.0f} msgs/s ({t_read:.3f} s)")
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
        if args.estimate:
            big = Path(tmp) / "ten_minutes.mcap"
            write_mcap(make_log(600.0), big, rates={"pose": 500.0, "twist": 500.0})
            t0 = time.perf_counter()
            res = subprocess.run([sys.executable, "-m", "loadid_cli", "estimate", str(big),
                                  "--json"], capture_output=True, text=True, check=False)
            dt = time.perf_counter() - t0
            print(f"loadid estimate, 10 min 2 arms ({scan_mcap(big).messages} messages): "
                  f"{dt:.1f} s end to end (exit {res.returncode})")


if __name__ == "__main__":
    main()
