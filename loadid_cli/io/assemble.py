"""From timed role streams to a :class:`~loadid_cli.types.Recording`, for every ROS reader.

A reader (MCAP, PlotJuggler CSV, ``ros2 topic echo`` files) produces one :class:`TimedRole`
per ``(arm, role)``: int64 stamps in ns and the arrays of that role, named as in
:func:`~loadid_cli.io.decode_cdr.decode_cdr`. :func:`assemble_recording` checks that every arm
has its required roles, puts every stream on the time base (the reference arm's wrench stamps,
or ``[alignment] base``), derives a missing twist, converts to loadid's conventions and
records what each stream was.

Arms and roles
--------------
Without a ``[topics]`` table, the arms are the prefixes of ``/<arm>/<role>`` topics that have
a wrench, or a pose together with a twist or an accel: such an arm must have all of its
required roles (``wrench``, ``pose``), and a missing one is an error that names the topic
looked for. A ``[topics]`` table names the arms itself, which also maps other prefixes away.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .._parallel import ordered_map
from ..errors import DataFormatError, MappingError, SyncError
from ..frames import DerivativeSettings, derivative, rotate
from ..types import STANDARD_GRAVITY, Recording, SensorStream
from .align import (
    Aligned,
    AlignedTimes,
    Series,
    align_series,
    align_times,
    resample,
    timing_summary,
)
from .common import (
    MAX_ABS_VALUE,
    check_magnitude,
    check_span,
    quaternion_rotation,
    sensor_stream,
)
from .mapping import Mapping, check_keys
from .messages import REQUIRED_ROLES, ROLES

if TYPE_CHECKING:  # imported where used: io.csv loads scipy beside the parse
    from scipy.spatial.transform import Rotation

__all__ = [
    "WALL_CLOCK_NS",
    "TimedRole",
    "arm_prefixes",
    "default_arms",
    "FIXED_FRAME_KEY",
    "frames_table",
    "fixed_frame",
    "role_topics",
    "check_required_roles",
    "check_mapping_names",
    "clean_stream",
    "stream_meta",
    "assemble_recording",
    "RecordingPlan",
    "plan_recording",
    "plan_series",
    "plan_sensors",
    "pose_angular_velocity",
]

#: 1e6 s: stamps past this are wall-clock time, and are shifted so that the log starts at 0.
WALL_CLOCK_NS = 10**15
_FRAME_KEYS = ("child", "parent", "imu_gravity")
#: ``[frames] fixed = "base_link"``: compose the tf tree from this frame to each sensor frame.
FIXED_FRAME_KEY = "fixed"


@dataclass
class TimedRole:
    """One role's samples: int64 stamps (ns) and arrays named as in ``decode_cdr``.

    ``meta`` holds ``name``, ``topic`` and ``type`` for :attr:`Recording.streams`.
    """

    stamp: np.ndarray
    values: dict[str, np.ndarray]
    meta: dict[str, Any]


# ------------------------------------------------------------------------------------------
# Which topic plays which role
# ------------------------------------------------------------------------------------------

def arm_prefixes(topics: list[str] | tuple[str, ...]) -> dict[str, str]:
    """``arm -> topic prefix`` from the default names ``/<arm>/<role>`` (see the module notes).

    ``/a/b/wrench`` gives the arm ``a_b`` with prefix ``/a/b``.
    """
    found: dict[str, set[str]] = {}
    for t in topics:
        head, _, role = t.rpartition("/")
        if role in ROLES and head.startswith("/") and len(head) > 1:
            found.setdefault(head, set()).add(role)
    arms = {}
    for prefix, roles in found.items():
        if "wrench" in roles or ("pose" in roles and roles & {"twist", "accel"}):
            arms[prefix[1:].replace("/", "_")] = prefix
    return dict(sorted(arms.items()))


def default_arms(topics: list[str] | tuple[str, ...]) -> list[str]:
    """Arm names from the default topic names (see :func:`arm_prefixes`), sorted."""
    return list(arm_prefixes(topics))


def frames_table(mapping: Mapping) -> dict[str, dict[str, Any]]:
    """The ``[frames]`` table as ``arm -> {child, parent, imu_gravity}``.

    Raises
    ------
    MappingError
        The table or an entry has the wrong shape or an unknown key.
    """
    raw = mapping.raw.get("frames", {})
    if not isinstance(raw, dict):
        raise MappingError(f"{mapping.source}: [frames] must be a table")
    out = {}
    for arm, v in raw.items():
        if arm == FIXED_FRAME_KEY:
            continue
        if isinstance(v, str):
            out[arm] = {"child": v}
        elif isinstance(v, dict):
            check_keys(mapping.source, f"[frames.{arm}]", v, _FRAME_KEYS)
            out[arm] = dict(v)
        else:
            raise MappingError(f"{mapping.source}: [frames] {arm} must be a frame name or a "
                               "table")
    return out


def fixed_frame(mapping: Mapping) -> str | None:
    """``[frames] fixed``: the frame that a tf tree's sensor poses are given in, if any.

    Raises
    ------
    MappingError
        ``fixed`` is not a frame name.
    """
    raw = mapping.raw.get("frames", {})
    value = raw.get(FIXED_FRAME_KEY) if isinstance(raw, dict) else None
    if value is not None and (not isinstance(value, str) or not value):
        raise MappingError(f"{mapping.source}: [frames] {FIXED_FRAME_KEY} must be a frame name "
                           '(e.g. "base_link")')
    return value


def _mapped_roles(mapping: Mapping) -> dict[str, dict[str, str]]:
    roles: dict[str, dict[str, str]] = {}
    for key, topic in mapping.topics.items():
        if "." not in key:
            raise MappingError(
                f"{mapping.source}: [topics] key {key!r} must be <arm>.<role>, role one of "
                f"{', '.join(ROLES)}"
            )
        arm, role = key.rsplit(".", 1)
        if role not in ROLES:
            raise MappingError(
                f"{mapping.source}: [topics] {key}: unknown role {role!r}; expected one of "
                f"{', '.join(ROLES)}"
            )
        roles.setdefault(arm, {})[role] = topic
    return roles


def role_topics(mapping: Mapping, topics: list[str], frames: dict) -> dict[str, dict[str, str]]:
    """``arm -> role -> topic``, from the mapping and the default names.

    Raises
    ------
    MappingError
        A ``[topics]`` key that is not ``<arm>.<role>``.
    """
    roles = _mapped_roles(mapping)
    prefixes = arm_prefixes(topics)
    arms = list(roles) if roles else list(prefixes)
    present = set(topics)
    for arm in arms:
        r = roles.setdefault(arm, {})
        prefix = prefixes.get(arm, "/" + arm)
        for role in ROLES:
            if role not in r and f"{prefix}/{role}" in present:
                r[role] = f"{prefix}/{role}"
        if "pose" not in r and arm in frames:
            r["pose"] = "/tf"
    return roles


def check_required_roles(src: str, roles: dict[str, dict[str, str]], present: list[str],
                         prefixes: dict[str, str] | None = None) -> None:
    """Raise unless every arm has a topic for each of :data:`REQUIRED_ROLES`.

    Raises
    ------
    DataFormatError
        Naming the arm, the topics looked for and the topics present.
    """
    for arm, r in roles.items():
        missing = [x for x in REQUIRED_ROLES if x not in r]
        if missing:
            prefix = (prefixes or {}).get(arm, "/" + arm)
            want = ", ".join(f"{prefix}/{m}" for m in missing)
            raise DataFormatError(
                f"{src}: arm {arm} has no topic for {', '.join(missing)} (looked for {want} "
                f"and [topics] {arm}.<role>; map the arms with [topics] to leave it out); "
                f"topics present: {', '.join(sorted(present)) or 'none'}"
            )


def check_mapping_names(mapping: Mapping, arms: list[str] | tuple[str, ...],
                        src: str) -> None:
    """Raise when ``[sensors.X]`` or ``[frames] X`` names a sensor that the log does not have.

    Raises
    ------
    MappingError
    """
    known = set(arms)
    tables = [("sensors", name) for name in mapping.sensors]
    frames = mapping.raw.get("frames", {})
    if isinstance(frames, dict):
        tables += [("frames", name) for name in frames if name != FIXED_FRAME_KEY]
    for table, name in tables:
        if name not in known:
            raise MappingError(
                f"{mapping.source}: [{table}.{name}] names sensor {name!r}, which {src} does "
                f"not have; sensors: {', '.join(sorted(known)) or 'none'}"
            )


# ------------------------------------------------------------------------------------------
# One stream
# ------------------------------------------------------------------------------------------

def _drop_rows(stamp: np.ndarray, values: dict[str, np.ndarray], keep: np.ndarray
               ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    return stamp[keep], {k: v[keep] for k, v in values.items()}


def _finite_rows(values: dict[str, np.ndarray], n: int) -> np.ndarray:
    finite = np.ones(n, dtype=bool)
    for v in values.values():
        v = np.asarray(v)
        if v.dtype.kind == "f":
            finite &= np.all(np.isfinite(v.reshape(v.shape[0], -1)), axis=1)
    return finite


def clean_stream(src: str, topic: str, stamp: np.ndarray, values: dict[str, np.ndarray],
                 warnings: list[str], drop_nan: bool | None = False
                 ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Reject (or drop) NaN, inf and values beyond physics; sort by stamp; drop repeats.

    ``drop_nan=None`` drops non-finite values silently (extras may be NaN where unset) and
    does not check magnitudes.

    Raises
    ------
    DataFormatError
        No messages, NaN or inf (unless dropped), or a value beyond
        :data:`~loadid_cli.io.common.MAX_ABS_VALUE` (naming the field and message).
    """
    if stamp.size == 0:
        raise DataFormatError(f"{src}: topic {topic} has no messages")
    if drop_nan is not None and _all_in_range(values):
        # every value finite and below the limit (NaN fails the comparison): the usual case,
        # in one pass; otherwise the checks below find what and where
        return _sorted_unique(src, topic, stamp, values, warnings)
    bad = np.flatnonzero(~_finite_rows(values, stamp.size))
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
        keep = np.ones(stamp.size, bool)
        keep[bad] = False
        stamp, values = _drop_rows(stamp, values, keep)
        if stamp.size == 0:
            raise DataFormatError(f"{src}: every message of topic {topic} has NaN or inf")
    if drop_nan is not None:
        for name, v in values.items():
            if np.asarray(v).dtype.kind == "f":
                check_magnitude(v, src, f"topic {topic} {name}", "message", 0)
    return _sorted_unique(src, topic, stamp, values, warnings)


def _all_in_range(values: dict[str, np.ndarray]) -> bool:
    """Whether every float value is finite and at most :data:`MAX_ABS_VALUE` in magnitude."""
    for v in values.values():
        v = np.asarray(v)
        if v.dtype.kind == "f" and v.size and not np.max(np.abs(v)) <= MAX_ABS_VALUE:
            return False
    return True


def _sorted_unique(src: str, topic: str, stamp: np.ndarray, values: dict[str, np.ndarray],
                   warnings: list[str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Sort by stamp (stable) and keep the first message of each repeated stamp."""
    if np.any(np.diff(stamp) < 0):
        order = np.argsort(stamp, kind="stable")
        stamp, values = stamp[order], {k: v[order] for k, v in values.items()}
        warnings.append(f"{src}: topic {topic} stamps are out of order; sorted them")
    dup = np.flatnonzero(np.diff(stamp) == 0) + 1
    if dup.size:
        keep = np.ones(stamp.size, bool)
        keep[dup] = False
        stamp, values = _drop_rows(stamp, values, keep)
        warnings.append(f"{src}: topic {topic} has {dup.size} repeated stamp(s); kept the first "
                        "message of each")
    return stamp, values


def stream_meta(name: str, topic: str, schema: str, stamp: np.ndarray, origin: int,
                max_gap: float | None) -> dict[str, Any]:
    """The :attr:`Recording.streams` entry of one stream (see :mod:`loadid_cli.io.inspect`)."""
    meta = {"name": name, "topic": topic, "type": schema}
    meta.update(timing_summary((stamp - origin) * 1e-9, max_gap))
    meta["time_origin_ns"] = int(origin)
    return meta


# ------------------------------------------------------------------------------------------
# The assembly, step by step
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Alignment:
    base: TimedRole
    max_gap: float | None
    origin: int

    def secs(self, stamp: np.ndarray) -> np.ndarray:
        return (stamp - self.origin).astype(np.float64) * 1e-9


def _check_arms(src: str, data: dict[tuple[str, str], TimedRole], present: list[str] | None
                ) -> list[str]:
    arms = list(dict.fromkeys(a for a, _ in data))
    for arm in arms:
        have = {r for a, r in data if a == arm}
        missing = [x for x in REQUIRED_ROLES if x not in have]
        if missing:
            listed = f"; topics present: {', '.join(present)}" if present else ""
            raise DataFormatError(
                f"{src}: arm {arm} has no topic for {', '.join(missing)}{listed}"
            )
    return arms


def _max_gap(mapping: Mapping, value: Any) -> float | None:
    if value is None:
        return None
    try:
        max_gap = float(value)
    except (TypeError, ValueError) as err:
        raise MappingError(f"{mapping.source}: [alignment] max_gap must be seconds") from err
    if not max_gap > 0 or not np.isfinite(max_gap):
        raise MappingError(f"{mapping.source}: [alignment] max_gap must be > 0 s")
    return max_gap


def _alignment(mapping: Mapping, data: dict[tuple[str, str], TimedRole], ref: str
               ) -> _Alignment:
    """The base stream, the gap limit and the time origin from ``[alignment]``."""
    cfg = mapping.raw.get("alignment", {})
    if not isinstance(cfg, dict):
        raise MappingError(f"{mapping.source}: [alignment] must be a table with base "
                           "(<arm>.<role>) and max_gap (seconds)")
    check_keys(mapping.source, "[alignment]", cfg, ("base", "max_gap"),
               "base (<arm>.<role>) and max_gap (seconds)")
    base_key = cfg.get("base", f"{ref}.wrench")
    arm, _, role = str(base_key).rpartition(".")
    base = data.get((arm, role))
    if base is None:
        raise MappingError(
            f"{mapping.source}: [alignment] base = {base_key!r} is not a role read from the "
            f"file; roles: {', '.join(f'{a}.{r}' for a, r in data)}"
        )
    origin = int(base.stamp[0]) if base.stamp[0] >= WALL_CLOCK_NS else 0
    return _Alignment(base=base, max_gap=_max_gap(mapping, cfg.get("max_gap")), origin=origin)


def _role_series(src: str, data: dict[tuple[str, str], TimedRole], al: _Alignment
                 ) -> list[Series]:
    series = []
    for (arm, role), d in data.items():
        vals = dict(d.values)
        rots = {}
        if role == "pose" and "orientation" in vals:
            rots["orientation"] = quaternion_rotation(
                vals.pop("orientation"), src, f"topic {d.meta['topic']} orientation")
        if role == "imu":
            vals.pop("orientation", None)
        series.append(Series(name=f"{arm}.{role}", t=al.secs(d.stamp), vectors=vals,
                             rotations=rots))
    return series


def _twist(src: str, arm: str, t: np.ndarray, get: dict, rot: Rotation, mapping: Mapping,
           warnings: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The twist topic, else ``v`` from the positions and ``ω`` from the IMU or the pose."""
    if f"{arm}.twist" in get:
        return get[f"{arm}.twist"]["linear"], get[f"{arm}.twist"]["angular"]
    conv = mapping.conventions(arm)
    imu = get.get(f"{arm}.imu")
    # positions are in world axes; the IMU gives ω in sensor axes
    lin_v = derivative(t, get[f"{arm}.pose"]["position"], mapping.derivative)
    if imu is not None:
        ang_v = _imu_axes(imu["angular_velocity"], rot, conv.twist_frame)
        warnings.append(f"{src}: {arm} has no twist topic; its linear velocity was "
                        "differentiated from the positions")
    else:
        ang_v = pose_angular_velocity(t, rot, mapping.derivative)
        if conv.twist_frame == "sensor":
            ang_v = rotate(rot, ang_v, inverse=True)
        warnings.append(
            f"{src}: {arm} has no twist topic; its twist was differentiated from the "
            f"pose (Savitzky–Golay, window {mapping.derivative.window:g} s, order "
            f"{mapping.derivative.order}), and its accelerations will be too"
        )
    if conv.twist_frame == "sensor":
        lin_v = rotate(rot, lin_v, inverse=True)
    return lin_v, ang_v


def _accelerations(arm: str, get: dict, rot: Rotation, g: np.ndarray, mapping: Mapping,
                   frames: dict) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The accel topic, else the linear acceleration from the IMU, else none."""
    if f"{arm}.accel" in get:
        return get[f"{arm}.accel"]["linear"], get[f"{arm}.accel"]["angular"]
    imu = get.get(f"{arm}.imu")
    if imu is None:
        return None, None
    # an accelerometer reads the specific force f = Rᵀ(a − g) (REP 145), so a = R f + g;
    # with imu_gravity = false it already reads Rᵀ a
    a_world = rotate(rot, imu["linear_acceleration"])
    if frames.get(arm, {}).get("imu_gravity", True):
        a_world = a_world + g
    if mapping.conventions(arm).twist_frame == "world":
        return a_world, None
    return rotate(rot, a_world, inverse=True), None


def _sensor(src: str, arm: str, aligned: Aligned, g: np.ndarray, mapping: Mapping,
            frames: dict, warnings: list[str]) -> SensorStream:
    get = aligned.values
    rot = aligned.rotations[f"{arm}.pose"]["orientation"]
    lin_v, ang_v = _twist(src, arm, aligned.t, get, rot, mapping, warnings)
    lin_a, ang_a = _accelerations(arm, get, rot, g, mapping, frames)
    return sensor_stream(SensorStream(
        arm, force=get[f"{arm}.wrench"]["force"], torque=get[f"{arm}.wrench"]["torque"],
        position=get[f"{arm}.pose"]["position"], rotation=rot, linear_velocity=lin_v,
        angular_velocity=ang_v, linear_acceleration=lin_a, angular_acceleration=ang_a,
    ), mapping.conventions(arm))


def _extras(src: str, extras: dict[str, tuple[np.ndarray, np.ndarray]], t: np.ndarray,
            al: _Alignment, warnings: list[str]) -> dict[str, np.ndarray]:
    """Extra series interpolated onto ``t``, NaN where they have no samples."""
    series = {}
    for name, (st, v) in extras.items():
        st, vals = clean_stream(src, f"extras {name}", np.asarray(st, np.int64), {"data": v},
                                warnings, drop_nan=None)
        series[name] = Series(name=f"extras.{name}", t=al.secs(st), vectors=vals, rotations={})
    if not series:
        return {}
    ex = align_series(t, list(series.values()), max_gap=None, source=src, drop_outside=False)
    return {name: ex.values[f"extras.{name}"]["data"] for name in series}


def _streams(data: dict[tuple[str, str], TimedRole], al: _Alignment) -> tuple[dict, ...]:
    streams = []
    for (arm, role), d in data.items():
        meta = stream_meta(d.meta["name"], d.meta["topic"], d.meta["type"], d.stamp,
                           al.origin, al.max_gap)
        meta.update(arm=arm, role=role)
        if "tf_chain" in d.meta:
            meta["tf_chain"] = list(d.meta["tf_chain"])
        streams.append(meta)
    return tuple(streams)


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
        ``(arm, role) -> TimedRole``; every arm needs ``wrench`` and ``pose``; without
        ``twist`` it is differentiated (``ω`` from ``imu`` when there is one).
    mapping : Mapping
        Conventions, ``[alignment]`` and ``[frames]`` (``imu_gravity``).
    reference : str, optional
        Reference arm; default the mapping's, else the first arm.
    gravity : ndarray, optional
        World gravity; default the mapping's, else (0, 0, -9.81).
    extras : dict, optional
        ``name -> (stamps ns, values)``, interpolated onto the time base (NaN outside).
    warnings : list of str, optional
        Warnings so far; the alignment's are added.
    present : list of str, optional
        The topics or files available, named in the message when a role is missing.

    Returns
    -------
    Recording

    Raises
    ------
    DataFormatError
        A missing role, an unknown reference, or a time span too sparse to differentiate.
    MappingError
        A bad ``[alignment]`` table, or ``[sensors]``/``[frames]`` naming a missing arm.
    SyncError
        The streams have no common time span.
    """
    plan = plan_recording(src, data, mapping, reference, gravity, warnings, present)
    warnings = list(plan.warnings)
    t = plan.times.t
    sensors = plan_sensors(plan, plan.series, t, warnings)
    extra_values = _extras(src, extras or {}, t, plan.alignment, warnings)
    return Recording(
        t=t, sensors=sensors, reference=plan.reference, gravity=plan.gravity, source=src,
        extras=extra_values, warnings=tuple(warnings), streams=plan.streams,
    )


@dataclass(frozen=True)
class RecordingPlan:
    """What :func:`assemble_recording` decides before it resamples any value.

    Attributes
    ----------
    src, mapping, frames
        As given (``frames`` is the ``[frames]`` table).
    arms : tuple of str
    reference : str
    gravity : ndarray, shape (3,)
    alignment
        The base stream, the gap limit and the time origin.
    times : AlignedTimes
        The time base (s from the origin), the samples kept, the gaps.
    series : tuple of Series
        One per ``(arm, role)``, its times in seconds from the origin (and its values, when
        the roles had values).
    warnings : tuple of str
        The reader's warnings, then the alignment's and the span check's.
    streams : tuple of dict
        :attr:`Recording.streams`.
    """

    src: str
    mapping: Mapping
    frames: dict
    arms: tuple[str, ...]
    reference: str
    gravity: np.ndarray
    alignment: _Alignment
    times: AlignedTimes
    series: tuple[Series, ...]
    warnings: tuple[str, ...]
    streams: tuple[dict, ...]


def plan_recording(
    src: str,
    data: dict[tuple[str, str], TimedRole],
    mapping: Mapping,
    reference: str | None = None,
    gravity: np.ndarray | None = None,
    warnings: list[str] | None = None,
    present: list[str] | None = None,
) -> RecordingPlan:
    """The checks, the time base and the stream listing of :func:`assemble_recording`.

    Only the stamps of ``data`` decide them, so a streaming reader plans a whole log from its
    stamps (values may be left out of the roles) and then builds the sensors window by window
    with :func:`plan_sensors`. Parameters, errors: as in :func:`assemble_recording`.
    """
    warnings = list(warnings or [])
    frames = frames_table(mapping)
    arms = _check_arms(src, data, present)
    check_mapping_names(mapping, arms, src)
    ref = reference or mapping.reference or arms[0]
    if ref not in arms:
        raise DataFormatError(f"{src}: reference sensor {ref!r} not found; arms: {arms}")
    al = _alignment(mapping, data, ref)
    series = _role_series(src, data, al)
    times = align_times(al.secs(al.base.stamp), series, max_gap=al.max_gap, source=src)
    warnings.extend(times.warnings)
    t = times.t
    if t.size == 0:
        raise SyncError(f"{src}: the streams have no common time span to align on")
    differentiated = any((a, "twist") not in data or (a, "accel") not in data for a in arms)
    span = check_span(t, not differentiated, src, "the time base")
    if span:
        warnings.append(span)
    g = gravity if gravity is not None else mapping.gravity
    g = STANDARD_GRAVITY.copy() if g is None else np.asarray(g, dtype=float)
    return RecordingPlan(src=src, mapping=mapping, frames=frames, arms=tuple(arms),
                         reference=ref, gravity=g, alignment=al, times=times,
                         series=tuple(series), warnings=tuple(warnings),
                         streams=_streams(data, al))


def plan_series(plan: RecordingPlan, data: dict[tuple[str, str], TimedRole]) -> list[Series]:
    """The :class:`Series` of ``data`` (a plan's roles, or runs of their samples), with the
    plan's time origin and checks (unit quaternions)."""
    return _role_series(plan.src, data, plan.alignment)


def plan_sensors(plan: RecordingPlan, series: tuple[Series, ...] | list[Series], t: np.ndarray,
                 warnings: list[str]) -> tuple[SensorStream, ...]:
    """The sensors of a plan at the times ``t`` (all of the plan's time base, or a window).

    Parameters
    ----------
    plan : RecordingPlan
    series : sequence of Series
        The plan's series with their values; for a window, any runs of their samples that
        bracket ``t`` (see :func:`~loadid_cli.io.align.resample`).
    t : ndarray
        Times of the plan's time base.
    warnings : list of str
        Appended to (a twist differentiated from the pose).
    """
    values: dict[str, dict[str, np.ndarray]] = {}
    rotations: dict[str, dict[str, Rotation]] = {}
    # a series per worker thread (interpolation and slerp release the GIL)
    for s, (v, r) in zip(series, ordered_map(lambda s: resample(s, t), series), strict=True):
        values[s.name], rotations[s.name] = v, r
    aligned = Aligned(t=t, keep=np.ones(t.size, dtype=bool), values=values,
                      rotations=rotations, gaps=(), warnings=())
    return tuple(_sensor(plan.src, arm, aligned, plan.gravity, plan.mapping, plan.frames,
                         warnings) for arm in plan.arms)


# ------------------------------------------------------------------------------------------
# Kinematics from a pose stream
# ------------------------------------------------------------------------------------------

def pose_angular_velocity(t: np.ndarray, rotation: Rotation,
                          settings: DerivativeSettings) -> np.ndarray:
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
    return v if twist_frame == "sensor" else rotate(rot, v)
