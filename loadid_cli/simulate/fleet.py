"""A demo fleet for ``loadid batch``: short logs of a few robots over weeks of shifts.

Every robot holds its tool with one wrist F/T sensor and runs a short identification motion
(prescribed sinusoids, :func:`~loadid_cli.simulate.prescribed.simulate_prescribed`) at the
start of each shift. Two events are planted: on one robot the payload changes (a heavier
gripper from a given log on), on another one sensor offset drifts linearly from a given log on.
Everything else stays constant, so a fleet view should flag exactly these two.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import LoadidError
from ..io import write_csv
from .prescribed import GraspPoint, PrescribedMotion, RigidLoad, Sinusoids, simulate_prescribed

__all__ = ["FleetEvents", "make_demo_fleet"]

_START = datetime(2026, 9, 7, 6, 0, 0, tzinfo=UTC)
_SHIFT = timedelta(hours=8)  # one identification per shift
_STAGGER = timedelta(minutes=10)  # the robots of a cell start one after the other
_TOOL = RigidLoad(mass=2.0, com=[0.01, -0.005, 0.08],
                  inertia=np.diag([0.012, 0.012, 0.006]))
_HEAVIER = RigidLoad(mass=2.6, com=[0.01, -0.005, 0.095],
                     inertia=np.diag([0.018, 0.018, 0.008]))


@dataclass(frozen=True)
class FleetEvents:
    """What was planted in a demo fleet (for tests and the docs).

    Attributes
    ----------
    robots : tuple of str
    n_logs : int
    change_robot : str
        The robot whose payload changes.
    change_log : str
        The first log (path relative to the fleet folder) with the new payload.
    drift_robot : str
    drift_from : str
        The first log whose offset has started to drift.
    drift_axis : str
        The drifting offset, e.g. ``f_z``.
    drift_per_log : float
        Its increase per log (N or N·m).
    noise_std : float
    """

    robots: tuple[str, ...]
    n_logs: int
    change_robot: str
    change_log: str
    drift_robot: str
    drift_from: str
    drift_axis: str
    drift_per_log: float
    noise_std: float

    def to_dict(self) -> dict:
        return asdict(self)


def _motion(rng: np.random.Generator) -> PrescribedMotion:
    return PrescribedMotion(
        angular=Sinusoids(amplitude=[1.2, 1.2, 1.5], frequency=[0.4, 0.55, 0.7],
                          phase=rng.uniform(0, 2 * np.pi, 3)),
        linear=Sinusoids(amplitude=[0.15, 0.15, 0.15], frequency=[0.3, 0.45, 0.6],
                         phase=rng.uniform(0, 2 * np.pi, 3)),
        initial_rotation=Rotation.from_rotvec(rng.normal(0, 0.3, 3)),
    )


def make_demo_fleet(
    folder: str | Path,
    n_logs: int = 200,
    *,
    n_robots: int = 4,
    duration: float = 6.0,
    rate: float = 100.0,
    noise_std: float = 0.05,
    drift_per_log: float = 0.004,
    seed: int = 0,
) -> FleetEvents:
    """Write ``n_logs`` canonical CSV logs into ``folder/<robot>/<start time>.csv``.

    Parameters
    ----------
    folder : path
    n_logs : int
        Spread evenly over the robots (at least 12 per robot).
    n_robots : int
        At least 2: the payload change is on the second robot, the drift on the last.
    duration, rate : float
        Length (s) and rate (Hz) of each log.
    noise_std : float
        White noise on every wrench component (N, N·m).
    drift_per_log : float
        Increase of the drifting offset (``f_z`` of the last robot's sensor) per log.
    seed : int

    Returns
    -------
    FleetEvents
    """
    if n_robots < 2 or n_logs < 12 * n_robots:
        raise LoadidError("a demo fleet needs at least 2 robots and 12 logs per robot")
    folder = Path(folder)
    rng = np.random.default_rng(seed)
    robots = tuple(f"cell-{chr(ord('a') + k)}" for k in range(n_robots))
    per = [n_logs // n_robots + (1 if k < n_logs % n_robots else 0) for k in range(n_robots)]
    change_at, drift_at = per[1] * 3 // 5, per[-1] * 2 // 5
    change_log = drift_from = ""
    for k, robot in enumerate(robots):
        base_offset = rng.normal(0, [2.0, 2.0, 2.0, 0.1, 0.1, 0.1])
        sensor = GraspPoint("ft", position=[0, 0, 0],
                            rotation=Rotation.from_euler("z", 30 * k, degrees=True))
        for i in range(per[k]):
            when = _START + i * _SHIFT + k * _STAGGER
            load = _HEAVIER if (k == 1 and i >= change_at) else _TOOL
            offset = base_offset.copy()
            if k == n_robots - 1 and i >= drift_at:
                offset[2] += drift_per_log * (i - drift_at + 1)
            res = simulate_prescribed(load, [sensor], _motion(rng), duration=duration,
                                      rate=rate, noise_std=noise_std, offsets=offset,
                                      seed=rng)
            rel = Path(robot) / f"{when:%Y-%m-%dT%H-%M-%S}.csv"
            write_csv(res.recording, folder / rel, extras=False)
            if k == 1 and i == change_at:
                change_log = rel.as_posix()
            if k == n_robots - 1 and i == drift_at:
                drift_from = rel.as_posix()
    return FleetEvents(robots, n_logs, robots[1], change_log, robots[-1], drift_from, "f_z",
                       drift_per_log, noise_std)
