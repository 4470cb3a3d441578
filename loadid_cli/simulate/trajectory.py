"""A desired motion of the load frame read from a CSV file (``loadid simulate --trajectory``).

The file is the one that ``loadid excite`` writes: one row per sample, the columns
:data:`TRAJECTORY_COLUMNS` — time, origin of the load frame {1} in the world, its orientation as a
unit quaternion (scalar first, load → world), and the twist and accelerations of its origin, all
in world axes. The simulator follows it under the cooperative controller instead of a scenario's
sinusoids (:func:`loadid_cli.simulate.control.desired_from_trajectory`).
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DataFormatError

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

__all__ = [
    "TRAJECTORY_COLUMNS",
    "Trajectory",
    "read_trajectory",
]

#: The columns of a trajectory file, in this order (extra columns are ignored).
TRAJECTORY_COLUMNS: tuple[str, ...] = (
    "t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz",
    "ax", "ay", "az", "dwx", "dwy", "dwz",
)
#: A quaternion whose norm is off 1 by more than this is not a unit quaternion (file damage).
_UNIT_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Trajectory:
    """Samples of the desired motion of the load frame {1}, world axes.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Strictly increasing times (s), as in the file.
    position : ndarray, shape (T, 3)
        Origin of {1} (m).
    rotation : Rotation
        From {1} to the world, T rotations.
    velocity, acceleration : ndarray, shape (T, 3)
        Of the origin of {1} (m/s, m/s²).
    angular_velocity, angular_acceleration : ndarray, shape (T, 3)
        Of the load (rad/s, rad/s²).
    source : str
        The file, for messages.
    """

    t: np.ndarray
    position: np.ndarray
    rotation: Rotation
    velocity: np.ndarray
    acceleration: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray
    source: str = "<trajectory>"

    @property
    def duration(self) -> float:
        """``t[-1] − t[0]`` (s)."""
        return float(self.t[-1] - self.t[0])


def _table(path: Path) -> tuple[list[str], np.ndarray]:
    try:
        with open(path, encoding="utf-8") as fh:
            header = fh.readline()
            body = fh.read()
    except FileNotFoundError as err:
        raise DataFormatError(f"{path}: no such trajectory file") from err
    except (OSError, UnicodeDecodeError) as err:
        raise DataFormatError(f"{path}: cannot read the trajectory ({err})") from err
    names = [c.strip() for c in header.strip().split(",")]
    missing = [c for c in TRAJECTORY_COLUMNS if c not in names]
    if missing:
        raise DataFormatError(f"{path}: missing trajectory column(s) {', '.join(missing)}; "
                              f"expected {','.join(TRAJECTORY_COLUMNS)}")
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise DataFormatError(f"{path}: duplicate column(s) {', '.join(dup)}")
    order = [names.index(c) for c in TRAJECTORY_COLUMNS]
    try:  # the fast path; the slow one below finds the row that makes it fail
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": said below
            data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
        if data.shape[1] == len(names):
            return names, _enough_rows(path, data[:, order])
    except ValueError:
        pass
    rows = []
    for line_no, line in enumerate(body.splitlines(), start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(names):
            raise DataFormatError(f"{path}: row {line_no} has {len(cells)} cells; expected "
                                  f"{len(names)}")
        try:
            rows.append([float(cells[j]) for j in order])
        except ValueError as err:
            raise DataFormatError(f"{path}: row {line_no}: not a number ({err})") from err
    return names, _enough_rows(path, np.array(rows).reshape(-1, len(order)))


def _enough_rows(path: Path, data: np.ndarray) -> np.ndarray:
    if data.shape[0] < 2:
        raise DataFormatError(f"{path}: a trajectory needs at least 2 rows, found "
                              f"{data.shape[0]}")
    return data


def read_trajectory(path: str | Path) -> Trajectory:
    """Read a trajectory CSV file (:data:`TRAJECTORY_COLUMNS`).

    Raises
    ------
    DataFormatError
        The file is missing, a column is missing or duplicated, a cell is not a finite number,
        the times do not increase strictly, or a quaternion is not of unit norm; the message
        names the file and the column or row.
    """
    path = Path(path)
    _, data = _table(path)
    bad = ~np.isfinite(data)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise DataFormatError(f"{path}: column {TRAJECTORY_COLUMNS[col]}, row {row + 2}: "
                              f"not a finite number ({data[row, col]!r})")
    t = data[:, 0]
    steps = np.diff(t)
    if np.any(steps <= 0):
        row = int(np.argmax(steps <= 0)) + 3
        raise DataFormatError(f"{path}: column t, row {row}: times must increase strictly")
    quat = data[:, 4:8]
    norm = np.linalg.norm(quat, axis=1)
    off = np.abs(norm - 1.0) > _UNIT_TOLERANCE
    if off.any():
        row = int(np.argmax(off))
        raise DataFormatError(f"{path}: columns qw,qx,qy,qz, row {row + 2}: not a unit "
                              f"quaternion (norm {norm[row]:.6g})")
    from scipy.spatial.transform import Rotation  # here: importing the module needs no scipy

    return Trajectory(
        t=t.copy(),
        position=data[:, 1:4].copy(),
        rotation=Rotation.from_quat(quat[:, [1, 2, 3, 0]]),  # scipy stores scalar last
        velocity=data[:, 8:11].copy(),
        acceleration=data[:, 14:17].copy(),
        angular_velocity=data[:, 11:14].copy(),
        angular_acceleration=data[:, 17:20].copy(),
        source=str(path),
    )
