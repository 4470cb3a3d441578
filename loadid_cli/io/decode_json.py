"""Decoding of JSON-encoded ROS messages (the ``json`` message encoding of MCAP)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from ..errors import DataFormatError

__all__ = ["decode_json", "decode_dicts"]


def _json_stamp(msg: dict) -> int:
    st = msg.get("header", {}).get("stamp", {})
    sec = st.get("sec", st.get("secs", 0))
    nsec = st.get("nanosec", st.get("nsec", st.get("nsecs", 0)))
    return int(sec) * 1_000_000_000 + int(nsec)


def _vec(d: dict, keys: str = "xyz") -> list[float]:
    return [float(d[k]) for k in keys]


def _json_one(kind: str, m: dict) -> dict[str, Any]:
    if kind == "geometry_msgs/WrenchStamped":
        w = m["wrench"]
        return {"stamp": _json_stamp(m), "frame_id": str(m.get("header", {}).get("frame_id", "")),
                "force": _vec(w["force"]), "torque": _vec(w["torque"])}
    if kind == "geometry_msgs/PoseStamped":
        p = m["pose"]
        return {"stamp": _json_stamp(m), "position": _vec(p["position"]),
                "orientation": _vec(p["orientation"], "xyzw")}
    if kind in ("geometry_msgs/TwistStamped", "geometry_msgs/AccelStamped"):
        v = m["twist" if kind.endswith("TwistStamped") else "accel"]
        return {"stamp": _json_stamp(m), "linear": _vec(v["linear"]),
                "angular": _vec(v["angular"])}
    if kind == "sensor_msgs/Imu":
        return {"stamp": _json_stamp(m), "orientation": _vec(m["orientation"], "xyzw"),
                "angular_velocity": _vec(m["angular_velocity"]),
                "linear_acceleration": _vec(m["linear_acceleration"])}
    if kind == "std_msgs/Float64":
        return {"data": float(m["data"])}
    raise KeyError(f"type {kind} is not decoded by loadid")


def _tf_one(m: dict) -> dict[str, Any]:
    tr = m["transform"]
    return {"stamp": _json_stamp(m), "parent": m.get("header", {}).get("frame_id", ""),
            "child": m["child_frame_id"], "position": _vec(tr["translation"]),
            "orientation": _vec(tr["rotation"], "xyzw")}


def decode_json(kind: str, payloads: list[bytes]) -> dict[str, np.ndarray]:
    """Decode JSON messages of one type into the arrays that :func:`decode_cdr` gives.

    Parameters
    ----------
    kind : str
        Normalised type name (see :func:`loadid_cli.io.messages.normalise_type`).
    payloads : list of bytes
        One JSON document per message.

    Raises
    ------
    DataFormatError
        A payload that is not JSON or lacks a field of the type.
    """
    try:
        return _decode_json(kind, payloads)
    except (ValueError, KeyError, TypeError, AttributeError, OverflowError) as err:
        raise DataFormatError(f"not a JSON {kind} message ({type(err).__name__}: {err})") \
            from err


def decode_dicts(kind: str, messages: list[dict]) -> dict[str, np.ndarray]:
    """Like :func:`decode_json`, for messages already parsed into nested dicts.

    Raises
    ------
    DataFormatError
        A message lacks a field of the type.
    """
    try:
        return _decode_json(kind, messages)
    except (ValueError, KeyError, TypeError, AttributeError, OverflowError) as err:
        raise DataFormatError(f"not a {kind} message ({type(err).__name__}: {err})") from err


def _decode_json(kind: str, payloads: list[bytes] | list[dict]) -> dict[str, np.ndarray]:
    rows: list[dict[str, Any]] = []
    message: list[int] = []
    for i, p in enumerate(payloads):
        m = p if isinstance(p, dict) else json.loads(p)
        if kind == "tf2_msgs/TFMessage":
            for tf in m["transforms"]:
                rows.append(_tf_one(tf))
                message.append(i)
        elif kind == "geometry_msgs/TransformStamped":
            rows.append(_tf_one(m))
        elif kind == "sensor_msgs/JointState":
            vel = m.get("velocity")
            vel = [] if vel is None else list(vel)
            for j, name in enumerate(m["name"]):
                rows.append({"stamp": _json_stamp(m), "joint": str(name),
                             "position": float(m["position"][j]),
                             "velocity": float(vel[j]) if vel else float("nan")})
                message.append(i)
        else:
            rows.append(_json_one(kind, m))
    keys = {"tf2_msgs/TFMessage": ["stamp", "parent", "child", "position", "orientation"],
            "sensor_msgs/JointState": ["stamp", "joint", "position", "velocity"],
            "geometry_msgs/TransformStamped": ["stamp", "parent", "child", "position",
                                               "orientation"]}.get(kind)
    if keys is None:
        first = payloads[0] if payloads else None
        keys = list(_json_one(kind, first if isinstance(first, dict) else json.loads(first))
                    ) if payloads else []
    out: dict[str, np.ndarray] = {}
    for k in keys:
        vals = [r[k] for r in rows]
        if k == "stamp":
            out[k] = np.asarray(vals, dtype=np.int64)
        elif k in ("parent", "child", "frame_id", "joint"):
            out[k] = np.asarray([v.encode() for v in vals], dtype="S") if vals else np.zeros(
                0, "S1")
        else:
            out[k] = np.asarray(vals, dtype=float)
    if kind in ("tf2_msgs/TFMessage", "sensor_msgs/JointState"):
        out["message"] = np.asarray(message, dtype=np.int64)
    return out

