"""Helpers of the ingestion tests: recordings, and MCAP files written by independent writers.

The MCAP files are written by the ``rosbags`` package (rosbag2 writer, MCAP storage) or by the
``mcap`` package's writer, and the CDR payloads by rosbags' serializer (or, where asked,
mcap-ros2-support's), never by loadid's own writer, so that the reader is tested against the
ecosystem's bytes.
"""

from __future__ import annotations

import struct
from functools import cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from loadid_cli.models import regressor
from loadid_cli.types import Recording, SensorStream

THETA = np.array([2.0, 0.02, -0.01, 0.15, 0.03, 0.001, -0.002, 0.04, 0.0015, 0.02])


def two_axis_motion(t: np.ndarray, phase: float = 0.0):
    """Orientation, ω and ω̇ (world axes) of R(t) = R_x(θ1) R_y(θ2), two sinusoids.

    ω = u1 θ1' + R_x(θ1) u2 θ2' and ω̇ = u1 θ1'' + R_x(θ1) u2 θ2'' + (u1 θ1') × (R_x(θ1) u2 θ2').
    """
    th1 = 0.6 * np.sin(1.3 * t + phase)
    d1 = 0.6 * 1.3 * np.cos(1.3 * t + phase)
    dd1 = -0.6 * 1.3**2 * np.sin(1.3 * t + phase)
    th2 = 0.4 * np.sin(2.1 * t + 0.5)
    d2 = 0.4 * 2.1 * np.cos(2.1 * t + 0.5)
    dd2 = -0.4 * 2.1**2 * np.sin(2.1 * t + 0.5)
    rx = Rotation.from_rotvec(np.outer(th1, [1.0, 0.0, 0.0]))
    rot = rx * Rotation.from_rotvec(np.outer(th2, [0.0, 1.0, 0.0]))
    u1 = np.array([1.0, 0.0, 0.0])
    u2w = rx.apply([0.0, 1.0, 0.0])
    w = np.outer(d1, u1) + u2w * d2[:, None]
    dw = np.outer(dd1, u1) + u2w * dd2[:, None] + np.cross(np.outer(d1, u1), u2w * d2[:, None])
    return rot, w, dw


def make_recording(rng: np.random.Generator, n_arms: int = 1, n: int = 3000, rate: float = 1000.0,
                   accel: bool = True, noise: float = 0.05, t0: float = 0.0) -> Recording:
    """A rotating load held by ``n_arms`` sensors at fixed offsets, with wrench noise."""
    t = t0 + np.arange(n) / rate
    rot, w, dw = two_axis_motion(t - t0)
    sensors = []
    g = np.array([0.0, 0.0, -9.81])
    for k in range(n_arms):
        offset_rot = Rotation.from_rotvec([0.0, 0.0, 0.7 * k])
        r_k = rot * offset_rot
        p_k = rot.apply([0.0, 0.2 * k, 0.0])
        v_k = np.cross(w, p_k)
        a_k = np.cross(dw, p_k) + np.cross(w, np.cross(w, p_k))
        inv = r_k.inv()
        phi = regressor(inv.apply(a_k), inv.apply(w), inv.apply(dw),
                        inv.apply(np.tile(g, (n, 1))))
        y = phi @ (THETA / n_arms) + noise * rng.standard_normal((n, 6))
        sensors.append(SensorStream(
            name=f"arm{k + 1}", force=y[:, :3], torque=y[:, 3:], position=p_k, rotation=r_k,
            linear_velocity=v_k, angular_velocity=w,
            linear_acceleration=a_k if accel else None,
            angular_acceleration=dw if accel else None,
        ))
    return Recording(t=t, sensors=tuple(sensors), reference="arm1")


def json_numbers(d, out=None) -> list[float]:
    """Every number of a JSON object in key order (names, paths, hashes and warnings left out),
    to compare two estimates of the same log read through different containers."""
    out = [] if out is None else out
    if isinstance(d, dict):
        for k in sorted(d):
            if k not in ("source", "file", "warnings", "sha256", "path"):
                json_numbers(d[k], out)
    elif isinstance(d, list):
        for v in d:
            json_numbers(v, out)
    elif isinstance(d, float | int) and not isinstance(d, bool):
        out.append(float(d))
    return out


def mcap_records(data: bytes, start: int = 8, end: int | None = None):
    """(opcode, start, end) of the records in ``data[start:end]``, parsed by hand (MCAP spec).

    Stops after a footer (opcode 2) or where a record would run past ``end``.
    """
    end = len(data) if end is None else end
    pos, out = start, []
    while pos + 9 <= end:
        op, n = struct.unpack_from("<BQ", data, pos)
        out.append((op, pos, pos + 9 + n))
        if op == 2:
            break
        pos += 9 + n
    return out


@cache
def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def rosbag_write(folder: Path, messages: list[tuple[str, str, int, object]],
                 storage: str = "mcap") -> Path:
    """Write ``(topic, msgtype, log_time_ns, message)`` as a rosbag2 bag with rosbags.

    ``storage`` ``"mcap"`` returns the bag's .mcap file, ``"sqlite3"`` the bag folder.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    ts = _typestore()
    w = Writer(folder, version=8, storage_plugin=plugin)
    conns = {}
    with w:
        for topic, typ, log, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            w.write(conns[topic], log, ts.serialize_cdr(msg, typ))
    if storage == "sqlite3":
        return folder
    (mcap,) = sorted(folder.glob("*.mcap"))
    return mcap


def ros_messages(recording: Recording, rates: dict[str, int] | None = None,
                 stamp_offset_ns: int = 0, frame_id: str = "world",
                 log_delay_ns: int = 0) -> list[tuple[str, str, int, object]]:
    """rosbags message objects for ``/<arm>/wrench, pose, twist[, accel]`` in time order.

    ``rates`` gives a decimation step per role (every k-th sample).
    """
    ts = _typestore()
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    P = T["geometry_msgs/msg/Point"]
    rates = rates or {}
    out = []
    ns = stamp_offset_ns + np.round(recording.t * 1e9).astype(np.int64)

    def hdr(i: int, fid: str):
        s = int(ns[i])
        return Header(stamp=Time(sec=s // 10**9, nanosec=s % 10**9), frame_id=fid)

    def v3(a):
        return V3(x=float(a[0]), y=float(a[1]), z=float(a[2]))

    for s in recording.sensors:
        q = s.rotation.as_quat()
        for i in range(recording.n_samples):
            log = int(ns[i]) + log_delay_ns
            if i % rates.get("wrench", 1) == 0:
                msg = T["geometry_msgs/msg/WrenchStamped"](
                    header=hdr(i, f"{s.name}_ft"),
                    wrench=T["geometry_msgs/msg/Wrench"](force=v3(s.force[i]),
                                                        torque=v3(s.torque[i])))
                out.append((f"/{s.name}/wrench", "geometry_msgs/msg/WrenchStamped", log, msg))
            if i % rates.get("pose", 1) == 0:
                msg = T["geometry_msgs/msg/PoseStamped"](
                    header=hdr(i, frame_id),
                    pose=T["geometry_msgs/msg/Pose"](
                        position=P(x=float(s.position[i, 0]), y=float(s.position[i, 1]),
                                   z=float(s.position[i, 2])),
                        orientation=Q(x=float(q[i, 0]), y=float(q[i, 1]), z=float(q[i, 2]),
                                      w=float(q[i, 3]))))
                out.append((f"/{s.name}/pose", "geometry_msgs/msg/PoseStamped", log, msg))
            if i % rates.get("twist", 1) == 0:
                msg = T["geometry_msgs/msg/TwistStamped"](
                    header=hdr(i, frame_id),
                    twist=T["geometry_msgs/msg/Twist"](linear=v3(s.linear_velocity[i]),
                                                      angular=v3(s.angular_velocity[i])))
                out.append((f"/{s.name}/twist", "geometry_msgs/msg/TwistStamped", log, msg))
            if s.linear_acceleration is not None and i % rates.get("accel", 1) == 0:
                msg = T["geometry_msgs/msg/AccelStamped"](
                    header=hdr(i, frame_id),
                    accel=T["geometry_msgs/msg/Accel"](linear=v3(s.linear_acceleration[i]),
                                                      angular=v3(s.angular_acceleration[i])))
                out.append((f"/{s.name}/accel", "geometry_msgs/msg/AccelStamped", log, msg))
    out.sort(key=lambda m: m[2])
    return out


def to_dict(msg) -> object:
    """A rosbags message as nested dicts (for mcap-ros2-support's serializer and JSON)."""
    if hasattr(msg, "__dataclass_fields__"):
        return {k: to_dict(getattr(msg, k)) for k in msg.__dataclass_fields__
                if k != "__msgtype__"}
    if isinstance(msg, list | tuple):
        return [to_dict(v) for v in msg]
    if isinstance(msg, np.ndarray):
        return msg.tolist()
    return msg


def mcap_write(path: Path, messages: list[tuple[str, str, int, object]], *,
               compression: str = "zstd", chunked: bool = True, encoding: str = "cdr",
               chunk_size: int = 4096, serializer: str = "rosbags") -> Path:
    """Write messages with the ``mcap`` writer, with a choice of chunking and compression;
    CRCs are written.

    ``encoding="cdr"``: the payloads serialized by rosbags (``serializer="rosbags"``, its
    generated code: a few times faster) or by mcap-ros2-support's dynamic serializer
    (``"mcap_ros2"``); ``"json"``: the messages as JSON objects.
    """
    import json

    from mcap.writer import CompressionType, Writer
    from mcap_ros2._dynamic import serialize_dynamic

    ts = _typestore()
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE}[compression]
    with open(path, "wb") as fh:
        w = Writer(fh, compression=comp, use_chunking=chunked, chunk_size=chunk_size,
                   enable_crcs=True, enable_data_crcs=True)
        w.start(profile="ros2", library="tests")
        schemas, chans, encs = {}, {}, {}
        for topic, typ, log, msg in messages:
            if typ not in schemas:
                text = ts.generate_msgdef(typ, ros_version=2)[0]
                if encoding == "cdr":
                    schemas[typ] = w.register_schema(typ, "ros2msg", text.encode())
                    encs[typ] = serialize_dynamic(typ, text)[typ]
                else:
                    schemas[typ] = w.register_schema(typ, "jsonschema", b"{}")
            if topic not in chans:
                chans[topic] = w.register_channel(topic, encoding, schemas[typ])
            if encoding != "cdr":
                data = json.dumps(to_dict(msg)).encode()
            elif serializer == "rosbags":
                data = bytes(ts.serialize_cdr(msg, typ))
            else:
                data = bytes(encs[typ](to_dict(msg)))
            w.add_message(chans[topic], log_time=log, data=data, publish_time=log)
        w.finish()
    return path
