"""Vectorised decoding of CDR-encoded ROS 2 messages of fixed layout.

The payloads of one channel (in one MCAP chunk) are decoded together with numpy gathers
(:func:`decode_cdr`); this is tested against mcap-ros2-support's generic decoder on the same
bytes. Every length read from a payload (strings, sequences) is checked against the bytes of
that payload before it is used.
"""

from __future__ import annotations

import struct

import numpy as np

from ..errors import DataFormatError
from .messages import normalise_type

__all__ = ["decode_cdr", "gather"]

#: Fewest bytes of one TransformStamped in CDR: stamp (8), two string lengths (8) with at
#: least their NUL (2), alignment to 8 and the 7 doubles (56). A sequence count larger than
#: the remaining bytes / this is damage, and is rejected before anything is allocated by it.
_MIN_TRANSFORM_BYTES = 72


def gather(u8: np.ndarray, pos: np.ndarray, n: int) -> np.ndarray:
    """``u8[pos[i] : pos[i] + n]`` for every i, as an (N, n) array (one index per row).

    Notes
    -----
    The bytes are viewed as overlapping ``n``-byte void items, one starting at every byte,
    so that the gather copies whole items (a ``memcpy`` each) instead of ``n`` single bytes:
    two to three times faster than indexing ``sliding_window_view(u8, n)``.
    """
    if n == 0:
        return np.zeros((np.size(pos), 0), np.uint8)
    u8 = np.ascontiguousarray(u8, dtype=np.uint8)
    items = np.ndarray(shape=(max(u8.size - n + 1, 0),), dtype=f"V{n}", buffer=u8,
                       strides=(1,))
    return items[pos].view(np.uint8).reshape(-1, n)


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

    def _peek(self, nbytes: int) -> np.ndarray:
        """The next ``nbytes`` of every payload, (N, nbytes); the caller checked the ends."""
        if self.rows is not None and self.pos.size:
            rel = self.pos - self.origin
            r = int(rel[0])
            if np.all(rel == r):
                return np.ascontiguousarray(self.rows[:, 4 + r:4 + r + nbytes])
        return gather(self.u8, self.pos, nbytes)

    def _take(self, nbytes: int) -> np.ndarray:
        if self.pos.size and np.any(self.pos + nbytes > self.end):
            raise _Short
        out = self._peek(nbytes)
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
        if keep and n.size and n[0] > 1 and np.all(n == n[0]):
            # one length (one frame name, the usual case): the bytes before the NUL
            out = self._peek(int(n[0]) - 1).view(f"S{int(n[0]) - 1}").ravel()
        elif keep:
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
    frame = cur.string(keep=kind in ("geometry_msgs/TransformStamped",
                                     "geometry_msgs/WrenchStamped"))
    if kind == "geometry_msgs/WrenchStamped":
        v = cur.f64(6)
        return {"stamp": stamp, "frame_id": frame, "force": v[:, :3], "torque": v[:, 3:]}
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
    raise DataFormatError(f"message type {kind} is not decoded by loadid")


def _decode_tf(cur: _Cursor) -> dict[str, np.ndarray]:
    """``tf2_msgs/TFMessage``: a sequence of TransformStamped, flattened in message order."""
    count = cur.u32()
    if count.size and np.any(count * _MIN_TRANSFORM_BYTES > cur.end - cur.pos):
        raise _Short  # a count that the payload cannot hold: damage, not a huge allocation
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


def _joint_states(u8: np.ndarray, offset: np.ndarray, length: np.ndarray
                  ) -> dict[str, np.ndarray]:
    """``sensor_msgs/JointState``: one row per (message, joint), message by message.

    Its sequences (names, positions, velocities) have a length per message, so the payloads
    are walked one by one; every count is checked against the bytes left.
    """
    stamps, names, pos, vel, message = [], [], [], [], []
    for i, (o, n) in enumerate(zip(offset.tolist(), length.tolist(), strict=True)):
        buf = u8[o:o + n].tobytes()
        rd = _Walk(buf, "<" if buf[1] == 1 else ">")
        sec, nsec = rd.unpack("i"), rd.unpack("I")
        rd.string()
        k = rd.count(5)  # a name is at least a length (4) and its NUL
        joint = [rd.string() for _ in range(k)]
        p = rd.doubles()
        v = rd.doubles()
        if len(p) != k or len(v) not in (0, k):
            raise DataFormatError(f"a JointState with {k} names has {len(p)} positions and "
                                  f"{len(v)} velocities")
        stamps += [sec * 1_000_000_000 + nsec] * k
        names += joint
        pos += p
        vel += v if v else [np.nan] * k
        message += [i] * k
    return {"stamp": np.asarray(stamps, np.int64), "joint": np.asarray(names, dtype="S")
            if names else np.zeros(0, "S1"), "position": np.asarray(pos, float),
            "velocity": np.asarray(vel, float), "message": np.asarray(message, np.int64)}


class _Walk:
    """Sequential reads in one CDR body (after the 4-byte encapsulation header)."""

    def __init__(self, buf: bytes, e: str) -> None:
        self.buf, self.e, self.pos = buf, e, 4

    def _align(self, n: int) -> None:
        self.pos = 4 + (self.pos - 4 + n - 1) // n * n

    def unpack(self, code: str) -> int:
        size = struct.calcsize(code)
        self._align(size)
        if self.pos + size > len(self.buf):
            raise _Short
        (v,) = struct.unpack_from(self.e + code, self.buf, self.pos)
        self.pos += size
        return v

    def count(self, min_bytes: int) -> int:
        n = self.unpack("I")
        if n * min_bytes > len(self.buf) - self.pos:
            raise _Short
        return n

    def string(self) -> str:
        n = self.count(1)
        raw = self.buf[self.pos:self.pos + n]
        self.pos += n
        return raw.rstrip(b"\x00").decode("utf-8", "replace")

    def doubles(self) -> list[float]:
        n = self.count(8)
        if n:
            self._align(8)
            if self.pos + 8 * n > len(self.buf):
                raise _Short
        out = list(struct.unpack_from(f"{self.e}{n}d", self.buf, self.pos))
        self.pos += 8 * n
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
        ``stamp`` (int64 ns from the header), and per type ``force``/``torque`` with the
        wrench's ``frame_id`` (bytes),
        ``position``/``orientation`` (quaternion x, y, z, w), ``linear``/``angular``,
        ``angular_velocity``/``linear_acceleration``, ``child``/``parent`` frame names (bytes)
        and, for TFMessage, ``message`` (the index of the message of each transform).
        ``std_msgs/Float64`` gives ``data``.

    Raises
    ------
    DataFormatError
        A payload is shorter than its layout (or declares a string or sequence longer than
        itself), or its encapsulation is not plain CDR.
    """
    kind = normalise_type(type_name)
    offset = np.asarray(offset, dtype=np.int64)
    length = np.asarray(length, dtype=np.int64)
    if offset.size and np.any(length < 4):
        raise DataFormatError("payload shorter than the CDR encapsulation header")
    flag = u8[offset + 1] if offset.size else np.zeros(0, np.uint8)
    if offset.size and (np.any(u8[offset] != 0) or np.any(flag > 1)):
        raise DataFormatError("encapsulation is not plain CDR (expected CDR_LE or CDR_BE)")
    if kind == "sensor_msgs/JointState":
        try:
            return _joint_states(u8, offset, length)
        except (_Short, struct.error) as err:
            raise DataFormatError(f"payload too short for {type_name}") from err
    results = []
    for big in (False, True):
        idx = np.flatnonzero(flag == (0 if big else 1))
        if idx.size == 0 and (big or offset.size):
            continue
        rows = None
        if idx.size and kind != "tf2_msgs/TFMessage" and np.all(length[idx] == length[idx[0]]):
            rows = gather(u8, offset[idx], int(length[idx[0]]))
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
            raise DataFormatError(f"payload too short for {type_name}") from err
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

