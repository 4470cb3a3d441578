"""Reader of ROS 2 MCAP logs (``ros2 bag record -s mcap``) into a :class:`Recording`.

The file is read in one pass, as a stream: top-level records are taken from a bounded buffer,
each chunk is decompressed, scanned and dropped, and only the decoded arrays are kept. Messages
of the fixed-layout ROS 2 types that loadid needs are decoded by a vectorised CDR decoder
(:func:`decode_cdr`): the payloads of one channel in one chunk are decoded together with numpy
gathers, which is tested against mcap-ros2-support's generic decoder on the same bytes.
JSON-encoded messages (the ``json`` message encoding of MCAP) with the same fields are read
too.

Roles and topics
----------------
Each sensor (arm) has the roles ``wrench`` (``geometry_msgs/msg/WrenchStamped``), ``pose``
(``PoseStamped``, ``TransformStamped`` or ``tf2_msgs/msg/TFMessage``), ``twist``
(``TwistStamped``), ``accel`` (``AccelStamped``, optional) and ``imu`` (``sensor_msgs/msg/Imu``,
optional). Without a ``[topics]`` table, the arms are the prefixes of the topics
``/<arm>/wrench``, and their roles are at ``/<arm>/pose``, ``/<arm>/twist``, ``/<arm>/accel``
and ``/<arm>/imu``. ``wrench`` and ``pose`` are required; a missing twist is differentiated
from the pose (with a warning). A ``[topics]`` table maps ``<arm>.<role>`` to any topic; then
the arms are those it names. Extra numeric series are read from ``std_msgs/msg/Float64``
topics named ``/extras/<name>``.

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

import json
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import DataFormatError, SyncError
from ..frames import derivative
from ..types import Recording
from .align import Series, align_series
from .common import quaternion_rotation, sensor_stream
from .mapping import Mapping

__all__ = [
    "MAGIC",
    "ROLES",
    "ROLE_TYPES",
    "SUPPORTED_TYPES",
    "ChannelData",
    "McapScan",
    "decode_cdr",
    "normalise_type",
    "scan_mcap",
    "read_mcap",
    "assemble_recording",
    "TimedRole",
    "default_arms",
    "pose_angular_velocity",
]

MAGIC = b"\x89MCAP0\r\n"
ROLES = ("wrench", "pose", "twist", "accel", "imu")

#: Message types each role accepts (normalised names, without ``/msg/``).
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "wrench": ("geometry_msgs/WrenchStamped",),
    "pose": ("geometry_msgs/PoseStamped", "geometry_msgs/TransformStamped", "tf2_msgs/TFMessage"),
    "twist": ("geometry_msgs/TwistStamped",),
    "accel": ("geometry_msgs/AccelStamped",),
    "imu": ("sensor_msgs/Imu",),
}
SUPPORTED_TYPES = (
    "geometry_msgs/WrenchStamped", "geometry_msgs/PoseStamped", "geometry_msgs/TwistStamped",
    "geometry_msgs/AccelStamped", "geometry_msgs/TransformStamped", "tf2_msgs/TFMessage",
    "sensor_msgs/Imu", "std_msgs/Float64",
)
_WALL_CLOCK_NS = 10**15  # 1e6 s: stamps past this are wall-clock time and get shifted
_BLOCK = 8 << 20  # bytes read at a time from the file
_REC = struct.Struct("<BQ")
_U16 = struct.Struct("<H")
_CHUNK_HEAD = struct.Struct("<QQQI")
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_MESSAGE_INDEX, _OP_DATA_END = 7, 15


def normalise_type(name: str) -> str:
    """``geometry_msgs/msg/WrenchStamped`` (or ``geometry_msgs.msg.WrenchStamped``) to
    ``geometry_msgs/WrenchStamped``."""
    parts = [p for p in name.replace(".", "/").replace("::", "/").split("/") if p]
    if len(parts) == 3 and parts[1] == "msg":
        parts = [parts[0], parts[2]]
    return "/".join(parts)


# ------------------------------------------------------------------------------------------
# Vectorised CDR decoding
# ------------------------------------------------------------------------------------------

def _gather(u8: np.ndarray, pos: np.ndarray, n: int) -> np.ndarray:
    """``u8[pos[i] : pos[i] + n]`` for every i, as an (N, n) array (one index per row)."""
    return np.lib.stride_tricks.sliding_window_view(u8, n)[pos]


class _Short(Exception):
    """A payload ends before its layout does."""


class _Cursor:
    """Read positions in many CDR payloads at once (one per message).

    Notes
    -----
    A ROS 2 payload is a 4-byte encapsulation header followed by the CDR body; a primitive of
    size ``n`` starts at a multiple of ``n`` counted from the start of the body (XCDR1, as
    written by every ROS 2 middleware). A string is a ``uint32`` length that counts the
    terminating NUL, then its bytes; so the fields after ``header.frame_id`` sit at offsets
    that differ from message to message, which is why every message has its own cursor.
    """

    def __init__(self, u8: np.ndarray, origin: np.ndarray, end: np.ndarray, pos: np.ndarray,
                 big: bool, rows: np.ndarray | None = None) -> None:
        self.u8, self.origin, self.end, self.pos = u8, origin, end, pos
        self.e = ">" if big else "<"
        # rows: the payloads as an (N, L) matrix when they all have one length; while every
        # cursor sits at the same offset, a field is a column slice of it
        self.rows = rows

    def subset(self, idx: np.ndarray) -> _Cursor:
        return _Cursor(self.u8, self.origin[idx], self.end[idx], self.pos[idx], self.e == ">")

    def align(self, n: int) -> None:
        rel = self.pos - self.origin
        self.pos = self.origin + (rel + (n - 1)) // n * n

    def _take(self, nbytes: int) -> np.ndarray:
        if self.pos.size and np.any(self.pos + nbytes > self.end):
            raise _Short
        if self.rows is not None and self.pos.size:
            rel = self.pos - self.origin
            r = int(rel[0])
            if np.all(rel == r):
                out = np.ascontiguousarray(self.rows[:, 4 + r:4 + r + nbytes])
                self.pos = self.pos + nbytes
                return out
        out = _gather(self.u8, self.pos, nbytes)
        self.pos = self.pos + nbytes
        return out

    def u32(self) -> np.ndarray:
        self.align(4)
        return self._take(4).view(f"{self.e}u4").ravel().astype(np.int64)

    def i32(self) -> np.ndarray:
        self.align(4)
        return self._take(4).view(f"{self.e}i4").ravel().astype(np.int64)

    def f64(self, k: int) -> np.ndarray:
        self.align(8)
        return self._take(8 * k).view(f"{self.e}f8").reshape(-1, k)

    def string(self, keep: bool = False) -> np.ndarray | None:
        n = self.u32()
        if self.pos.size and np.any(self.pos + n > self.end):
            raise _Short
        out = None
        if keep:
            width = int(n.max()) if n.size else 0
            if width:
                idx = self.pos[:, None] + np.arange(width)
                raw = self.u8[np.minimum(idx, self.u8.size - 1)]
                raw[np.arange(width)[None, :] >= (n - 1)[:, None]] = 0  # drop the NUL and beyond
                out = raw.view(f"S{width}").ravel()
            else:
                out = np.zeros(n.size, dtype="S1")
        self.pos = self.pos + n
        return out

    def stamp(self) -> np.ndarray:
        sec = self.i32()
        nsec = self.u32()
        return sec * 1_000_000_000 + nsec


def _decode_group(kind: str, cur: _Cursor) -> dict[str, np.ndarray]:
    stamp = cur.stamp()
    frame = cur.string(keep=kind in ("geometry_msgs/TransformStamped",))
    if kind == "geometry_msgs/WrenchStamped":
        v = cur.f64(6)
        return {"stamp": stamp, "force": v[:, :3], "torque": v[:, 3:]}
    if kind == "geometry_msgs/PoseStamped":
        v = cur.f64(7)
        return {"stamp": stamp, "position": v[:, :3], "orientation": v[:, 3:]}
    if kind in ("geometry_msgs/TwistStamped", "geometry_msgs/AccelStamped"):
        v = cur.f64(6)
        return {"stamp": stamp, "linear": v[:, :3], "angular": v[:, 3:]}
    if kind == "geometry_msgs/TransformStamped":
        child = cur.string(keep=True)
        v = cur.f64(7)
        return {"stamp": stamp, "parent": frame, "child": child, "position": v[:, :3],
                "orientation": v[:, 3:]}
    if kind == "sensor_msgs/Imu":
        v = cur.f64(37)
        return {"stamp": stamp, "orientation": v[:, 0:4], "angular_velocity": v[:, 13:16],
                "linear_acceleration": v[:, 25:28]}
    raise KeyError(kind)  # pragma: no cover - callers check SUPPORTED_TYPES


def _decode_tf(cur: _Cursor) -> dict[str, np.ndarray]:
    """``tf2_msgs/TFMessage``: a sequence of TransformStamped, flattened in message order."""
    count = cur.u32()
    n_max = int(count.max()) if count.size else 0
    keys, parts = [], []
    for k in range(n_max):
        idx = np.flatnonzero(count > k)
        sub = cur.subset(idx)
        sub.align(4)
        parts.append(_decode_group("geometry_msgs/TransformStamped", sub))
        keys.append(idx * n_max + k)
        cur.pos[idx] = sub.pos
    out: dict[str, np.ndarray] = {
        "stamp": np.zeros(0, np.int64), "parent": np.zeros(0, "S1"), "child": np.zeros(0, "S1"),
        "position": np.zeros((0, 3)), "orientation": np.zeros((0, 4)),
    }
    if parts:
        order = np.argsort(np.concatenate(keys), kind="stable")  # message, then element order
        for key in out:
            vals = [p[key] for p in parts]
            if key in ("parent", "child"):
                width = max(v.dtype.itemsize for v in vals)
                vals = [v.astype(f"S{width}") for v in vals]
            out[key] = np.concatenate(vals)[order]
    out["message"] = np.repeat(np.arange(count.size), count)
    return out


def decode_cdr(type_name: str, u8: np.ndarray, offset: np.ndarray,
               length: np.ndarray) -> dict[str, np.ndarray]:
    """Decode many CDR payloads of one fixed-layout ROS 2 message type at once.

    Parameters
    ----------
    type_name : str
        One of :data:`SUPPORTED_TYPES` (``/msg/`` may be present).
    u8 : ndarray of uint8
        A buffer holding the payloads.
    offset, length : ndarray of int
        Start and length of each payload in ``u8`` (the 4-byte encapsulation header included).

    Returns
    -------
    dict of str to ndarray
        ``stamp`` (int64 ns from the header), and per type ``force``/``torque``,
        ``position``/``orientation`` (quaternion x, y, z, w), ``linear``/``angular``,
        ``angular_velocity``/``linear_acceleration``, ``child``/``parent`` frame names (bytes)
        and, for TFMessage, ``message`` (the index of the message of each transform).
        ``std_msgs/Float64`` gives ``data``.

    Raises
    ------
    ValueError
        A payload is shorter than its layout, or its encapsulation is not plain CDR.
    """
    kind = normalise_type(type_name)
    offset = np.asarray(offset, dtype=np.int64)
    length = np.asarray(length, dtype=np.int64)
    if offset.size and np.any(length < 4):
        raise ValueError("payload shorter than the CDR encapsulation header")
    flag = u8[offset + 1] if offset.size else np.zeros(0, np.uint8)
    if offset.size and (np.any(u8[offset] != 0) or np.any(flag > 1)):
        raise ValueError("encapsulation is not plain CDR (expected CDR_LE or CDR_BE)")
    results = []
    for big in (False, True):
        idx = np.flatnonzero(flag == (0 if big else 1))
        if idx.size == 0 and (big or offset.size):
            continue
        rows = None
        if idx.size and kind != "tf2_msgs/TFMessage" and np.all(length[idx] == length[idx[0]]):
            rows = _gather(u8, offset[idx], int(length[idx[0]]))
        cur = _Cursor(u8, offset[idx] + 4, offset[idx] + length[idx], offset[idx] + 4, big,
                      rows)
        try:
            if kind == "tf2_msgs/TFMessage":
                res = _decode_tf(cur)
                res["message"] = idx[res["message"]]
            elif kind == "std_msgs/Float64":
                res = {"data": cur.f64(1)[:, 0]}
            else:
                res = _decode_group(kind, cur)
        except _Short as err:
            raise ValueError(f"payload too short for {type_name}") from err
        results.append((idx, res))
    if len(results) == 1:
        return results[0][1]
    # mixed endianness (never seen in practice): merge back into message order
    idx = np.concatenate([r[0] if "message" not in r[1] else r[1]["message"] for r in results])
    order = np.argsort(idx, kind="stable")
    merged = {}
    for key in results[0][1]:
        vals = [r[1][key] for r in results]
        if vals[0].dtype.kind == "S":
            width = max(v.dtype.itemsize for v in vals)
            vals = [v.astype(f"S{width}") for v in vals]
        merged[key] = np.concatenate(vals)[order]
    return merged


# ------------------------------------------------------------------------------------------
# JSON-encoded messages
# ------------------------------------------------------------------------------------------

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
        return {"stamp": _json_stamp(m), "force": _vec(w["force"]), "torque": _vec(w["torque"])}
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
    raise KeyError(kind)


def _tf_one(m: dict) -> dict[str, Any]:
    tr = m["transform"]
    return {"stamp": _json_stamp(m), "parent": m.get("header", {}).get("frame_id", ""),
            "child": m["child_frame_id"], "position": _vec(tr["translation"]),
            "orientation": _vec(tr["rotation"], "xyzw")}


def _decode_json(kind: str, payloads: list[bytes]) -> dict[str, np.ndarray]:
    rows: list[dict[str, Any]] = []
    message: list[int] = []
    for i, p in enumerate(payloads):
        m = json.loads(p)
        if kind == "tf2_msgs/TFMessage":
            for tf in m["transforms"]:
                rows.append(_tf_one(tf))
                message.append(i)
        elif kind == "geometry_msgs/TransformStamped":
            rows.append(_tf_one(m))
        else:
            rows.append(_json_one(kind, m))
    keys = {"tf2_msgs/TFMessage": ["stamp", "parent", "child", "position", "orientation"],
            "geometry_msgs/TransformStamped": ["stamp", "parent", "child", "position",
                                               "orientation"]}.get(kind)
    if keys is None:
        keys = list(_json_one(kind, json.loads(payloads[0])).keys()) if payloads else []
    out: dict[str, np.ndarray] = {}
    for k in keys:
        vals = [r[k] for r in rows]
        if k == "stamp":
            out[k] = np.asarray(vals, dtype=np.int64)
        elif k in ("parent", "child"):
            out[k] = np.asarray([v.encode() for v in vals], dtype="S") if vals else np.zeros(
                0, "S1")
        else:
            out[k] = np.asarray(vals, dtype=float)
    if kind == "tf2_msgs/TFMessage":
        out["message"] = np.asarray(message, dtype=np.int64)
    return out


# ------------------------------------------------------------------------------------------
# The streaming scan
# ------------------------------------------------------------------------------------------

@dataclass
class ChannelData:
    """What one channel of the file gave.

    Attributes
    ----------
    id, topic, schema, encoding
        From the Channel and Schema records; ``schema`` is the normalised type name.
    count : int
        Messages seen.
    log_time : ndarray of int64
        MCAP log time of each message (ns).
    fields : dict of str to ndarray
        Decoded arrays (see :func:`decode_cdr`), empty when the channel was not decoded.
    """

    id: int
    topic: str
    schema: str
    encoding: str
    count: int = 0
    log_time: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    _parts: list = field(default_factory=list, repr=False)
    _times: list = field(default_factory=list, repr=False)


@dataclass
class McapScan:
    """The result of :func:`scan_mcap`: channels by topic, the damage found, and counts."""

    path: str
    channels: dict[str, ChannelData]
    messages: int
    warnings: list[str]
    truncated_at: int | None = None
    crc_errors: int = 0


class _Scanner:
    def __init__(self, path: Path, decode: Callable[[str, str], bool]) -> None:
        self.path = path
        self.src = str(path)
        self.decode_wanted = decode
        self.schemas: dict[int, tuple[str, str]] = {}
        self.channels: dict[int, ChannelData] = {}
        self.messages = 0
        self.warnings: list[str] = []
        self.crc_errors = 0
        self.truncated_at: int | None = None
        self.footer = False
        self._pending: tuple[bytes, int] | None = None
        self._pending_index: list[bytes] = []
        self.crc = 0
        self._crc_from = 0
        self.base = 0
        self.buf = b""

    # -- records other than messages ----------------------------------------------------------
    def _schema(self, buf: bytes, p: int) -> None:
        sid = _U16.unpack_from(buf, p)[0]
        p += 2
        n = struct.unpack_from("<I", buf, p)[0]
        name = bytes(buf[p + 4:p + 4 + n]).decode("utf-8", "replace")
        p += 4 + n
        n = struct.unpack_from("<I", buf, p)[0]
        enc = bytes(buf[p + 4:p + 4 + n]).decode("utf-8", "replace")
        self.schemas[sid] = (normalise_type(name), enc)

    def _channel(self, buf: bytes, p: int) -> None:
        cid, sid = struct.unpack_from("<HH", buf, p)
        p += 4
        n = struct.unpack_from("<I", buf, p)[0]
        topic = bytes(buf[p + 4:p + 4 + n]).decode("utf-8", "replace")
        p += 4 + n
        n = struct.unpack_from("<I", buf, p)[0]
        enc = bytes(buf[p + 4:p + 4 + n]).decode("utf-8", "replace")
        if cid not in self.channels:
            schema = self.schemas.get(sid, ("", ""))[0] if sid else ""
            self.channels[cid] = ChannelData(id=cid, topic=topic, schema=schema, encoding=enc)

    def _other(self, op: int, buf: bytes, body: int, length: int, rec: int,
               in_chunk: bool) -> bool:
        """Handle a non-message record; True stops the scan (footer)."""
        if not in_chunk:
            if op == _OP_MESSAGE_INDEX and self._pending is not None:
                self._pending_index.append(bytes(buf[body:body + length]))
                return False
            if self._pending is not None:
                self._flush_chunk()
        if op == _OP_SCHEMA:
            self._schema(buf, body)
        elif op == _OP_CHANNEL:
            self._channel(buf, body)
        elif op == _OP_CHUNK and not in_chunk:
            raw = self._chunk_data(buf, body, length, rec, partial=False)
            if raw is not None:
                # its message indexes follow; wait for them
                self._pending, self._pending_index = (raw, self.base + rec), []
        elif op == _OP_DATA_END and not in_chunk:
            self.crc = zlib.crc32(memoryview(buf)[self._crc_from:rec], self.crc)
            self._crc_from = rec
            stored = struct.unpack_from("<I", buf, body)[0] if length >= 4 else 0
            if stored and stored != self.crc:
                self.crc_errors += 1
                self.warnings.append(
                    f"{self.src}: data section CRC mismatch (stored {stored:#010x}, computed "
                    f"{self.crc:#010x}); some bytes before offset {self.base + rec} are damaged"
                )
        elif op == _OP_FOOTER and not in_chunk:
            self.footer = True
            return True
        return False

    # -- chunks ---------------------------------------------------------------------------------
    def _chunk_data(self, buf: bytes, body: int, length: int, rec: int,
                    partial: bool) -> bytes | None:
        """The decompressed records of one chunk, or None (with a warning) if damaged."""
        try:
            _, _, usize, ucrc = _CHUNK_HEAD.unpack_from(buf, body)
            p = body + _CHUNK_HEAD.size
            n = struct.unpack_from("<I", buf, p)[0]
            compression = bytes(buf[p + 4:p + 4 + n]).decode()
            p += 4 + n
            rlen = struct.unpack_from("<Q", buf, p)[0]
            p += 8
        except (struct.error, UnicodeDecodeError):
            return None
        data = memoryview(buf)[p:min(p + rlen, len(buf))]
        where = self.base + rec
        try:
            raw = _decompress(compression, data, usize, partial)
        except DataFormatError:
            raise
        except Exception as err:  # a damaged compressed stream
            self.warnings.append(
                f"{self.src}: chunk at byte {where} cannot be decompressed ({err}); its "
                "messages were skipped"
            )
            self.crc_errors += 1
            return None
        if not partial and ucrc and zlib.crc32(raw) != ucrc:
            self.crc_errors += 1
            self.warnings.append(
                f"{self.src}: CRC error in the chunk at byte {where} (stored {ucrc:#010x}, "
                f"computed {zlib.crc32(raw):#010x}); its messages were skipped"
            )
            return None
        return raw

    def _chunk(self, buf: bytes, body: int, length: int, rec: int, partial: bool = False) -> int:
        """Decompress and scan one chunk now; returns the messages it gave."""
        raw = self._chunk_data(buf, body, length, rec, partial)
        if raw is None:
            return 0
        before = self.messages
        end = self._scan(raw, 0, len(raw), in_chunk=True)
        if end < len(raw) and not partial:
            self._damaged_chunk(self.base + rec, end)
        return self.messages - before

    def _damaged_chunk(self, where: int, at: int) -> None:
        self.warnings.append(
            f"{self.src}: the chunk at byte {where} has a damaged record at its byte {at}; "
            "the rest of the chunk was skipped"
        )

    def _flush_chunk(self) -> None:
        """Decode the pending chunk, locating its messages with its message indexes.

        Notes
        -----
        A Message Index lists the offset of every message of one channel in the chunk, so
        the records are found with numpy instead of walking them one by one. The index is
        trusted only where the bytes agree: each offset must hold a message record of that
        channel, the records must not overlap, and the bytes between them are walked as
        usual (which also finds any message that the index left out).
        """
        raw, where = self._pending
        index, self._pending, self._pending_index = self._pending_index, None, []
        offs, chans = [], []
        for rec in index:
            if len(rec) < 6:
                continue
            ch = _U16.unpack_from(rec, 0)[0]
            n = struct.unpack_from("<I", rec, 2)[0]
            pairs = np.frombuffer(rec, dtype="<u8", count=min(n, len(rec) - 6) // 8, offset=6)
            o = pairs[1::2].astype(np.int64)
            offs.append(o)
            chans.append(np.full(o.size, ch, dtype=np.int64))
        size = len(raw)
        if offs:
            off = np.concatenate(offs)
            chan = np.concatenate(chans)
            order = np.argsort(off, kind="stable")
            off, chan = off[order], chan[order]
            u8 = np.frombuffer(raw, dtype=np.uint8)
            ok = off.size > 0 and off[0] >= 0 and off[-1] + 31 <= size
            if ok:
                length = _gather(u8, off + 1, 8).view("<u8").ravel()
                ends = off + 9 + length.astype(np.int64)
                cid = _gather(u8, off + 9, 2).view("<u2").ravel()
                ok = bool(np.all(u8[off] == _OP_MESSAGE) and np.all(cid == chan)
                          and np.all(length >= 22) and ends[-1] <= size
                          and np.all(ends[:-1] <= off[1:]))
            if ok:
                # walk what lies between the indexed messages (schemas, channels, ...)
                starts = np.concatenate([[0], ends])
                stops = np.concatenate([off, [size]])
                for a, b in zip(starts[starts < stops].tolist(), stops[starts < stops].tolist(),
                                strict=True):
                    if self._scan(raw, a, b, in_chunk=True) != b:
                        self._damaged_chunk(where, a)
                        return
                positions = {}
                for ch in np.unique(chan).tolist():
                    positions[ch] = off[chan == ch]
                self._decode(raw, positions)
                return
        end = self._scan(raw, 0, size, in_chunk=True)
        if end < size:
            self._damaged_chunk(where, end)

    # -- the hot loop -------------------------------------------------------------------------
    def _scan(self, buf: bytes, pos: int, end: int, in_chunk: bool) -> int:
        """Scan records in ``buf[pos:end]``; decode the messages found; return where it stopped.

        It stops at the first record that does not fit (more bytes are needed) or after the
        footer.
        """
        positions: dict[int, list[int]] = {}
        unpack, u16 = _REC.unpack_from, _U16.unpack_from
        other = self._other
        while pos + 9 <= end:
            op, length = unpack(buf, pos)
            nxt = pos + 9 + length
            if nxt > end:
                break
            if op == _OP_MESSAGE:
                if length < 22:
                    break
                ch = u16(buf, pos + 9)[0]
                lst = positions.get(ch)
                if lst is None:
                    lst = positions[ch] = []
                lst.append(pos)
            elif other(op, buf, pos + 9, length, pos, in_chunk):
                pos = nxt
                break
            pos = nxt
        if positions:
            self._decode(buf, positions)
        return pos

    def _decode(self, buf: bytes, positions: dict[int, Any]) -> None:
        u8 = np.frombuffer(buf, dtype=np.uint8)
        for ch, lst in positions.items():
            rec = np.asarray(lst, dtype=np.int64)
            info = self.channels.get(ch)
            if info is None:
                info = self.channels[ch] = ChannelData(id=ch, topic=f"<channel {ch}>",
                                                       schema="", encoding="")
            length = _gather(u8, rec + 1, 8).view("<u8").ravel().astype(np.int64)
            body = rec + 9
            info._times.append(_gather(u8, body + 6, 8).view("<u8").ravel().astype(np.int64))
            info.count += rec.size
            self.messages += rec.size
            if not self.decode_wanted(info.topic, info.schema):
                continue
            data_off, data_len = body + 22, length - 22
            try:
                if info.encoding == "json":
                    payloads = [bytes(buf[o:o + n]) for o, n in zip(data_off.tolist(),
                                                                   data_len.tolist(),
                                                                   strict=True)]
                    part = _decode_json(info.schema, payloads)
                elif info.encoding == "cdr":
                    part = decode_cdr(info.schema, u8, data_off, data_len)
                else:
                    raise DataFormatError(
                        f"{self.src}: topic {info.topic} has message encoding "
                        f"{info.encoding!r}; expected cdr or json"
                    )
            except (ValueError, KeyError, TypeError) as err:
                raise DataFormatError(
                    f"{self.src}: topic {info.topic}: messages cannot be decoded as "
                    f"{info.schema} ({err})"
                ) from err
            if "message" in part:  # TFMessage: the log time of each transform's message
                part["log_time"] = info._times[-1][part.pop("message")]
            info._parts.append(part)

    # -- the file -------------------------------------------------------------------------------
    def run(self) -> None:
        with open(self.path, "rb") as fh:
            head = fh.read(len(MAGIC))
            if head != MAGIC:
                raise DataFormatError(f"{self.src}: not an MCAP file (no MCAP magic bytes)")
            self.buf = head + fh.read(_BLOCK)
            pos, self.base = len(MAGIC), 0
            while True:
                pos = self._scan(self.buf, pos, len(self.buf), in_chunk=False)
                if self.footer:
                    break
                rem = len(self.buf) - pos
                need = _BLOCK
                if rem >= 9:
                    need = max(need, 9 + _REC.unpack_from(self.buf, pos)[1] - rem)
                more = fh.read(need)
                if not more:
                    if self._pending is not None:
                        self._flush_chunk()
                    self._end_of_file(pos)
                    break
                self.crc = zlib.crc32(memoryview(self.buf)[self._crc_from:pos], self.crc)
                self.base += pos
                self.buf = self.buf[pos:] + more
                pos, self._crc_from = 0, 0
        self.buf = b""

    def _end_of_file(self, pos: int) -> None:
        """The file ended before the footer: recover what a partial chunk holds, and say so."""
        where = self.base + pos
        rem = len(self.buf) - pos
        note = ""
        if rem >= 9:
            op, _ = _REC.unpack_from(self.buf, pos)
            if op == _OP_CHUNK:
                got = self._chunk(self.buf, pos + 9, rem - 9, pos, partial=True)
                note = f" inside a chunk ({got} of its messages recovered)"
        self.truncated_at = where
        self.warnings.append(
            f"{self.src}: file is truncated or damaged at byte {where}{note}; recovered "
            f"{self.messages} complete messages before the damage (the file has no footer, "
            "so no summary was used)"
        )


def _decompress(compression: str, data: memoryview, usize: int, partial: bool) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard

        if partial:
            return zstandard.ZstdDecompressor().decompressobj().decompress(bytes(data))
        return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=usize)
    if compression == "lz4":
        import lz4.frame

        if partial:
            dec = lz4.frame.LZ4FrameDecompressor()
            return dec.decompress(bytes(data))
        return lz4.frame.decompress(bytes(data))
    raise DataFormatError(f"chunk compression {compression!r} is not supported (expected "
                          "none, zstd or lz4)")


def scan_mcap(path: str | Path, decode: Callable[[str, str], bool] | None = None) -> McapScan:
    """Read every message of an MCAP file once, decoding the channels that ``decode`` picks.

    Parameters
    ----------
    path : str or Path
    decode : callable, optional
        ``decode(topic, schema) -> bool``; default: every channel of a supported type.

    Returns
    -------
    McapScan
        The channels by topic with their log times and decoded arrays, the total message
        count, and warnings about damage (truncation with the byte offset where it starts,
        CRC errors).

    Raises
    ------
    DataFormatError
        Not an MCAP file, or a channel that cannot be decoded.
    """
    path = Path(path)
    decode = decode or (lambda topic, schema: schema in SUPPORTED_TYPES)
    sc = _Scanner(path, decode)
    try:
        sc.run()
    except OSError as err:
        raise DataFormatError(f"{path}: cannot be read ({err})") from err
    chans: dict[str, ChannelData] = {}
    warnings = list(sc.warnings)
    for info in sc.channels.values():
        first = chans.get(info.topic)
        if first is None:
            chans[info.topic] = info
        elif first.schema == info.schema and first.encoding == info.encoding:
            # one topic recorded on several channels (e.g. two publishers): one stream
            first._times.extend(info._times)
            first._parts.extend(info._parts)
            first.count += info.count
        else:
            warnings.append(f"{path}: topic {info.topic} appears with two types "
                            f"({first.schema}, {info.schema}); kept the first")
    for info in chans.values():
        info.log_time = (np.concatenate(info._times) if info._times
                         else np.zeros(0, np.int64))
        if info._parts:
            info.fields = _concat_parts(info._parts)
        info._parts, info._times = [], []
    return McapScan(path=str(path), channels=chans, messages=sc.messages,
                    warnings=warnings, truncated_at=sc.truncated_at,
                    crc_errors=sc.crc_errors)


def _concat_parts(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for key in parts[0]:
        vals = [p[key] for p in parts]
        if vals[0].dtype.kind == "S":
            width = max(v.dtype.itemsize for v in vals)
            vals = [v.astype(f"S{width}") for v in vals]
        out[key] = np.concatenate(vals)
    return out


# ------------------------------------------------------------------------------------------
# From channels to a Recording
# ------------------------------------------------------------------------------------------

def default_arms(topics: list[str] | tuple[str, ...]) -> list[str]:
    """Arm names from the topics ``/<arm>/wrench`` (``/a/b/wrench`` gives ``a_b``), sorted."""
    arms = []
    for t in topics:
        if t.endswith("/wrench") and t.count("/") >= 2:
            arms.append(t[1:-len("/wrench")].replace("/", "_"))
    return sorted(set(arms))


def _frames_table(mapping: Mapping) -> dict[str, dict[str, Any]]:
    raw = mapping.raw.get("frames", {})
    if not isinstance(raw, dict):
        raise DataFormatError(f"{mapping.source}: [frames] must be a table")
    out = {}
    for arm, v in raw.items():
        if isinstance(v, str):
            out[arm] = {"child": v}
        elif isinstance(v, dict):
            unknown = set(v) - {"child", "parent", "imu_gravity"}
            if unknown:
                raise DataFormatError(
                    f"{mapping.source}: [frames.{arm}] unknown key(s) {sorted(unknown)}; "
                    "expected child, parent, imu_gravity"
                )
            out[arm] = dict(v)
        else:
            raise DataFormatError(f"{mapping.source}: [frames] {arm} must be a frame name or a "
                                  "table")
    return out


def _role_topics(mapping: Mapping, topics: list[str], frames: dict) -> dict[str, dict[str, str]]:
    """arm -> role -> topic, from the mapping and the default names."""
    roles: dict[str, dict[str, str]] = {}
    for key, topic in mapping.topics.items():
        if "." not in key:
            raise DataFormatError(
                f"{mapping.source}: [topics] key {key!r} must be <arm>.<role>, role one of "
                f"{', '.join(ROLES)}"
            )
        arm, role = key.rsplit(".", 1)
        if role not in ROLES:
            raise DataFormatError(
                f"{mapping.source}: [topics] {key}: unknown role {role!r}; expected one of "
                f"{', '.join(ROLES)}"
            )
        roles.setdefault(arm, {})[role] = topic
    arms = list(roles) if roles else default_arms(topics)
    present = set(topics)
    for arm in arms:
        r = roles.setdefault(arm, {})
        prefix = "/" + arm
        for role in ROLES:
            if role not in r and f"{prefix}/{role}" in present:
                r[role] = f"{prefix}/{role}"
        if "pose" not in r and arm in frames:
            r["pose"] = "/tf"
    return roles


@dataclass
class TimedRole:
    """One role's samples: int64 stamps (ns) and arrays named as in :func:`decode_cdr`.

    ``meta`` holds ``name``, ``topic`` and ``type`` for :attr:`Recording.streams`.
    """

    stamp: np.ndarray
    values: dict[str, np.ndarray]
    meta: dict[str, Any]


def _stream_meta(name: str, topic: str, schema: str, stamp: np.ndarray, origin: int,
                 max_gap: float | None) -> dict[str, Any]:
    from .inspect import timing_summary

    meta = {"name": name, "topic": topic, "type": schema}
    meta.update(timing_summary((stamp - origin) * 1e-9, max_gap))
    meta["time_origin_ns"] = int(origin)
    return meta


def _times(src: str, ch: ChannelData, stamp: np.ndarray | None, log: np.ndarray,
           mapping: Mapping, warnings: list[str]) -> np.ndarray:
    if mapping.time_source == "log" or stamp is None:
        return log
    if stamp.size and np.all(stamp == 0):
        warnings.append(f"{src}: topic {ch.topic} has zero header stamps; used the log time")
        return log
    return stamp


def _clean(src: str, topic: str, stamp: np.ndarray, values: dict[str, np.ndarray],
           warnings: list[str], drop_nan: bool | None = False
           ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Reject (or drop) NaN and inf, sort by stamp and drop repeated stamps, saying so.

    ``drop_nan=None`` drops non-finite values silently (extras may be NaN where unset).
    """
    if stamp.size == 0:
        raise DataFormatError(f"{src}: topic {topic} has no messages")
    finite = np.ones(stamp.size, dtype=bool)
    for v in values.values():
        v = np.asarray(v)
        if v.dtype.kind == "f":
            finite &= np.all(np.isfinite(v.reshape(v.shape[0], -1)), axis=1)
    bad = np.flatnonzero(~finite)
    if bad.size:
        if drop_nan is False:
            raise DataFormatError(
                f"{src}: topic {topic} has NaN or inf values in message(s) "
                f"{', '.join(str(int(b)) for b in bad[:5])}"
                f"{f' (and {bad.size - 5} more)' if bad.size > 5 else ''} (counted from 0); "
                "fix the log or pass --drop-nan"
            )
        if drop_nan:
            warnings.append(f"{src}: dropped {bad.size} message(s) of topic {topic} with NaN "
                            "or inf")
        stamp = stamp[finite]
        values = {k: v[finite] for k, v in values.items()}
        if stamp.size == 0:
            raise DataFormatError(f"{src}: every message of topic {topic} has NaN or inf")
    if np.any(np.diff(stamp) < 0):
        order = np.argsort(stamp, kind="stable")
        stamp = stamp[order]
        values = {k: v[order] for k, v in values.items()}
        warnings.append(f"{src}: topic {topic} stamps are out of order; sorted them")
    dup = np.flatnonzero(np.diff(stamp) == 0) + 1
    if dup.size:
        keep = np.ones(stamp.size, bool)
        keep[dup] = False
        stamp = stamp[keep]
        values = {k: v[keep] for k, v in values.items()}
        warnings.append(f"{src}: topic {topic} has {dup.size} repeated stamp(s); kept the first "
                        "message of each")
    return stamp, values


def _role_data(src: str, scan: McapScan, arm: str, role: str, topic: str, mapping: Mapping,
               frames: dict, warnings: list[str], drop_nan: bool = False) -> TimedRole:
    ch = scan.channels.get(topic)
    if ch is None:
        present = ", ".join(sorted(scan.channels)) or "none"
        raise DataFormatError(
            f"{src}: topic {topic} ({arm}.{role}) is not in the file; topics present: {present}"
        )
    if ch.schema not in ROLE_TYPES[role]:
        raise DataFormatError(
            f"{src}: topic {topic} ({arm}.{role}) has type {ch.schema or 'unknown (no schema)'}; "
            f"expected {' or '.join(ROLE_TYPES[role])}"
        )
    f = ch.fields
    if ch.count == 0 or not f:
        raise DataFormatError(f"{src}: topic {topic} ({arm}.{role}) has no messages")
    log = ch.log_time
    if ch.schema in ("tf2_msgs/TFMessage", "geometry_msgs/TransformStamped"):
        spec = frames.get(arm)
        if spec is None or "child" not in spec:
            raise DataFormatError(
                f"{src}: {arm}.pose is on {topic} ({ch.schema}); name the sensor's child frame "
                f'in the mapping: [frames] {arm} = "<child_frame_id>"'
            )
        child = str(spec["child"]).encode()
        sel = f["child"] == child
        if "parent" in spec:
            sel &= f["parent"] == str(spec["parent"]).encode()
        if not np.any(sel):
            kids = sorted({c.decode("utf-8", "replace") for c in f["child"].tolist()})
            raise DataFormatError(
                f"{src}: topic {topic} has no transform to child frame {spec['child']!r} for "
                f"{arm}; child frames present: {', '.join(kids[:20]) or 'none'}"
            )
        log_sel = f["log_time"][sel] if "log_time" in f else log[sel]
        stamp = _times(src, ch, f["stamp"][sel], log_sel, mapping, warnings)
        vals = {"position": f["position"][sel], "orientation": f["orientation"][sel]}
    else:
        stamp = _times(src, ch, f.get("stamp"), log, mapping, warnings)
        vals = {k: v for k, v in f.items() if k not in ("stamp",)}
    stamp, vals = _clean(src, topic, np.asarray(stamp, dtype=np.int64), vals, warnings,
                         drop_nan)
    return TimedRole(stamp=stamp, values=vals, meta={"name": f"{arm}.{role}", "topic": topic,
                                                  "type": ch.schema})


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
    frames = _frames_table(mapping)
    wanted_topics: set[str] = set(mapping.topics.values())

    def want(topic: str, schema: str) -> bool:
        # the mapped topics, and every topic that a default name could pick
        return schema in SUPPORTED_TYPES and (
            topic in wanted_topics or topic.startswith("/extras/")
            or topic.rsplit("/", 1)[-1] in ROLES or topic == "/tf"
        )

    scan = scan_mcap(path, want)
    warnings = list(scan.warnings)
    topics = list(scan.channels)
    roles = _role_topics(mapping, topics, frames)
    if not roles:
        raise DataFormatError(
            f"{src}: no sensor topics found; expected /<arm>/wrench, /<arm>/pose, /<arm>/twist "
            f"or a [topics] table in --map; topics present: {', '.join(sorted(topics)) or 'none'}"
        )
    for arm, r in roles.items():
        missing = [x for x in ("wrench", "pose") if x not in r]
        if missing:
            want_t = ", ".join(f"/{arm}/{m}" for m in missing)
            raise DataFormatError(
                f"{src}: arm {arm} has no topic for {', '.join(missing)} (looked for {want_t} "
                f"and [topics] {arm}.<role>); topics present: {', '.join(sorted(topics))}"
            )
    data: dict[tuple[str, str], TimedRole] = {}
    for arm, r in roles.items():
        for role, topic in r.items():
            data[(arm, role)] = _role_data(src, scan, arm, role, topic, mapping, frames,
                                           warnings, drop_nan)
    extras = {}
    for topic, ch in scan.channels.items():
        if topic.startswith("/extras/") and ch.schema == "std_msgs/Float64" and ch.fields:
            extras[topic[len("/extras/"):]] = (ch.log_time, ch.fields["data"])
    return assemble_recording(src, data, mapping, reference=reference, gravity=gravity,
                              extras=extras, warnings=warnings)


def assemble_recording(
    src: str,
    data: dict[tuple[str, str], TimedRole],
    mapping: Mapping,
    reference: str | None = None,
    gravity: np.ndarray | None = None,
    extras: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
    warnings: list[str] | None = None,
    present: list[str] | None = None,
) -> Recording:
    """Align per-role streams on one time base and convert them to loadid's conventions.

    Parameters
    ----------
    src : str
        For messages.
    data : dict
        ``(arm, role) -> TimedRole``; every arm needs ``wrench``, ``pose`` and ``twist`` or
        ``imu``.
    mapping : Mapping
        Conventions, ``[alignment]`` and ``[frames]`` (``imu_gravity``).
    reference, gravity
        As in :func:`read_mcap`.
    extras : dict, optional
        ``name -> (stamps ns, values)``, interpolated onto the time base (NaN outside).
    warnings : list of str, optional
        Warnings so far; the alignment's are added.
    present : list of str, optional
        The topics or files available, named in the message when a role is missing.

    Returns
    -------
    Recording
    """
    warnings = list(warnings or [])
    frames = _frames_table(mapping)
    arms = list(dict.fromkeys(a for a, _ in data))
    for arm in arms:
        have = {r for a, r in data if a == arm}
        missing = [x for x in ("wrench", "pose") if x not in have]
        if missing:
            listed = f"; topics present: {', '.join(present)}" if present else ""
            raise DataFormatError(
                f"{src}: arm {arm} has no topic for {', '.join(missing)}{listed}"
            )
    ref = reference or mapping.reference or arms[0]
    if ref not in arms:
        raise DataFormatError(f"{src}: reference sensor {ref!r} not found; arms: {arms}")
    align_cfg = mapping.raw.get("alignment", {})
    if not isinstance(align_cfg, dict) or set(align_cfg) - {"base", "max_gap"}:
        raise DataFormatError(f"{mapping.source}: [alignment] takes base (<arm>.<role>) and "
                              "max_gap (seconds)")
    base_key = align_cfg.get("base", f"{ref}.wrench")
    try:
        base_arm, base_role = str(base_key).rsplit(".", 1)
        base = data[(base_arm, base_role)]
    except (ValueError, KeyError) as err:
        raise DataFormatError(
            f"{mapping.source}: [alignment] base = {base_key!r} is not a role read from the "
            f"file; roles: {', '.join(f'{a}.{r}' for a, r in data)}"
        ) from err
    max_gap = align_cfg.get("max_gap")
    if max_gap is not None:
        try:
            max_gap = float(max_gap)
        except (TypeError, ValueError) as err:
            raise DataFormatError(f"{mapping.source}: [alignment] max_gap must be seconds") \
                from err
        if not max_gap > 0:
            raise DataFormatError(f"{mapping.source}: [alignment] max_gap must be > 0 s")
    origin = int(base.stamp[0]) if base.stamp[0] >= _WALL_CLOCK_NS else 0

    def secs(stamp: np.ndarray) -> np.ndarray:
        return (stamp - origin).astype(np.float64) * 1e-9

    series = []
    for (arm, role), d in data.items():
        vals = dict(d.values)
        rots = {}
        for key in ("orientation",):
            if key in vals and role in ("pose",):
                q = vals.pop(key)
                rots[key] = quaternion_rotation(q, src, f"topic {d.meta['topic']} orientation")
        if role == "imu":
            vals.pop("orientation", None)
        series.append(Series(name=f"{arm}.{role}", t=secs(d.stamp), vectors=vals,
                             rotations=rots))
    extras_src = {}
    for name, (st, v) in (extras or {}).items():
        st, vals = _clean(src, f"extras {name}", np.asarray(st, np.int64), {"data": v}, warnings,
                          drop_nan=None)
        extras_src[name] = Series(name=f"extras.{name}", t=secs(st), vectors=vals, rotations={})
    aligned = align_series(secs(base.stamp), series, max_gap=max_gap, source=src)
    warnings.extend(aligned.warnings)
    t = aligned.t
    if t.size == 0:
        raise SyncError(f"{src}: the streams have no common time span to align on")
    g = gravity if gravity is not None else mapping.gravity
    g = np.array([0.0, 0.0, -9.81]) if g is None else np.asarray(g, dtype=float)
    sensors = []
    for arm in arms:
        conv = mapping.conventions(arm)
        get = aligned.values
        rot = aligned.rotations[f"{arm}.pose"]["orientation"]
        position = get[f"{arm}.pose"]["position"]
        imu = get.get(f"{arm}.imu")
        spec = frames.get(arm, {})
        if f"{arm}.twist" in get:
            lin_v = get[f"{arm}.twist"]["linear"]
            ang_v = get[f"{arm}.twist"]["angular"]
        else:
            # no twist topic: v from the positions (world axes), ω from the IMU (sensor
            # axes) or else from the orientations
            lin_v = derivative(t, position, mapping.derivative)
            if imu is not None:
                ang_v = _imu_axes(imu["angular_velocity"], rot, conv.twist_frame)
                warnings.append(f"{src}: {arm} has no twist topic; its linear velocity was "
                                "differentiated from the positions")
            else:
                ang_v = pose_angular_velocity(t, rot, mapping.derivative)
                if conv.twist_frame == "sensor":
                    ang_v = rot.inv().apply(ang_v)
                warnings.append(
                    f"{src}: {arm} has no twist topic; its twist was differentiated from the "
                    f"pose (Savitzky–Golay, window {mapping.derivative.window:g} s, order "
                    f"{mapping.derivative.order}), and its accelerations will be too"
                )
            if conv.twist_frame == "sensor":
                lin_v = rot.inv().apply(lin_v)
        lin_a = ang_a = None
        if f"{arm}.accel" in get:
            lin_a = get[f"{arm}.accel"]["linear"]
            ang_a = get[f"{arm}.accel"]["angular"]
        elif imu is not None:
            f_imu = imu["linear_acceleration"]
            # an accelerometer reads the specific force f = Rᵀ(a − g) (REP 145), so
            # a = R f + g; with imu_gravity = false it already reads Rᵀ a
            a_world = rot.apply(f_imu)
            if spec.get("imu_gravity", True):
                a_world = a_world + g
            lin_a = a_world if conv.twist_frame == "world" else rot.inv().apply(a_world)
        sensors.append(sensor_stream(
            arm, conv, force=get[f"{arm}.wrench"]["force"], torque=get[f"{arm}.wrench"]["torque"],
            position=position, rotation=rot, linear_velocity=lin_v, angular_velocity=ang_v,
            linear_acceleration=lin_a, angular_acceleration=ang_a,
        ))
    extra_values = {}
    if extras_src:
        ex = align_series(t, list(extras_src.values()), max_gap=None, source=src,
                          drop_outside=False)
        for name in extras_src:
            extra_values[name] = ex.values[f"extras.{name}"]["data"]
    streams = []
    for (arm, role), d in data.items():
        meta = _stream_meta(d.meta["name"], d.meta["topic"], d.meta["type"], d.stamp, origin,
                            max_gap)
        meta.update(arm=arm, role=role)
        streams.append(meta)
    return Recording(
        t=t, sensors=tuple(sensors), reference=ref, gravity=g, source=src, extras=extra_values,
        warnings=tuple(warnings), streams=tuple(streams),
    )


def pose_angular_velocity(t: np.ndarray, rotation: Rotation, settings) -> np.ndarray:
    """World-frame angular velocity from sampled orientations, by a Savitzky–Golay derivative.

    Parameters
    ----------
    t : ndarray, shape (T,)
    rotation : Rotation
        Sensor-to-world rotations ``R(t)``.
    settings : DerivativeSettings

    Returns
    -------
    ndarray, shape (T, 3)
        ``ω`` in world axes.

    Notes
    -----
    With ``Ṙ = [ω]× R`` the unit quaternion obeys ``q̇ = ½ (0, ω) ⊗ q``, so
    ``(0, ω) = 2 q̇ ⊗ q̄``; with ``q = (v, w)`` and ``q̇ = (u, s)`` (vector, scalar) the vector
    part is ``ω = 2 (w u − s v − u × v)``. The quaternions are first made continuous (``q``
    and ``−q`` are the same rotation) and ``q̇`` is differentiated with
    :func:`loadid_cli.frames.derivative`.
    """
    q = rotation.as_quat()
    if q.ndim == 1:
        q = q[None, :]
    flips = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0
    sign = np.concatenate([[1.0], np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)])
    q = q * sign[:, None]
    dq = derivative(t, q, settings)
    v, w = q[:, :3], q[:, 3:]
    u, s = dq[:, :3], dq[:, 3:]
    return 2.0 * (w * u - s * v - np.cross(u, v))


def _imu_axes(v: np.ndarray, rot: Rotation, twist_frame: str) -> np.ndarray:
    """An IMU vector (sensor axes) in the axes that the twist convention expects."""
    return v if twist_frame == "sensor" else rot.apply(v)
