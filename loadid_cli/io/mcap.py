"""Reader of ROS 2 MCAP logs (``ros2 bag record -s mcap``) into a :class:`Recording`.

The container is scanned by :func:`~loadid_cli.io.mcap_container.scan_mcap` (one streaming
pass, damage recovered and reported); this module picks the topics of each arm's roles and
hands them to :func:`~loadid_cli.io.assemble.assemble_recording`. Messages are CDR
(:mod:`~loadid_cli.io.decode_cdr`) or JSON (:mod:`~loadid_cli.io.decode_json`).

Roles and topics
----------------
Each sensor (arm) has the roles ``wrench`` (``geometry_msgs/msg/WrenchStamped``), ``pose``
(``PoseStamped``, ``TransformStamped`` or ``tf2_msgs/msg/TFMessage``), ``twist``
(``TwistStamped``), ``accel`` (``AccelStamped``, optional) and ``imu`` (``sensor_msgs/msg/Imu``,
optional). Without a ``[topics]`` table, the arms are the prefixes of the topics
``/<arm>/wrench`` (or of a ``/<arm>/pose`` with a twist or accel), and their roles are at
``/<arm>/pose``, ``/<arm>/twist``, ``/<arm>/accel`` and ``/<arm>/imu``. ``wrench`` and ``pose``
are required, and an arm that has some of its topics but not these is an error that names the
missing topic; a missing twist is differentiated from the pose (with a warning). A
``[topics]`` table maps ``<arm>.<role>`` to any topic; then the arms are those it names.
Extra numeric series are read from ``std_msgs/msg/Float64`` topics named ``/extras/<name>``.

A pose from ``/tf`` needs the child frame of the sensor, given in the mapping::

    [frames]
    arm1 = "left_ft_sensor"          # child_frame_id of the transform world -> sensor
    [frames.arm2]                    # or a table:
    child = "right_ft_sensor"
    parent = "world"                 # optional: also require this header.frame_id
    imu_gravity = true               # Imu linear_acceleration includes gravity (REP 145)

Time is the header stamp (``time_source = "header"``, the default) or the MCAP log time
(``time_source = "log"``). Stamps at or after 1e6 s (wall-clock time) are shifted so that the
first sample of the time base is t = 0; the shift is kept in each stream's ``time_origin_ns``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._parallel import background
from ..errors import DataFormatError
from ..frames import rotate
from ..types import Recording
from .assemble import (
    TimedRole,
    arm_prefixes,
    assemble_recording,
    check_required_roles,
    clean_stream,
    fixed_frame,
    frames_table,
    role_topics,
)
from .common import import_rotations
from .mapping import Mapping
from .mcap_container import ChannelData, McapScan, scan_mcap
from .messages import ROLE_TYPES, ROLES, SUPPORTED_TYPES, printable
from .tf_tree import TF_TOPICS, compose_chain, static_wrench_transform, tf_chain, tf_links
from .urdf import URDF_TOPIC, UrdfConfig, UrdfKinematics, joint_series, urdf_config

__all__ = ["read_mcap", "recording_from_scan", "timed_roles", "mcap_role_topics",
           "wanted_channel"]


def read_mcap(
    path: str | Path,
    mapping: Mapping | None = None,
    reference: str | None = None,
    gravity: np.ndarray | None = None,
    drop_nan: bool = False,
) -> Recording:
    """Read a ROS 2 MCAP log into a :class:`~loadid_cli.types.Recording`.

    Parameters
    ----------
    path : str or Path
        An ``.mcap`` file (for example from ``ros2 bag record -s mcap``).
    mapping : Mapping, optional
        ``[topics]`` (role ``<arm>.<role>`` → topic), ``[frames]`` (child frames in ``/tf``),
        ``[alignment]`` (``base`` role, ``max_gap`` seconds), ``time_source`` and the frame
        conventions. See the module docstring and ``docs/ingestion.md``.
    reference : str, optional
        Reference arm; default the mapping's, else the first arm in sorted order.
    gravity : ndarray, optional
        World gravity; default the mapping's, else (0, 0, -9.81).
    drop_nan : bool
        Drop messages with NaN or inf values (with a warning) instead of failing.

    Returns
    -------
    Recording
        On the time base of the reference arm's wrench stamps (or ``[alignment] base``). Its
        ``streams`` hold one dict per role read (see :mod:`loadid_cli.io.inspect`), and its
        ``warnings`` the damage, gaps and dropped samples.

    Raises
    ------
    DataFormatError
        Not MCAP, a missing topic (the message lists the topics present), a topic of an
        unexpected type, or undecodable messages.
    SyncError
        The streams do not overlap in time.
    """
    path = Path(path)
    src = str(path)
    mapping = mapping or Mapping()
    # scipy's import (Python's work) beside the scan, which decompresses, checks the CRCs and
    # decodes mostly without the GIL; the recording is built with it after the scan
    scipy_loaded = background(import_rotations)
    scan = scan_mcap(path, wanted_channel(mapping))
    scipy_loaded.result()
    return recording_from_scan(src, scan, mapping, reference=reference, gravity=gravity,
                               drop_nan=drop_nan)


def recording_from_scan(src: str, scan: McapScan, mapping: Mapping, reference: str | None = None,
                        gravity: np.ndarray | None = None, drop_nan: bool = False) -> Recording:
    """The :class:`Recording` of a scanned log (MCAP, or a bag read through ``rosbags``).

    Parameters
    ----------
    src : str
        For messages.
    scan : McapScan
        Channels by topic with their decoded arrays.
    mapping, reference, gravity, drop_nan
        As in :func:`read_mcap`.
    """
    data, warnings = timed_roles(src, scan, mapping, drop_nan)
    extras = {}
    for topic, ch in scan.channels.items():
        if topic.startswith("/extras/") and ch.schema == "std_msgs/Float64" and ch.fields:
            extras[topic[len("/extras/"):]] = (ch.log_time, ch.fields["data"])
    return assemble_recording(src, data, mapping, reference=reference, gravity=gravity,
                              extras=extras, warnings=warnings)


def timed_roles(src: str, scan: McapScan, mapping: Mapping, drop_nan: bool = False
                ) -> tuple[dict[tuple[str, str], TimedRole], list[str]]:
    """The checked, sorted stream of every ``(arm, role)`` of a scanned log, and the warnings.

    The roles in their usual order (see :func:`recording_from_scan`, which assembles them).
    """
    rd = _Read(src=src, scan=scan, mapping=mapping, frames=frames_table(mapping),
               warnings=list(scan.warnings), drop_nan=drop_nan)
    roles = mcap_role_topics(src, mapping, list(scan.channels), rd.frames)
    fixed = fixed_frame(mapping)
    urdf = urdf_config(mapping)
    links = tf_links(src, scan, mapping.time_source == "log") if fixed is not None else {}
    data: dict[tuple[str, str], TimedRole] = {}
    for arm, r in roles.items():
        for role in sorted(r, key=lambda x: x != "wrench"):  # the wrench first
            if role == "pose" and urdf is not None and arm in rd.frames and r[role] == "/tf":
                pose, twist = _urdf_motion(rd, urdf, fixed, arm, data[(arm, "wrench")])
                data[(arm, "pose")] = pose
                if "twist" not in r:
                    data[(arm, "twist")] = twist
            elif role == "pose" and fixed is not None and arm in rd.frames and \
                    r[role] in TF_TOPICS:
                data[(arm, role)] = _tree_pose(rd, links, fixed, arm, data[(arm, "wrench")])
                data[(arm, "wrench")] = _wrench_in_sensor_frame(rd, links, arm,
                                                                data[(arm, "wrench")])
            else:
                data[(arm, role)] = _role_data(rd, arm, role, r[role])
        # the roles in their usual order, for the streams listing
        for role in [x for x in (*r, *ROLES) if (arm, x) in data]:
            data[(arm, role)] = data.pop((arm, role))
    return data, rd.warnings


def wanted_channel(mapping: Mapping) -> Callable[[str, str], bool]:
    """``want(topic, schema)``: the channels that a recording may use, to be decoded."""
    wanted_topics: set[str] = set(mapping.topics.values())
    if isinstance(mapping.raw.get("urdf"), dict):
        wanted_topics.add(str(mapping.raw["urdf"].get("topic", URDF_TOPIC)))

    def want(topic: str, schema: str) -> bool:
        # the mapped topics, and every topic that a default name could pick
        return schema in SUPPORTED_TYPES and (
            topic in wanted_topics or topic.startswith("/extras/")
            or topic.rsplit("/", 1)[-1] in ROLES or topic in ("/tf", "/tf_static")
        )

    return want


def mcap_role_topics(src: str, mapping: Mapping, topics: list[str], frames: dict
                     ) -> dict[str, dict[str, str]]:
    """``arm -> role -> topic`` of a log's topics, every arm with its required roles.

    Raises
    ------
    DataFormatError
        No sensor topics, or an arm without a wrench or a pose topic.
    """
    roles = role_topics(mapping, topics, frames)
    if not roles:
        raise DataFormatError(
            f"{src}: no sensor topics found; expected /<arm>/wrench, /<arm>/pose, /<arm>/twist "
            f"or a [topics] table in --map; topics present: {', '.join(sorted(topics)) or 'none'}"
        )
    check_required_roles(src, roles, topics, arm_prefixes(topics))
    return roles


@dataclass(frozen=True)
class _Read:
    """What every role of one log is read with."""

    src: str
    scan: McapScan
    mapping: Mapping
    frames: dict
    warnings: list[str]
    drop_nan: bool
    cache: dict = field(default_factory=dict)  # a URDF model and joint series, built once

    def times(self, ch: ChannelData, stamp: np.ndarray | None, log: np.ndarray) -> np.ndarray:
        """Header stamps, or the log time when asked for or when the stamps are all zero."""
        if self.mapping.time_source == "log" or stamp is None:
            return log
        if stamp.size and np.all(stamp == 0):
            self.warnings.append(f"{self.src}: topic {ch.topic} has zero header stamps; used "
                                 "the log time")
            return log
        return stamp


def _channel(rd: _Read, arm: str, role: str, topic: str) -> ChannelData:
    """The channel of a role, checked: present, of a type the role takes, with messages."""
    src = rd.src
    ch = rd.scan.channels.get(topic)
    if ch is None:
        present = ", ".join(sorted(rd.scan.channels)) or "none"
        raise DataFormatError(
            f"{src}: topic {topic} ({arm}.{role}) is not in the file; topics present: {present}"
        )
    if ch.schema not in ROLE_TYPES[role]:
        raise DataFormatError(
            f"{src}: topic {topic} ({arm}.{role}) has type {ch.schema or 'unknown (no schema)'}; "
            f"expected {' or '.join(ROLE_TYPES[role])}"
        )
    if ch.count == 0 or not ch.fields:
        raise DataFormatError(f"{src}: topic {topic} ({arm}.{role}) has no messages")
    return ch


def _tf_pose(rd: _Read, arm: str, ch: ChannelData) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The transforms of a ``/tf``-like channel to the arm's child frame (``[frames]``)."""
    f = ch.fields
    spec = rd.frames.get(arm)
    if spec is None or "child" not in spec:
        raise DataFormatError(
            f"{rd.src}: {arm}.pose is on {ch.topic} ({ch.schema}); name the sensor's child "
            f'frame in the mapping: [frames] {arm} = "<child_frame_id>"'
        )
    sel = f["child"] == str(spec["child"]).encode()
    if "parent" in spec:
        sel &= f["parent"] == str(spec["parent"]).encode()
    if not np.any(sel):
        kids = sorted({printable(c.decode("utf-8", "replace")) for c in f["child"].tolist()})
        raise DataFormatError(
            f"{rd.src}: topic {ch.topic} has no transform to child frame {spec['child']!r} for "
            f"{arm}; child frames present: {', '.join(kids[:20]) or 'none'}"
        )
    log_sel = f["log_time"][sel] if "log_time" in f else ch.log_time[sel]
    stamp = rd.times(ch, f["stamp"][sel], log_sel)
    return stamp, {"position": f["position"][sel], "orientation": f["orientation"][sel]}


def _role_data(rd: _Read, arm: str, role: str, topic: str) -> TimedRole:
    ch = _channel(rd, arm, role, topic)
    if ch.schema in ("tf2_msgs/TFMessage", "geometry_msgs/TransformStamped"):
        stamp, vals = _tf_pose(rd, arm, ch)
    else:
        stamp = rd.times(ch, ch.fields.get("stamp"), ch.log_time)
        vals = {k: v for k, v in ch.fields.items() if k not in ("stamp", "frame_id")}
    meta = {"name": f"{arm}.{role}", "topic": topic, "type": ch.schema}
    if "frame_id" in ch.fields:
        ids = ch.fields["frame_id"]
        if ids.size and np.all(ids == ids[0]):  # one frame (the usual case), without a sort
            ids = ids[:1]
        meta["frame_ids"] = sorted({printable(f.decode("utf-8", "replace"))
                                    for f in np.unique(ids).tolist()})
    stamp, vals = clean_stream(rd.src, topic, np.asarray(stamp, dtype=np.int64), vals,
                               rd.warnings, rd.drop_nan)
    return TimedRole(stamp=stamp, values=vals, meta=meta)


def _tree_pose(rd: _Read, links: dict, fixed: str, arm: str, wrench: TimedRole) -> TimedRole:
    """The pose of the arm's sensor frame in ``fixed``, composed along the tf tree at the
    wrench stamps (see :mod:`loadid_cli.io.tf_tree`)."""
    spec = rd.frames[arm]
    if "child" not in spec:
        raise DataFormatError(f"{rd.src}: {arm}.pose is composed from the tf tree; name the "
                              f'sensor frame: [frames] {arm} = "<frame>"')
    chain = tf_chain(rd.src, links, fixed, str(spec["child"]))
    stamp, position, orientation = compose_chain(rd.src, chain, wrench.stamp, None,
                                                 rd.warnings)
    stamp, vals = clean_stream(rd.src, f"tf chain {fixed} -> {spec['child']}", stamp,
                               {"position": position, "orientation": orientation},
                               rd.warnings, rd.drop_nan)
    topics = sorted({t for t in TF_TOPICS if t in rd.scan.channels})
    return TimedRole(stamp=stamp, values=vals, meta={
        "name": f"{arm}.pose", "topic": " + ".join(topics), "type": "tf2_msgs/TFMessage",
        "tf_chain": [k.name for k in chain]})


def _wrench_in_sensor_frame(rd: _Read, links: dict, arm: str, wrench: TimedRole
                            ) -> TimedRole:
    """The wrench moved from its ``header.frame_id`` to the mapped sensor frame, when they
    differ and a chain of static links joins them (see :func:`static_wrench_transform`)."""
    sensor = str(rd.frames[arm]["child"])
    ids = [f for f in wrench.meta.get("frame_ids", []) if f]
    if not ids or ids == [sensor]:
        return wrench
    topic = wrench.meta["topic"]
    if len(ids) > 1:
        raise DataFormatError(f"{rd.src}: topic {topic} changes header.frame_id "
                              f"({', '.join(ids[:5])}); expected one sensor frame")
    p, r = static_wrench_transform(rd.src, links, ids[0], sensor, topic)
    force = rotate(r, wrench.values["force"])
    torque = rotate(r, wrench.values["torque"]) + np.cross(p, force)
    rd.warnings.append(f"{rd.src}: the wrench of {topic} is in frame {ids[0]!r}; moved to the "
                       f"sensor frame {sensor!r} by the static tf links between them")
    return TimedRole(stamp=wrench.stamp, values={**wrench.values, "force": force,
                                                 "torque": torque}, meta=wrench.meta)


def _urdf_motion(rd: _Read, urdf: UrdfConfig, fixed: str | None, arm: str, wrench: TimedRole
                 ) -> tuple[TimedRole, TimedRole]:
    """Pose and twist of the arm's sensor frame by forward kinematics of the joint states,
    at the wrench stamps (see :mod:`loadid_cli.io.urdf`)."""
    spec = rd.frames[arm]
    if "child" not in spec:
        raise DataFormatError(f"{rd.src}: {arm}'s pose comes from the URDF; name the sensor "
                              f'link: [frames] {arm} = "<link>"')
    kin = rd.cache.get("urdf") or rd.cache.setdefault("urdf", UrdfKinematics(urdf.file))
    joints = rd.cache.get("joints") or rd.cache.setdefault(
        "joints", joint_series(rd.src, rd.scan, urdf.topic))
    stamp, v = kin.sensor_motion(rd.src, joints, str(spec["child"]), fixed, wrench.stamp,
                                 rd.mapping.derivative, rd.warnings)
    what = f"joint states {urdf.topic} with {urdf.file.name}"
    stamp, v = clean_stream(rd.src, what, stamp, v, rd.warnings, rd.drop_nan)
    meta = {"topic": urdf.topic, "type": "sensor_msgs/JointState", "urdf": str(urdf.file)}
    pose = TimedRole(stamp=stamp, values={k: v[k] for k in ("position", "orientation")},
                     meta={"name": f"{arm}.pose", **meta})
    twist = TimedRole(stamp=stamp, values={k: v[k] for k in ("linear", "angular")},
                      meta={"name": f"{arm}.twist", **meta})
    return pose, twist
