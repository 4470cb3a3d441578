"""Write the small ecosystem CSV examples in this folder (run from the repository root).

    python tests/data/make_ros_csv_examples.py

``plotjuggler_2arm.csv`` and ``ros2_echo/`` hold the same two-arm recording: ``make_recording``
of ``tests/io/ingest_helpers.py`` with seed 7, 100 samples at 100 Hz, the wrench at 100 Hz and
the pose and twist at 50 Hz (every second sample). Numbers are written with 17 significant
digits, so they read back exactly.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "io"))

from ingest_helpers import make_recording  # noqa: E402

STAMP0_NS = 1_700_000_000 * 10**9


def example_recording():
    """The recording that the examples hold (also used by the tests)."""
    return make_recording(np.random.default_rng(7), n_arms=2, n=100, rate=100.0, accel=False)


def _fmt(x: float) -> str:
    return repr(float(x))


def _roles(s):
    q = s.rotation.as_quat()
    return {
        "wrench": (1, np.hstack([s.force, s.torque]),
                   [f"wrench/{p}/{c}" for p in ("force", "torque") for c in "xyz"]),
        "pose": (2, np.hstack([s.position, q]),
                 [f"pose/position/{c}" for c in "xyz"]
                 + [f"pose/orientation/{c}" for c in "xyzw"]),
        "twist": (2, np.hstack([s.linear_velocity, s.angular_velocity]),
                  [f"twist/{p}/{c}" for p in ("linear", "angular") for c in "xyz"]),
    }


def write_plotjuggler(rec, path: Path) -> None:
    cols = ["__time"]
    for s in rec.sensors:
        for role, (_, _, names) in _roles(s).items():
            cols += [f"/{s.name}/{role}/header/stamp"] + [f"/{s.name}/{role}/{n}" for n in names]
    lines = [",".join(cols)]
    t_abs = STAMP0_NS * 1e-9 + rec.t
    for i in range(rec.n_samples):
        row = [_fmt(t_abs[i] + 0.0005)]  # receive time, half a millisecond after the stamp
        for s in rec.sensors:
            for _, (step, vals, names) in _roles(s).items():
                if i % step:
                    row += [""] * (len(names) + 1)
                else:
                    row += [_fmt(t_abs[i])] + [_fmt(v) for v in vals[i]]
        lines.append(",".join(row))
    path.write_text("\n".join(lines) + "\n")


def write_echo(rec, folder: Path) -> None:
    folder.mkdir(exist_ok=True)
    ns = STAMP0_NS + np.round(rec.t * 1e9).astype(np.int64)
    for s in rec.sensors:
        for role, (step, vals, _) in _roles(s).items():
            frame = f"{s.name}_ft" if role == "wrench" else "world"
            lines = [",".join([str(ns[i] // 10**9), str(ns[i] % 10**9), frame]
                              + [_fmt(v) for v in vals[i]])
                     for i in range(0, rec.n_samples, step)]
            (folder / f"{s.name}_{role}.csv").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    rec = example_recording()
    write_plotjuggler(rec, HERE / "plotjuggler_2arm.csv")
    write_echo(rec, HERE / "ros2_echo")
