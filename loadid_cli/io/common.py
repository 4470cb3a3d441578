"""Checks and conversions that every reader shares.

A reader produces arrays in the file's conventions; :func:`sensor_stream` turns them into a
:class:`~loadid_cli.types.SensorStream` in loadid's conventions (world-frame twist, wrench on
the load), and :func:`check_time` and :func:`quaternion_rotation` reject bad input with a
message that names the file and the column or topic.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import DataFormatError
from ..types import SensorStream
from .mapping import SensorConventions

__all__ = [
    "QUATERNION_NORM_TOLERANCE",
    "check_time",
    "quaternion_rotation",
    "sensor_stream",
    "describe_rows",
]

#: Quaternions whose norm differs from 1 by more than this are rejected, not normalised.
QUATERNION_NORM_TOLERANCE = 1e-2


def describe_rows(rows: np.ndarray, limit: int = 5) -> str:
    """``rows 3, 8, 12 (and 40 more)`` for a message."""
    rows = np.asarray(rows)
    shown = ", ".join(str(int(r)) for r in rows[:limit])
    more = f" (and {rows.size - limit} more)" if rows.size > limit else ""
    return f"row{'s' if rows.size > 1 else ''} {shown}{more}"


def check_time(t: np.ndarray, source: str, what: str, row_offset: int = 0) -> None:
    """Raise unless ``t`` is finite and strictly increasing.

    ``row_offset`` is added to the indices in the message (e.g. 2 for a CSV with a header line,
    counting lines from 1).
    """
    if t.size == 0:
        raise DataFormatError(f"{source}: {what} has no samples")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataFormatError(
            f"{source}: {what} is not finite at {describe_rows(bad + row_offset)}"
        )
    d = np.diff(t)
    dup = np.flatnonzero(d == 0)
    if dup.size:
        raise DataFormatError(
            f"{source}: {what} has duplicate stamps at {describe_rows(dup + 1 + row_offset)}; "
            "expected strictly increasing time"
        )
    back = np.flatnonzero(d < 0)
    if back.size:
        raise DataFormatError(
            f"{source}: {what} goes backwards at {describe_rows(back + 1 + row_offset)}; "
            "expected strictly increasing time"
        )


def quaternion_rotation(
    xyzw: np.ndarray, source: str, what: str, row_offset: int = 0
) -> Rotation:
    """Rotations from quaternions in scalar-last order, rejecting norms far from 1."""
    norm = np.linalg.norm(xyzw, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE)
    if bad.size:
        raise DataFormatError(
            f"{source}: {what} is not a unit quaternion at {describe_rows(bad + row_offset)} "
            f"(norm {norm[bad[0]]:.4g}; expected 1 ± {QUATERNION_NORM_TOLERANCE:g})"
        )
    return Rotation.from_quat(xyzw / norm[:, None])


def sensor_stream(
    name: str,
    conventions: SensorConventions,
    force: np.ndarray,
    torque: np.ndarray,
    position: np.ndarray,
    rotation: Rotation,
    linear_velocity: np.ndarray,
    angular_velocity: np.ndarray,
    linear_acceleration: np.ndarray | None = None,
    angular_acceleration: np.ndarray | None = None,
) -> SensorStream:
    """A :class:`SensorStream` in loadid's conventions from arrays in the file's.

    Notes
    -----
    ``twist_frame = "sensor"`` means the vectors are the world-frame twist and accelerations of
    the sensor origin with their components taken in sensor axes; they are rotated to world
    axes with the logged orientation. ``wrench = "on-sensor"`` flips the sign, since such a
    device reports the wrench that the load applies to it.
    """
    if conventions.wrench == "on-sensor":
        force, torque = -force, -torque
    if conventions.twist_frame == "sensor":
        linear_velocity = rotation.apply(linear_velocity)
        angular_velocity = rotation.apply(angular_velocity)
        if linear_acceleration is not None:
            linear_acceleration = rotation.apply(linear_acceleration)
        if angular_acceleration is not None:
            angular_acceleration = rotation.apply(angular_acceleration)
    return SensorStream(
        name=name,
        force=np.ascontiguousarray(force, dtype=float),
        torque=np.ascontiguousarray(torque, dtype=float),
        position=np.ascontiguousarray(position, dtype=float),
        rotation=rotation,
        linear_velocity=np.ascontiguousarray(linear_velocity, dtype=float),
        angular_velocity=np.ascontiguousarray(angular_velocity, dtype=float),
        linear_acceleration=linear_acceleration,
        angular_acceleration=angular_acceleration,
    )
