"""Checks and conversions that every reader shares.

A reader produces arrays in the file's conventions; :func:`sensor_stream` turns them into a
:class:`~loadid_cli.types.SensorStream` in loadid's conventions (world-frame twist, wrench on
the load), and :func:`check_time` and :func:`quaternion_rotation` reject bad input with a
message that names the file and the column or topic.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import DataFormatError
from ..frames import rotate
from ..types import SensorStream
from .mapping import SensorConventions

if TYPE_CHECKING:  # imported where used: the readers load scipy beside the parse or scan
    from scipy.spatial.transform import Rotation

__all__ = [
    "QUATERNION_NORM_TOLERANCE",
    "check_time",
    "quaternion_rotation",
    "sensor_stream",
    "describe_rows",
    "MAX_ABS_VALUE",
    "MAX_GRID_FACTOR",
    "MAX_GRID_POINTS",
    "check_magnitude",
    "check_span",
    "one_line",
    "seconds_to_ns",
    "import_rotations",
]

#: Quaternions whose norm differs from 1 by more than this are rejected, not normalised.
QUATERNION_NORM_TOLERANCE = 1e-2
#: Largest magnitude accepted in a physical column (SI units). No force, torque, position,
#: velocity or acceleration of a robot comes near it; past it the regressor's products
#: (up to fourth powers in the normal equations) overflow float64 long before 1e308, so such
#: a value is damage or a unit mistake, and is rejected with its column and row.
MAX_ABS_VALUE = 1e9
#: The twist is differentiated on a uniform grid of the median period (``frames.derivative``):
#: a span of more than this many times the sample count in median periods, and more than
#: :data:`MAX_GRID_POINTS`, means stamps with a huge gap (a damaged or mis-scaled stamp) whose
#: grid would not fit in memory (1e7 s at 100 Hz: 1e9 points, 8 GB per column).
MAX_GRID_FACTOR = 10.0
#: Grids up to this many points (8 MB per column) are always allowed.
MAX_GRID_POINTS = 1_000_000


def one_line(err: BaseException) -> str:
    """An exception's message on one line (parsers put newlines in theirs)."""
    return " ".join(str(err).split())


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


def check_magnitude(values: np.ndarray, source: str, what: str, unit: str = "row",
                    row_offset: int = 0) -> None:
    """Raise when a finite value's magnitude exceeds :data:`MAX_ABS_VALUE` (NaN, inf: elsewhere).

    ``unit`` names the rows in the message (``row``, ``message``); ``row_offset`` is added
    to their 0-based indices.
    """
    v = np.asarray(values, dtype=float)
    if v.size == 0:  # no rows: nothing to check (the caller reports an empty log)
        return
    v = v.reshape(v.shape[0], -1)
    with np.errstate(invalid="ignore"):
        big = np.isfinite(v) & (np.abs(v) > MAX_ABS_VALUE)
    rows = np.flatnonzero(np.any(big, axis=1))
    if rows.size:
        first = np.where(big[rows[0]], np.abs(v[rows[0]]), -1.0)
        worst = v[rows[0], int(np.argmax(first))]
        raise DataFormatError(
            f"{source}: {what} has {worst:.4g} at {unit} {int(rows[0]) + row_offset}"
            f"{f' (and {rows.size - 1} more)' if rows.size > 1 else ''}; expected magnitudes "
            f"below {MAX_ABS_VALUE:g} (SI units): damage or a unit mistake"
        )


#: Stamps are kept as int64 nanoseconds: ±9.2e9 s (292 years) from the epoch fit.
_MAX_STAMP_S = 9.2e9


def seconds_to_ns(t: np.ndarray, source: str, what: str, row_offset: int = 0) -> np.ndarray:
    """int64 nanoseconds of finite times ``t`` (s), rejecting times that do not fit.

    Raises
    ------
    DataFormatError
        A time beyond ±9.2e9 s (naming the row).
    """
    t = np.asarray(t, dtype=float)
    bad = np.flatnonzero(np.abs(t) > _MAX_STAMP_S)
    if bad.size:
        raise DataFormatError(
            f"{source}: {what} is {t[bad[0]]:.4g} s at {describe_rows(bad + row_offset)}; "
            f"expected stamps within ±{_MAX_STAMP_S:.2g} s (check the time unit)"
        )
    return np.round(t * 1e9).astype(np.int64)


def check_span(t: np.ndarray, accelerations: bool, source: str, what: str,
               row_offset: int = 0) -> str | None:
    """Check that ``t`` is dense enough to be differentiated on a uniform grid.

    Returns
    -------
    str or None
        A warning when the span is too sparse but ``accelerations`` are logged (nothing
        needs the grid then), else None.

    Raises
    ------
    DataFormatError
        The accelerations must be differentiated, and there is one sample only, or the span
        holds more than :data:`MAX_GRID_FACTOR` times the sample count in median periods and
        more than :data:`MAX_GRID_POINTS` (the message names the largest gap).
    """
    t = np.asarray(t, dtype=float)
    if not accelerations and t.size < 2:
        raise DataFormatError(
            f"{source}: {what} has {t.size} sample; the accelerations (or the twist) must be "
            "differentiated, which needs at least 2 samples"
        )
    if t.size < 3:
        return None
    d = np.diff(t)
    dt = float(np.median(d))
    span = float(t[-1] - t[0])
    if dt > 0 and span / dt <= max(MAX_GRID_FACTOR * t.size, MAX_GRID_POINTS):
        return None
    i = int(np.argmax(d))
    text = (f"{source}: {what} spans {span:.4g} s with {t.size} samples (median period "
            f"{dt:.3g} s); its largest gap is {d[i]:.4g} s, from {t[i]:.6g} s to "
            f"{t[i + 1]:.6g} s at row {i + 1 + row_offset}")
    if accelerations:
        return text + "; check the stamps"
    raise DataFormatError(
        text + "; the twist cannot be differentiated across it (a uniform grid would need "
        f"{span / dt if dt > 0 else float('inf'):.3g} points): fix the stamps or cut the log "
        "with --segment"
    )


def import_rotations() -> None:
    """Import scipy's rotations, which a reader builds its streams with after the file is read.

    For :func:`~loadid_cli._parallel.background`: the CSV reader runs it beside pandas' parse,
    the MCAP reader beside its scan (both mostly without the GIL); importing scipy
    (``scipy.spatial`` with ``scipy.linalg``: ``python -X importtime`` shows its share of a
    command's start-up) is Python's work, which the reading then hides, where before it the
    start-up ran it on one core (``python benchmarks/bench_batch.py``). No
    module that a reader imports before the file is read imports scipy at module level for
    that reason (``tests/io/test_layout.py``).
    """
    import scipy.spatial.transform  # noqa: F401


def quaternion_rotation(
    xyzw: np.ndarray, source: str, what: str, row_offset: int = 0
) -> Rotation:
    """Rotations from quaternions in scalar-last order, rejecting norms far from 1."""
    norm = np.sqrt(np.einsum("ti,ti->t", xyzw, xyzw))
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE)
    if bad.size:
        raise DataFormatError(
            f"{source}: {what} is not a unit quaternion at {describe_rows(bad + row_offset)} "
            f"(norm {norm[bad[0]]:.4g}; expected 1 ± {QUATERNION_NORM_TOLERANCE:g})"
        )
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(xyzw)  # which normalises them


def sensor_stream(raw: SensorStream, conventions: SensorConventions) -> SensorStream:
    """A :class:`SensorStream` in loadid's conventions from one in the file's.

    Parameters
    ----------
    raw : SensorStream
        The arrays as logged: wrench sign and twist axes as ``conventions`` say.
    conventions : SensorConventions

    Notes
    -----
    ``twist_frame = "sensor"`` means the vectors are the world-frame twist and accelerations of
    the sensor origin with their components taken in sensor axes; they are rotated to world
    axes with the logged orientation. ``wrench = "on-sensor"`` flips the sign, since such a
    device reports the wrench that the load applies to it.
    """
    force, torque = raw.force, raw.torque
    if conventions.wrench == "on-sensor":
        force, torque = -force, -torque
    vectors = {"linear_velocity": raw.linear_velocity,
               "angular_velocity": raw.angular_velocity,
               "linear_acceleration": raw.linear_acceleration,
               "angular_acceleration": raw.angular_acceleration}
    if conventions.twist_frame == "sensor":
        m = raw.rotation.as_matrix()  # once for the (up to) four vectors
        vectors = {k: None if v is None else rotate(m, v) for k, v in vectors.items()}
    # float64 arrays as they come (views of a reader's table stay views: no copy of the log)
    return SensorStream(
        name=raw.name,
        force=np.asarray(force, dtype=float),
        torque=np.asarray(torque, dtype=float),
        position=np.asarray(raw.position, dtype=float),
        rotation=raw.rotation,
        linear_velocity=np.asarray(vectors["linear_velocity"], dtype=float),
        angular_velocity=np.asarray(vectors["angular_velocity"], dtype=float),
        linear_acceleration=vectors["linear_acceleration"],
        angular_acceleration=vectors["angular_acceleration"],
    )
