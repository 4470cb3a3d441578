"""The library side of ``loadid inspect``: what streams a log holds, before a ``--map`` exists.

Stream dictionaries
-------------------
:attr:`Recording.streams <loadid_cli.types.Recording.streams>` and :class:`Inspection`
``.streams`` hold one plain dict per stream with these keys (missing keys mean "not known"):

``name``
    The stream: a role ``arm1.wrench`` for a read recording, else the topic or column group.
``topic``
    The MCAP topic, CSV column prefix or file name.
``type``
    Message type (``geometry_msgs/WrenchStamped``) or ``csv columns``.
``count``
    Number of samples (messages).
``rate_hz``
    1 / median sample period.
``jitter_s``
    Standard deviation of the sample periods, gaps left out (s).
``t_start``, ``t_end``, ``duration_s``
    Time span (s, in the recording's time scale).
``gaps``
    List of ``[start, end]`` (s) intervals longer than the gap limit (see
    :mod:`loadid_cli.io.align`); ``n_gaps`` their number.
``arm``, ``role``
    For streams read into a recording.
``encoding``
    MCAP message encoding (``cdr``, ``json``), in ``inspect``.
``clock``
    ``header`` or ``log``: which stamps the timing figures use, in ``inspect`` of MCAP
    (header stamps when the type has them and they are not all zero).
``child_frames``
    For ``/tf``-like topics in ``inspect``: the child frame names seen.
``time_origin_ns``
    The shift subtracted from wall-clock stamps (0 when none).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import DataFormatError
from .align import timing_summary
from .assemble import WALL_CLOCK_NS, default_arms
from .formats import detect_format, load
from .mapping import Mapping, load_mapping
from .mcap_container import McapScan, scan_mcap
from .messages import printable
from .ros_csv import (
    PLOTJUGGLER_FIELDS,
    ROLE_MESSAGE_TYPES,
    echo_csv_files,
    echo_files,
    plotjuggler_topics,
    read_echo_file,
    read_plotjuggler_frame,
)
from .rosbag import bag_folder, scan_bag_folder, scan_ros1_bags
from .tf_tree import tf_links, tf_tree_summary

__all__ = ["Inspection", "timing_summary", "inspect_log", "inspect_scan", "format_inspection",
           "suggest_mapping"]

_EXTRAS = "/extras/"


@dataclass(frozen=True)
class Inspection:
    """What ``loadid inspect`` reports.

    Attributes
    ----------
    source : str
    format : str
        ``mcap``, ``rosbag2 <storage> bag, <n> data files``, ``ROS 1 bag``, ``csv``,
        ``plotjuggler csv`` or ``ros2 echo csv folder``.
    streams : tuple of dict
        See the module docstring for the keys.
    arms : tuple of str
        The arms detected from the default names (or the mapping).
    messages : int
        Messages (rows) in the file.
    warnings : tuple of str
        Damage, and why a recording could not be built, if it could not.
    tf_tree : tuple of dict
        The links of ``/tf`` and ``/tf_static``: ``parent``, ``child``, ``kind`` (static or
        dynamic), ``count`` and, for dynamic links, ``rate_hz``.
    """

    source: str
    format: str
    streams: tuple[dict, ...]
    arms: tuple[str, ...]
    messages: int
    warnings: tuple[str, ...] = ()
    tf_tree: tuple[dict, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (the output of ``loadid inspect --json``)."""
        return {"source": self.source, "format": self.format, "arms": list(self.arms),
                "messages": self.messages, "streams": [dict(s) for s in self.streams],
                "tf_tree": [dict(e) for e in self.tf_tree], "warnings": list(self.warnings)}


def _clock(ch: Any, mapping: Mapping) -> tuple[np.ndarray, str]:
    """The stamps that a channel's timing figures use: header stamps if there are any."""
    f = ch.fields
    if mapping.time_source == "header" and "stamp" in f and f["stamp"].size and \
            np.any(f["stamp"] != 0):
        if "child" in f:  # /tf: one stream per child frame would be long; use log time
            return ch.log_time, "header"
        return np.sort(f["stamp"]), "header"
    return ch.log_time, "log"


def _origin(first_stamps: list[int]) -> int:
    origin = min(first_stamps) if first_stamps else 0
    return origin if origin >= WALL_CLOCK_NS else 0


def _scan_arms(scan: McapScan, mapping: Mapping) -> tuple[str, ...]:
    if mapping.topics:
        return tuple(sorted({k.rsplit(".", 1)[0] for k in mapping.topics}))
    return tuple(default_arms(list(scan.channels)))


def inspect_scan(source: str, scan: McapScan, mapping: Mapping, kind: str = "mcap"
                 ) -> Inspection:
    """The :class:`Inspection` of a scanned log; the sensor streams before ``/extras/*``."""
    topics = sorted(scan.channels, key=lambda t: (t.startswith(_EXTRAS), t))
    clocks = {t: _clock(scan.channels[t], mapping) for t in topics}
    origin = _origin([int(ns[0]) for ns, _ in clocks.values() if ns.size])
    out = []
    for topic in topics:
        ch = scan.channels[topic]
        ns, clock = clocks[topic]
        d = {"name": topic, "topic": topic, "type": ch.schema or "unknown",
             "encoding": ch.encoding, "clock": clock}
        d.update(timing_summary((np.sort(ns) - origin) * 1e-9))
        d["count"] = int(ch.count)
        if "child" in ch.fields:
            d["child_frames"] = sorted({printable(c.decode("utf-8", "replace"))
                                        for c in np.unique(ch.fields["child"]).tolist()})
        d["time_origin_ns"] = int(origin)
        out.append(d)
    warnings = list(scan.warnings)
    try:
        tree = tuple(tf_tree_summary(tf_links(source, scan, mapping.time_source == "log")))
    except DataFormatError as err:  # a tree with two parents is still worth listing
        tree = ()
        warnings.append(str(err))
    return Inspection(source=source, format=kind, streams=tuple(out),
                      arms=_scan_arms(scan, mapping), messages=scan.messages,
                      warnings=tuple(warnings), tf_tree=tree)


def _inspect_echo_folder(path: Path, mapping: Mapping) -> Inspection:
    paths = echo_csv_files(path)
    files = echo_files(paths, mapping, str(path))
    if not files:
        raise DataFormatError(
            f"{path}: no per-topic CSV files found (expected names such as arm1_wrench.csv) "
            f"and no metadata.yaml of a rosbag2 bag; files: "
            f"{', '.join(sorted(p.name for p in path.iterdir())[:20]) or 'none (empty folder)'}"
        )
    warnings: list[str] = []
    read = {k: read_echo_file(p, k[1], True, warnings) for k, p in files.items()}
    origin = _origin([int(d.stamp.min()) for d in read.values() if d.stamp.size])
    streams = []
    for (arm, role), d in read.items():
        s = {"name": f"{arm}.{role}", "topic": files[(arm, role)].name,
             "type": ROLE_MESSAGE_TYPES[role], "arm": arm, "role": role}
        s.update(timing_summary(np.sort(d.stamp - origin) * 1e-9))
        s["time_origin_ns"] = origin
        streams.append(s)
    return Inspection(source=str(path), format="ros2 echo csv folder", streams=tuple(streams),
                      arms=tuple(sorted({a for a, _ in files})),
                      messages=sum(s["count"] for s in streams), warnings=tuple(warnings))


def _inspect_plotjuggler(path: Path) -> Inspection:
    df = read_plotjuggler_frame(path)
    found = plotjuggler_topics(list(df.columns))
    t = pd.to_numeric(df["__time"], errors="coerce").to_numpy(dtype=float) if "__time" in \
        df.columns else np.arange(df.shape[0], dtype=float)
    finite = t[np.isfinite(t)]
    if finite.size and finite.min() >= WALL_CLOCK_NS * 1e-9:  # wall clock: from the first row
        t = t - finite.min()
    streams = []
    for topic, role in sorted(found.items(), key=lambda kv: (kv[0].startswith(_EXTRAS), kv)):
        first = f"{topic}/{PLOTJUGGLER_FIELDS[role][0][1]}/x"
        rows = np.flatnonzero(pd.to_numeric(df[first], errors="coerce").notna().to_numpy())
        s = {"name": topic, "topic": topic, "type": ROLE_MESSAGE_TYPES[role], "role": role}
        s.update(timing_summary(np.sort(t[rows])))
        streams.append(s)
    return Inspection(source=str(path), format="plotjuggler csv", streams=tuple(streams),
                      arms=tuple(default_arms(list(found))), messages=int(df.shape[0]))


def _inspect_csv(path: Path, mapping: Mapping) -> Inspection:
    rec = load(path, mapping)
    streams = []
    for s in rec.streams:
        d = dict(s)
        if "rate_hz" not in d:
            d.update(timing_summary(rec.t))
        streams.append(d)
    return Inspection(source=str(path), format="csv", streams=tuple(streams),
                      arms=rec.sensor_names, messages=rec.n_samples, warnings=rec.warnings)


def inspect_log(path: str | Path, mapping: Mapping | str | Path | None = None) -> Inspection:
    """List the streams of a log: topic or column group, type, count, rate, span, gaps, arms.

    Parameters
    ----------
    path : str or Path
        An MCAP file, a rosbag2 folder, a ROS 1 bag, a CSV log (canonical or PlotJuggler), or
        a folder of ``ros2 topic echo --csv`` files.
    mapping : Mapping or path, optional

    Returns
    -------
    Inspection

    Raises
    ------
    DataFormatError
        The log cannot be read at all: not MCAP, a bag without data files (or, without the
        ``rosbags`` package, a sqlite3 or ROS 1 bag), a folder without per-topic CSV files, a
        CSV log that does not make a recording.
    """
    path = Path(path)
    if not isinstance(mapping, Mapping):
        mapping = load_mapping(mapping)
    kind = detect_format(path)
    if kind == "mcap":
        return inspect_scan(str(path), scan_mcap(path), mapping)
    if kind == "rosbag2":
        bag = bag_folder(path)
        return inspect_scan(str(path), scan_bag_folder(bag), mapping, kind=bag.describe())
    if kind == "ros1 bag":
        return inspect_scan(str(path), scan_ros1_bags([path]), mapping, kind="ROS 1 bag")
    if kind == "echo folder":
        mcaps = sorted(path.glob("*.mcap"))
        if len(mcaps) == 1:
            return inspect_scan(str(path), scan_mcap(mcaps[0]), mapping)
        return _inspect_echo_folder(path, mapping)
    if kind == "plotjuggler csv":
        return _inspect_plotjuggler(path)
    return _inspect_csv(path, mapping)


def format_inspection(ins: Inspection) -> str:
    """The readable table that ``loadid inspect`` prints (its warnings go to stderr apart)."""
    lines = [f"{ins.source}: {ins.format}, {ins.messages} messages"]
    rows = [("stream", "type", "count", "rate Hz", "jitter ms", "span s", "gaps")]
    for s in ins.streams:
        rate = s.get("rate_hz")
        jit = s.get("jitter_s")
        span = (f"{s['t_start']:.3f}–{s['t_end']:.3f}" if "t_start" in s else "-")
        rows.append((
            str(s.get("name")), str(s.get("type", "")), str(s.get("count", "")),
            f"{rate:.1f}" if rate else "-", f"{1e3 * jit:.3f}" if jit is not None else "-",
            span, str(s.get("n_gaps", 0)),
        ))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))
    for s in ins.streams:
        if s.get("child_frames"):
            lines.append(f"  {s['name']} child frames: {', '.join(s['child_frames'][:20])}")
    if ins.tf_tree:
        lines.append("tf tree (parent -> child):")
        for e in ins.tf_tree:
            rate = f", {e['rate_hz']:.1f} Hz" if e.get("rate_hz") else ""
            lines.append(f"  {e['parent']} -> {e['child']}  {e['kind']}, {e['count']} "
                         f"transform{'s' * (e['count'] != 1)}{rate}")
    lines.append(f"arms: {', '.join(ins.arms) if ins.arms else 'none detected'}")
    # the warnings go to stderr (the CLI prints them), never into the table
    return "\n".join(lines)


def _toml_key(name: str) -> str:
    return '"' + name.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _arm_name(topic: str) -> str:
    """An arm name from a wrench topic: its namespace, else the topic (``/netft_data``)."""
    head, _, last = topic.strip("/").rpartition("/")
    base = head if head and last in ("wrench", "data", "ft", "raw") else topic.strip("/")
    return "".join(c if c.isalnum() else "_" for c in base).strip("_") or "arm"


def suggest_mapping(ins: Inspection) -> str:
    """A ``--map`` file (TOML text) proposed from the streams that ``inspect`` found.

    Every ``WrenchStamped`` topic, whatever its name (``/ft_sensor/wrench``,
    ``/force_torque_sensor_broadcaster/wrench``, ``/netft_data``), is an arm; its pose, twist,
    accel and IMU are the topics of those types in the same namespace. When a role has no such
    topic but ``/tf`` exists, a ``[frames]`` block to fill in is proposed with the child frames
    seen. The text says that it is a proposal; check it before use.
    """
    roles = {"geometry_msgs/WrenchStamped": "wrench", "geometry_msgs/PoseStamped": "pose",
             "geometry_msgs/TwistStamped": "twist", "geometry_msgs/AccelStamped": "accel",
             "sensor_msgs/Imu": "imu"}
    streams = [s for s in ins.streams if s.get("type") in roles]
    wrenches = [s["topic"] for s in streams if roles[s["type"]] == "wrench"]
    lines = [f"# --map proposed by `loadid inspect --suggest-map {ins.source}`;",
             "# check every line before use (arm names and topics are guesses)", "", "[topics]"]
    used: set[str] = set()
    no_pose = []
    for topic in sorted(wrenches):
        arm = _arm_name(topic)
        while arm in used:
            arm += "_2"
        used.add(arm)
        ns = topic.rpartition("/")[0]
        lines.append(f"{_toml_key(arm + '.wrench')} = {_toml_key(topic)}")
        for s in streams:
            role = roles[s["type"]]
            if role != "wrench" and s["topic"].rpartition("/")[0] == ns and ns:
                lines.append(f"{_toml_key(arm + '.' + role)} = {_toml_key(s['topic'])}")
        if not any(s["topic"].rpartition("/")[0] == ns and ns and roles[s["type"]] == "pose"
                   for s in streams):
            no_pose.append(arm)
    if not wrenches:
        lines.append("# no geometry_msgs/WrenchStamped topic found")
    frames = sorted({f for s in ins.streams for f in s.get("child_frames", [])}
                    | {e["child"] for e in ins.tf_tree})
    if no_pose and frames:
        parents = {e["parent"] for e in ins.tf_tree}
        roots = sorted(parents - {e["child"] for e in ins.tf_tree})
        # a sensor frame is usually a leaf of the tree (nothing is mounted on it)
        leaves = [f for f in frames if f not in parents] or frames
        lines += ["", "[frames]  # the pose from the tf tree: pick each sensor's frame",
                  f"fixed = {_toml_key(roots[0] if roots else 'world')}"]
        lines += [f"{_toml_key(arm)} = {_toml_key(leaves[i % len(leaves)])}  # one of: "
                  f"{', '.join(frames[:12])}" for i, arm in enumerate(no_pose)]
    elif no_pose:
        lines += ["", f"# no pose found for {', '.join(no_pose)}: map one with "
                      '"<arm>.pose" = "/topic"']
    return "\n".join(lines) + "\n"
