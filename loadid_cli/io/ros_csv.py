"""CSV exports of the ROS ecosystem: PlotJuggler's CSV and ``ros2 topic echo --csv`` files.

PlotJuggler
-----------
One CSV with a time column ``__time`` (seconds) and one column per message field, named by
topic and field path, for example ``/arm1/wrench/wrench/force/x``. Series of different rates
share the rows and leave their cells empty where they have no sample; each topic's samples are
the rows where its columns are filled. When a ``<topic>/header/stamp`` column is present and
``time_source = "header"`` (the default), it is the topic's time, else ``__time`` is. Fields
read per role: ``wrench/force/{x,y,z}``, ``wrench/torque/…``; ``pose/position/…``,
``pose/orientation/{x,y,z,w}``; ``twist/linear/…``, ``twist/angular/…``; ``accel/linear/…``,
``accel/angular/…``; for ``imu``: ``angular_velocity/…``, ``linear_acceleration/…``. A pose from
``/tf`` is read from the columns ``…/<child>/translation/…`` and ``…/<child>/rotation/…`` when
``[frames]`` names the child frame.

``ros2 topic echo --csv``
-------------------------
One file per topic, rows of the flattened message without a header line: ``sec, nanosec,
frame_id`` and then the fields in message order (WrenchStamped: 9 columns, PoseStamped: 10,
TwistStamped and AccelStamped: 9, Imu: 40). The role and the arm come from the file name:
``arm1_wrench.csv`` (or ``arm1-wrench.csv``, ``arm1.wrench.csv``) is ``arm1.wrench``; a
``[topics]`` table may map a role to a file name instead (``"arm1.wrench" = "left_ft.csv"``).
They are given as a folder, or as several files. A rosbag2 bag folder (one with a
``metadata.yaml``) is never taken for such a folder: :func:`loadid_cli.io.load` reads it as a
bag (see :mod:`loadid_cli.io.rosbag`).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DataFormatError
from ..types import Recording
from .assemble import (
    TimedRole,
    assemble_recording,
    clean_stream,
    frames_table,
    role_topics,
)
from .common import describe_rows, one_line, seconds_to_ns
from .mapping import Mapping
from .messages import printable

__all__ = [
    "ECHO_COLUMNS",
    "PLOTJUGGLER_FIELDS",
    "is_plotjuggler",
    "read_header",
    "read_plotjuggler",
    "ROLE_MESSAGE_TYPES",
    "read_folder",
    "read_echo_file",
    "echo_files",
    "echo_csv_files",
    "plotjuggler_topics",
    "read_plotjuggler_frame",
]

#: Column count of one ``ros2 topic echo --csv`` row per role (sec, nanosec, frame_id, fields).
ECHO_COLUMNS = {"wrench": 9, "pose": 10, "twist": 9, "accel": 9, "imu": 40}
#: ``(field in loadid, PlotJuggler sub-path, components)`` per role.
PLOTJUGGLER_FIELDS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "wrench": (("force", "wrench/force", "xyz"), ("torque", "wrench/torque", "xyz")),
    "pose": (("position", "pose/position", "xyz"), ("orientation", "pose/orientation", "xyzw")),
    "twist": (("linear", "twist/linear", "xyz"), ("angular", "twist/angular", "xyz")),
    "accel": (("linear", "accel/linear", "xyz"), ("angular", "accel/angular", "xyz")),
    "imu": (("angular_velocity", "angular_velocity", "xyz"),
            ("linear_acceleration", "linear_acceleration", "xyz")),
}
#: The message type that each role's columns come from.
ROLE_MESSAGE_TYPES = {
    "wrench": "geometry_msgs/WrenchStamped", "pose": "geometry_msgs/PoseStamped",
    "twist": "geometry_msgs/TwistStamped", "accel": "geometry_msgs/AccelStamped",
    "imu": "sensor_msgs/Imu",
}
# where each field sits in an echo row (after sec, nanosec, frame_id)
_ECHO_LAYOUT: dict[str, tuple[tuple[str, int, int], ...]] = {
    "wrench": (("force", 3, 6), ("torque", 6, 9)),
    "pose": (("position", 3, 6), ("orientation", 6, 10)),
    "twist": (("linear", 3, 6), ("angular", 6, 9)),
    "accel": (("linear", 3, 6), ("angular", 6, 9)),
    "imu": (("angular_velocity", 16, 19), ("linear_acceleration", 28, 31)),
}


def is_plotjuggler(columns: Sequence[str]) -> bool:
    """True for PlotJuggler-style columns (``__time`` or topic paths such as ``/a/wrench/…``)."""
    cols = [str(c).strip() for c in columns]
    return "__time" in cols or any(c.startswith("/") and "/" in c[1:] for c in cols)


def read_header(path: Path) -> list[str]:
    """The stripped column names of the first line of a CSV file."""
    with open(path, encoding="utf-8", errors="replace") as fh:
        line = fh.readline()
    return [c.strip() for c in line.rstrip("\r\n").split(",")]


# ------------------------------------------------------------------------------------------
# PlotJuggler
# ------------------------------------------------------------------------------------------

def plotjuggler_topics(columns: list[str]) -> dict[str, str]:
    """topic -> role for every topic with a complete set of columns for a role."""
    cols = set(columns)
    out: dict[str, str] = {}
    for c in columns:
        for role, fields in PLOTJUGGLER_FIELDS.items():
            _, sub, comps = fields[0]
            suffix = f"/{sub}/{comps[0]}"
            if c.endswith(suffix):
                topic = c[: -len(suffix)]
                if all(f"{topic}/{s}/{k}" in cols for _, s, cs in fields for k in cs):
                    out.setdefault(topic, role)
    return out


def _pj_stream(src: str, df: pd.DataFrame, topic: str, role: str, mapping: Mapping,
               drop_nan: bool, warnings: list[str], child: str | None = None) -> TimedRole:
    fields = PLOTJUGGLER_FIELDS[role]
    if child is not None:
        fields = (("position", f"{child}/translation", "xyz"),
                  ("orientation", f"{child}/rotation", "xyzw"))
    names = {f: [f"{topic}/{sub}/{k}" for k in comps] for f, sub, comps in fields}
    used = [c for cs in names.values() for c in cs]
    block = df[used].apply(pd.to_numeric, errors="coerce").to_numpy(dtype=float)
    filled = ~np.all(np.isnan(block), axis=1)  # rows where this topic has a sample
    stamp_col = f"{topic}/header/stamp"
    if mapping.time_source == "header" and stamp_col in df.columns:
        tcol = stamp_col
    elif "__time" in df.columns:
        tcol = "__time"
    else:
        raise DataFormatError(f"{src}: no __time column; expected PlotJuggler's CSV export")
    t = pd.to_numeric(df[tcol], errors="coerce").to_numpy(dtype=float) * mapping.time_scale
    rows = np.flatnonzero(filled)
    part = block[rows]
    tr = t[rows]
    bad = np.flatnonzero(~(np.all(np.isfinite(part), axis=1) & np.isfinite(tr)))
    if bad.size:
        if not drop_nan:
            raise DataFormatError(
                f"{src}: topic {topic} has empty, NaN or inf values at "
                f"{describe_rows(rows[bad] + 2)}; fix the log or pass --drop-nan"
            )
        warnings.append(f"{src}: dropped {bad.size} incomplete row(s) of topic {topic}")
        keep = np.ones(rows.size, bool)
        keep[bad] = False
        part, tr = part[keep], tr[keep]
    vals, j = {}, 0
    for f, cs in names.items():
        vals[f] = part[:, j:j + len(cs)]
        j += len(cs)
    stamp = seconds_to_ns(tr, src, f"the time of topic {topic}")
    return TimedRole(stamp=stamp, values=vals,
                     meta={"name": "", "topic": topic, "type": ROLE_MESSAGE_TYPES[role]})


def read_plotjuggler(
    path: str | Path,
    mapping: Mapping | None = None,
    reference: str | None = None,
    gravity: np.ndarray | None = None,
    drop_nan: bool = False,
) -> Recording:
    """Read a PlotJuggler CSV export (see the module docstring).

    Raises
    ------
    DataFormatError
        No sensor topics, a missing role (the message lists the topics present), or bad values.
    """
    path = Path(path)
    src = str(path)
    mapping = mapping or Mapping()
    df = read_plotjuggler_frame(path)
    found = plotjuggler_topics(list(df.columns))
    frames = frames_table(mapping)
    # topic names as the MCAP reader sees them: every role topic, plus /tf when present
    present = list(found)
    if any("/translation/x" in c for c in df.columns):
        present.append("/tf")
    roles = role_topics(mapping, present, frames)
    if not roles:
        raise DataFormatError(
            f"{src}: no sensor topics found; expected columns such as /arm1/wrench/wrench/force/x"
            f"; topics present: {', '.join(sorted(found)) or 'none'}"
        )
    warnings: list[str] = []
    data = {}
    for arm, r in roles.items():
        for role, topic in r.items():
            child = None
            if role == "pose" and topic not in found:
                spec = frames.get(arm, {})
                if "child" in spec:
                    hits = [c[: -len(f"/{spec['child']}/translation/x")] for c in df.columns
                            if c.endswith(f"/{spec['child']}/translation/x")]
                    if hits:
                        child, topic = str(spec["child"]), hits[0]
            if child is None and found.get(topic) != role:
                raise DataFormatError(
                    f"{src}: no {role} columns for {arm}.{role} (topic {topic}); topics "
                    f"present: {', '.join(f'{k} ({v})' for k, v in sorted(found.items()))}"
                )
            d = _pj_stream(src, df, topic, role, mapping, drop_nan, warnings, child=child)
            st, vals = clean_stream(src, topic, d.stamp, d.values, warnings)
            d.meta.update(name=f"{arm}.{role}")
            data[(arm, role)] = TimedRole(stamp=st, values=vals, meta=d.meta)
    return assemble_recording(src, data, mapping, reference=reference, gravity=gravity,
                              warnings=warnings,
                              present=[f"{k} ({v})" for k, v in sorted(found.items())])


# ------------------------------------------------------------------------------------------
# ros2 topic echo --csv
# ------------------------------------------------------------------------------------------

_SPLIT = re.compile(r"[^A-Za-z0-9]+")


def _echo_role(path: Path) -> tuple[str, str] | None:
    """``(arm, role)`` from a file name such as ``arm1_wrench.csv``."""
    parts = [p for p in _SPLIT.split(path.stem) if p]
    if len(parts) >= 2 and parts[-1] in ECHO_COLUMNS:
        return "_".join(parts[:-1]), parts[-1]
    return None


def read_plotjuggler_frame(path: Path) -> pd.DataFrame:
    """The cells of a PlotJuggler CSV, with stripped column names.

    Raises
    ------
    DataFormatError
        Not a readable CSV file, or duplicate column names.
    """
    src = str(path)
    try:
        df = pd.read_csv(path, skipinitialspace=True, low_memory=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        raise DataFormatError(f"{src}: not a readable CSV file ({one_line(err)})") from err
    header = [printable(c) for c in read_header(path)]
    dup = sorted({c for c in header if header.count(c) > 1})
    if dup:
        raise DataFormatError(f"{src}: duplicate column name(s) {', '.join(dup[:5])}; each "
                              "column must appear once")
    df.columns = [printable(str(c).strip()) for c in df.columns]
    return df


def read_echo_file(path: Path, role: str, drop_nan: bool, warnings: list[str]) -> TimedRole:
    """The rows of one ``ros2 topic echo --csv`` file of a role (see the module docstring).

    Raises
    ------
    DataFormatError
        Not CSV, the wrong column count for the role, or bad values (unless dropped).
    """
    src = str(path)
    try:
        df = pd.read_csv(path, header=None, skipinitialspace=True, low_memory=False,
                         keep_default_na=False, na_values=["nan", "NaN", "inf", "-inf"])
    except pd.errors.EmptyDataError as err:
        raise DataFormatError(f"{src}: empty file; expected ros2 topic echo --csv rows") from err
    except (pd.errors.ParserError, UnicodeDecodeError) as err:
        raise DataFormatError(f"{src}: not a readable CSV file ({one_line(err)})") from err
    first = 0
    if df.shape[0] and pd.isna(pd.to_numeric(df.iloc[0, 0], errors="coerce")):
        first = 1  # a header line added by hand
        df = df.iloc[1:]
    want = ECHO_COLUMNS[role]
    if df.shape[1] != want:
        raise DataFormatError(
            f"{src}: {df.shape[1]} columns; expected {want} for a {ROLE_MESSAGE_TYPES[role]} "
            "row of ros2 topic echo --csv (sec, nanosec, frame_id, fields)"
        )
    num = df.drop(columns=[2]).apply(pd.to_numeric, errors="coerce")
    num.insert(2, 2, 0.0)
    block = num.to_numpy(dtype=float)
    bad = np.flatnonzero(~np.all(np.isfinite(block), axis=1))
    if bad.size:
        if not drop_nan:
            raise DataFormatError(
                f"{src}: non-numeric, NaN or inf values at {describe_rows(bad + 1 + first)}; "
                "fix the log or pass --drop-nan"
            )
        warnings.append(f"{src}: dropped {bad.size} row(s) with NaN, inf or text")
        block = np.delete(block, bad, axis=0)
    # builtin_interfaces/Time: int32 sec, uint32 nanosec
    bad = np.flatnonzero((np.abs(block[:, 0]) >= 2**31) | (block[:, 1] < 0)
                         | (block[:, 1] >= 2**32))
    if bad.size:
        raise DataFormatError(
            f"{src}: sec, nanosec out of range at {describe_rows(bad + 1 + first)}; expected "
            "the int32 seconds and uint32 nanoseconds of a ROS time stamp"
        )
    stamp = block[:, 0].astype(np.int64) * 1_000_000_000 + block[:, 1].astype(np.int64)
    vals = {name: block[:, a:b] for name, a, b in _ECHO_LAYOUT[role]}
    return TimedRole(stamp=stamp, values=vals,
                     meta={"name": "", "topic": path.name, "type": ROLE_MESSAGE_TYPES[role]})


def echo_files(paths: list[Path], mapping: Mapping, src: str) -> dict[tuple[str, str], Path]:
    by_name = {p.name: p for p in paths} | {p.stem: p for p in paths}
    out: dict[tuple[str, str], Path] = {}
    if mapping.topics:
        for key, name in mapping.topics.items():
            arm, _, role = key.rpartition(".")
            cand = by_name.get(name) or by_name.get(Path(name).name) or by_name.get(
                "_".join(p for p in _SPLIT.split(name) if p))
            if cand is None:
                raise DataFormatError(
                    f"{src}: file {name!r} for {key} not found; files: "
                    f"{', '.join(sorted(p.name for p in paths))}"
                )
            if role not in ECHO_COLUMNS:
                raise DataFormatError(f"{mapping.source}: [topics] {key}: unknown role {role!r}")
            out[(arm, role)] = cand
    else:
        for p in paths:
            ar = _echo_role(p)
            if ar is not None:
                out[ar] = p
    return out


def echo_csv_files(folder: Path) -> list[Path]:
    """The ``.csv`` and ``.txt`` files of a folder, sorted."""
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in (".csv", ".txt"))


def read_folder(
    path: str | Path | Sequence[str | Path],
    mapping: Mapping | None = None,
    reference: str | None = None,
    gravity: np.ndarray | None = None,
    drop_nan: bool = False,
) -> Recording:
    """Read ``ros2 topic echo --csv`` files (a folder or several files).

    Parameters
    ----------
    path : path or sequence of paths
        A folder of ``<arm>_<role>.csv`` files, or the files themselves.
    mapping, reference, gravity, drop_nan
        As in :func:`loadid_cli.io.csv.read_csv`.

    Raises
    ------
    DataFormatError
        No usable files, a file whose rows do not have the role's column count, bad values.
    """
    mapping = mapping or Mapping()
    if isinstance(path, str | Path):
        folder = Path(path)
        src = str(folder)
        paths = echo_csv_files(folder) if folder.is_dir() else [folder]
    else:
        paths = [Path(p) for p in path]
        src = ", ".join(str(p) for p in paths[:3]) + (" ..." if len(paths) > 3 else "")
    files = echo_files(paths, mapping, src)
    if not files:
        raise DataFormatError(
            f"{src}: no per-topic CSV files found; expected names such as arm1_wrench.csv, "
            f"arm1_pose.csv, arm1_twist.csv; files: "
            f"{', '.join(p.name for p in paths[:20]) or 'none (the folder is empty)'}"
        )
    warnings: list[str] = []
    data = {}
    for (arm, role), p in files.items():
        d = read_echo_file(p, role, drop_nan, warnings)
        st, vals = clean_stream(str(p), p.name, d.stamp, d.values, warnings)
        d.meta.update(name=f"{arm}.{role}")
        data[(arm, role)] = TimedRole(stamp=st, values=vals, meta=d.meta)
    # arms in the order of their names, so that arm1 is the default reference
    data = dict(sorted(data.items(), key=lambda kv: (kv[0][0], list(ECHO_COLUMNS).index(
        kv[0][1]))))
    return assemble_recording(src, data, mapping, reference=reference, gravity=gravity,
                              warnings=warnings, present=sorted(p.name for p in paths))
