"""Writing a :class:`Recording` as a ROS 2 MCAP log, as ``ros2 bag record -s mcap`` would.

Used by the simulator and by tests to make logs in the form that real users have. The CDR
payloads are built for all messages of a topic at once with numpy; the container is written by
the ``mcap`` library.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import atomic_path
from ..errors import DataFormatError
from ..types import Recording

__all__ = ["MSGDEFS", "write_mcap", "write_mcap_pieces", "encode_stamped"]

_SEP = "=" * 80
_HEADER = (f"{_SEP}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
           f"{_SEP}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n")
_VECTOR3 = f"{_SEP}\nMSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
_QUAT = f"{_SEP}\nMSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
_POINT = f"{_SEP}\nMSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"

#: ROS 2 message definitions (the ``ros2msg`` schema text that rosbag2 stores).
MSGDEFS: dict[str, str] = {
    "geometry_msgs/msg/WrenchStamped": (
        "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n" + _HEADER
        + f"{_SEP}\nMSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\n"
        "geometry_msgs/Vector3 torque\n" + _VECTOR3
    ),
    "geometry_msgs/msg/PoseStamped": (
        "std_msgs/Header header\ngeometry_msgs/Pose pose\n" + _HEADER
        + f"{_SEP}\nMSG: geometry_msgs/Pose\ngeometry_msgs/Point position\n"
        "geometry_msgs/Quaternion orientation\n" + _POINT + _QUAT
    ),
    "geometry_msgs/msg/TwistStamped": (
        "std_msgs/Header header\ngeometry_msgs/Twist twist\n" + _HEADER
        + f"{_SEP}\nMSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\n"
        "geometry_msgs/Vector3 angular\n" + _VECTOR3
    ),
    "geometry_msgs/msg/AccelStamped": (
        "std_msgs/Header header\ngeometry_msgs/Accel accel\n" + _HEADER
        + f"{_SEP}\nMSG: geometry_msgs/Accel\ngeometry_msgs/Vector3 linear\n"
        "geometry_msgs/Vector3 angular\n" + _VECTOR3
    ),
    "std_msgs/msg/Float64": "float64 data\n",
}


def encode_stamped(stamp_ns: np.ndarray, frame_id: str, values: np.ndarray) -> np.ndarray:
    """CDR payloads (little-endian) of ``Header header`` followed by ``k`` float64 fields.

    Parameters
    ----------
    stamp_ns : ndarray of int, shape (N,)
        Header stamps in ns.
    frame_id : str
        The same ``header.frame_id`` for every message.
    values : ndarray, shape (N, k)
        The doubles that follow the header (for example force then torque).

    Returns
    -------
    ndarray of uint8, shape (N, L)
        One payload per row, the 4-byte encapsulation header included.

    Notes
    -----
    Layout (offsets from the start of the CDR body, after the encapsulation header):
    ``sec`` int32 at 0, ``nanosec`` uint32 at 4, the string length (counting the NUL) at 8,
    its bytes from 12, then zero padding up to a multiple of 8 before the first double.
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    values = np.ascontiguousarray(values, dtype="<f8")
    n, k = values.shape
    fid = frame_id.encode() + b"\x00"
    head = 12 + len(fid)
    start = (head + 7) // 8 * 8
    out = np.zeros((n, 4 + start + 8 * k), dtype=np.uint8)
    out[:, 1] = 1  # CDR_LE
    sec = np.floor_divide(stamp_ns, 1_000_000_000)
    if sec.size and (sec.min() < -2**31 or sec.max() >= 2**31):
        raise DataFormatError("stamps outside the int32 seconds of builtin_interfaces/Time")
    nsec = stamp_ns - sec * 1_000_000_000
    out[:, 4:8] = sec.astype("<i4").view(np.uint8).reshape(n, 4)
    out[:, 8:12] = nsec.astype("<u4").view(np.uint8).reshape(n, 4)
    out[:, 12:16] = np.frombuffer(np.uint32(len(fid)).astype("<u4").tobytes(), np.uint8)
    out[:, 16:16 + len(fid)] = np.frombuffer(fid, np.uint8)
    out[:, 4 + start:] = values.view(np.uint8).reshape(n, 8 * k)
    return out


def _decimate(t: np.ndarray, rate: float | None) -> np.ndarray:
    """Indices of the samples nearest after each tick of a ``rate`` Hz clock."""
    if rate is None:
        return np.arange(t.size)
    if not rate > 0:
        raise DataFormatError(f"rate must be > 0 Hz, got {rate}")
    ticks = np.arange(t[0], t[-1] + 0.5 / rate, 1.0 / rate)
    idx = np.unique(np.searchsorted(t, ticks - 1e-9 / rate))
    return idx[idx < t.size]


# PLR0913: past the two positional arguments every setting is keyword-only with a default,
# which a settings dataclass would only move elsewhere
def write_mcap(  # noqa: PLR0913
    recording: Recording | Iterable[Recording],
    path: str | Path,
    *,
    rates: dict[str, float] | None = None,
    accel: bool | None = None,
    extras: bool = True,
    wrench: str = "on-load",
    twist_frame: str = "world",
    time_origin_ns: int = 0,
    compression: str = "zstd",
    chunk_size: int = 1 << 20,
) -> None:
    """Write ``recording`` as a ROS 2 MCAP log, atomically (temporary file + rename).

    ``recording`` may also be consecutive pieces of one log (:func:`write_mcap_pieces`).

    Each sensor ``<arm>`` gets ``/<arm>/wrench`` (``geometry_msgs/msg/WrenchStamped``),
    ``/<arm>/pose`` (``PoseStamped``), ``/<arm>/twist`` (``TwistStamped``) and, when the
    recording has accelerations, ``/<arm>/accel`` (``AccelStamped``, linear then angular).
    Each numeric extra ``name`` becomes ``/extras/<name>`` (``std_msgs/msg/Float64``, NaNs
    skipped). Header stamps and log times are ``time_origin_ns + round(t * 1e9)``; the frame
    of each header is ``"world"`` for pose, twist and accel and ``"<arm>"`` for the wrench.

    Parameters
    ----------
    recording : Recording
        In loadid's conventions (wrench on the load, twist in world axes).
    path : str or Path
        The ``.mcap`` file to write (its folder is created).
    rates : dict of str to float, optional
        Publication rate in Hz per role (``"wrench"``, ``"pose"``, ``"twist"``, ``"accel"``)
        or per ``"<arm>.<role>"``; a stream is decimated to the samples just after each tick
        of that clock. Default: every sample.
    accel : bool, optional
        Write ``/<arm>/accel``; default when the sensor has both accelerations.
    extras : bool
        Write the recording's extras.
    wrench : {"on-load", "on-sensor"}
        Sign convention of the written wrench (``"on-sensor"`` negates it).
    twist_frame : {"world", "sensor"}
        Axes of the written twist and accelerations.
    time_origin_ns : int
        Added to every stamp, e.g. a wall-clock start time.
    compression : {"zstd", "lz4", "none"}
        Chunk compression.
    chunk_size : int
        Target uncompressed chunk size in bytes.

    Raises
    ------
    DataFormatError
        A negative stamp, an unknown option, a bad rate, or accelerations asked for that the
        recording does not have.
    """
    from mcap.writer import CompressionType, Writer

    pieces = [recording] if isinstance(recording, Recording) else recording

    if wrench not in ("on-load", "on-sensor") or twist_frame not in ("world", "sensor"):
        raise DataFormatError("wrench must be on-load|on-sensor and twist_frame world|sensor")
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE}.get(compression)
    if comp is None:
        raise DataFormatError(f"compression must be zstd, lz4 or none, not {compression!r}")
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        w = Writer(fh, compression=comp, chunk_size=chunk_size)
        w.start(profile="ros2", library="loadid")
        schema_ids: dict[str, int] = {}
        chan_ids: dict[str, int] = {}
        for piece in pieces:
            topics = _topics(piece, rates, accel, extras, wrench, twist_frame, time_origin_ns)
            chans = []
            for topic, typ, _, _ in topics:
                if typ not in schema_ids:
                    schema_ids[typ] = w.register_schema(typ, "ros2msg", MSGDEFS[typ].encode())
                if topic not in chan_ids:
                    chan_ids[topic] = w.register_channel(topic, "cdr", schema_ids[typ])
                chans.append(chan_ids[topic])
            _add_messages(w, topics, chans)
        w.finish()


def write_mcap_pieces(pieces: Iterable[Recording], path: str | Path, **options: Any) -> None:
    """Write consecutive recordings (pieces of one log, in time order) as one MCAP log.

    Only one piece is encoded at a time, so a log of any length is written in the memory of
    a piece (benchmarks make hour-long logs this way). ``options`` are those of
    :func:`write_mcap`; a rate's clock starts again at each piece's first sample.

    Raises
    ------
    DataFormatError
        As :func:`write_mcap`.
    """
    write_mcap(pieces, path, **options)


def _topics(recording: Recording, rates: dict[str, float] | None, accel: bool | None,
            extras: bool, wrench: str, twist_frame: str, time_origin_ns: int
            ) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """``(topic, type, stamps, payloads)`` of every stream of ``recording``."""
    rates = dict(rates or {})
    t = np.asarray(recording.t, dtype=float)
    stamps = int(time_origin_ns) + np.round(t * 1e9).astype(np.int64)
    if stamps.size and stamps.min() < 0:
        raise DataFormatError("stamps before 0 ns; pass time_origin_ns to shift them")

    topics: list[tuple[str, str, np.ndarray, np.ndarray]] = []  # topic, type, stamps, payloads
    sign = -1.0 if wrench == "on-sensor" else 1.0
    for s in recording.sensors:
        rot = s.rotation
        frame_vec = (lambda v, rot=rot: rot.inv().apply(v)) if twist_frame == "sensor" else (
            lambda v: v)

        def rate(role: str, name: str = s.name) -> float | None:
            return rates.get(f"{name}.{role}", rates.get(role))

        roles = [
            ("wrench", "geometry_msgs/msg/WrenchStamped", s.name,
             lambda s=s: sign * np.hstack([s.force, s.torque])),
            ("pose", "geometry_msgs/msg/PoseStamped", "world",
             lambda s=s: np.hstack([s.position, s.rotation.as_quat()])),
            ("twist", "geometry_msgs/msg/TwistStamped", "world",
             lambda s=s, f=frame_vec: np.hstack([f(s.linear_velocity), f(s.angular_velocity)])),
        ]
        has_acc = s.linear_acceleration is not None and s.angular_acceleration is not None
        if accel is None and has_acc or accel:
            if not has_acc:
                raise DataFormatError(f"sensor {s.name} has no accelerations to write")
            roles.append(("accel", "geometry_msgs/msg/AccelStamped", "world",
                          lambda s=s, f=frame_vec: np.hstack([f(s.linear_acceleration),
                                                              f(s.angular_acceleration)])))
        for role, typ, frame, values in roles:
            idx = _decimate(t, rate(role))
            payload = encode_stamped(stamps[idx], frame, values()[idx])
            topics.append((f"/{s.name}/{role}", typ, stamps[idx], payload))
    if extras:
        for name, v in recording.extras.items():
            v = np.asarray(v, dtype=float)
            if v.shape != t.shape:
                continue
            ok = np.flatnonzero(np.isfinite(v))
            body = np.zeros((ok.size, 12), dtype=np.uint8)
            body[:, 1] = 1
            body[:, 4:] = v[ok].astype("<f8").view(np.uint8).reshape(-1, 8)
            topics.append((f"/extras/{name}", "std_msgs/msg/Float64", stamps[ok], body))

    return topics


def _add_messages(w: Any, topics: list[tuple[str, str, np.ndarray, np.ndarray]],
                  chans: list[int]) -> None:
    """The messages of ``topics``, interleaved in time order as a recorder would."""
    all_t = np.concatenate([st for _, _, st, _ in topics]) if topics else np.zeros(0)
    which = np.concatenate([np.full(st.size, i) for i, (_, _, st, _) in
                            enumerate(topics)]) if topics else np.zeros(0, int)
    row = np.concatenate([np.arange(st.size) for _, _, st, _ in topics]) if topics \
        else np.zeros(0, int)
    order = np.lexsort((which, all_t))
    raw = [p for _, _, _, p in topics]
    add = w.add_message
    for i, j, ts in zip(which[order].tolist(), row[order].tolist(),
                        all_t[order].tolist(), strict=True):
        add(channel_id=chans[i], log_time=ts, publish_time=ts, sequence=j,
            data=raw[i][j].tobytes())
