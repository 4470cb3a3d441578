"""Small frozen containers passed between the modules of loadid.

All arrays are SI: seconds, metres, radians, newtons. Vectors of a sensor's pose and twist are
expressed in the world frame (the readers convert); wrenches are expressed in the sensor's own
frame and are the wrench that the sensor applies to the load (the readers flip the sign of
"on-sensor" devices).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from .errors import OptionError

if TYPE_CHECKING:  # an annotation only: importing scipy.spatial costs every command ~0.3 s
    from scipy.spatial.transform import Rotation

__all__ = [
    "PARAMETER_NAMES",
    "OFFSET_AXES",
    "STANDARD_GRAVITY",
    "GRAVITY_LIMIT",
    "SensorStream",
    "Recording",
    "offset_names",
]

#: The inertial parameter vector theta (2.6), done right: first moments m*c, not c.
PARAMETER_NAMES: tuple[str, ...] = (
    "m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_xz", "I_yy", "I_yz", "I_zz",
)
#: Offset component names, as in ``<sensor>/f_x``.
OFFSET_AXES: tuple[str, ...] = ("f_x", "f_y", "f_z", "t_x", "t_y", "t_z")
#: Gravity in the world frame when a log does not give it (m/s²): 9.81 down the world z axis.
#: Every reader and the simulator take their default from here.
STANDARD_GRAVITY = np.array([0.0, 0.0, -9.81])
#: Largest accepted norm of a given gravity (m/s²), from an option or a mapping file: far above
#: any planet's (Jupiter: 24.8), far below the values whose squares overflow in the regressor.
GRAVITY_LIMIT = 1e3


def offset_names(sensor: str) -> tuple[str, ...]:
    """Names of the six offset parameters of one sensor (``arm1/f_x`` ... ``arm1/t_z``)."""
    return tuple(f"{sensor}/{axis}" for axis in OFFSET_AXES)


@dataclass(frozen=True)
class SensorStream:
    """One F/T sensor and the pose and twist of its frame, sampled on the recording's time base.

    Attributes
    ----------
    name : str
        Sensor name, the column or topic prefix (``arm1``).
    force, torque : ndarray, shape (T, 3)
        Wrench applied by the sensor to the load, in the sensor frame (N, N·m).
    position : ndarray, shape (T, 3)
        Origin of the sensor frame in the world frame (m).
    rotation : scipy.spatial.transform.Rotation
        ``T`` rotations from the sensor frame to the world frame.
    linear_velocity, angular_velocity : ndarray, shape (T, 3)
        Twist of the sensor-frame origin, world axes (m/s, rad/s).
    linear_acceleration, angular_acceleration : ndarray, shape (T, 3) or None
        Accelerations of the sensor-frame origin, world axes, when the log has them.
    """

    name: str
    force: np.ndarray
    torque: np.ndarray
    position: np.ndarray
    rotation: Rotation
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray | None = None
    angular_acceleration: np.ndarray | None = None

    @property
    def wrench(self) -> np.ndarray:
        """The stacked wrench ``(f, n)``, shape (T, 6)."""
        return np.hstack([self.force, self.torque])

    def take(self, index: np.ndarray | slice) -> SensorStream:
        """The same stream restricted to the samples ``index``."""
        def cut(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[index]

        return SensorStream(
            name=self.name,
            force=self.force[index],
            torque=self.torque[index],
            position=self.position[index],
            rotation=self.rotation[index],
            linear_velocity=self.linear_velocity[index],
            angular_velocity=self.angular_velocity[index],
            linear_acceleration=cut(self.linear_acceleration),
            angular_acceleration=cut(self.angular_acceleration),
        )


@dataclass(frozen=True)
class Recording:
    """A time-aligned log of one or several sensors holding one rigid load.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Strictly increasing sample times (s).
    sensors : tuple of SensorStream
        The sensors, in file order.
    reference : str
        Name of the reference sensor {1}; the parameters are expressed in its frame.
    gravity : ndarray, shape (3,)
        Gravity in the world frame (m/s²).
    source : str
        Where the data came from (a path), for messages.
    extras : dict of str to ndarray
        Other columns of the log (desired object twist, controller estimate, ...), ignored by
        the estimators.
    warnings : tuple of str
        Problems found while reading (gaps, slips) that do not stop an estimate.
    streams : tuple of dict
        Per-stream metadata (name, type, count, rate) for reports and ``inspect``.
    """

    t: np.ndarray
    sensors: tuple[SensorStream, ...]
    reference: str
    gravity: np.ndarray = field(default_factory=lambda: STANDARD_GRAVITY.copy())
    source: str = "<memory>"
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    streams: tuple[dict, ...] = ()

    def __post_init__(self) -> None:
        names = [s.name for s in self.sensors]
        if self.reference not in names:
            raise OptionError(f"reference sensor {self.reference!r} is not one of the sensors "
                              f"{names}")

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def sensor_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.sensors)

    def sensor(self, name: str) -> SensorStream:
        """The stream of the sensor called ``name``."""
        for s in self.sensors:
            if s.name == name:
                return s
        raise KeyError(name)

    @property
    def reference_stream(self) -> SensorStream:
        return self.sensor(self.reference)

    def ordered_sensors(self) -> tuple[SensorStream, ...]:
        """The sensors with the reference first, the others in file order."""
        ref = self.reference_stream
        return (ref,) + tuple(s for s in self.sensors if s.name != self.reference)

    def take(self, index: np.ndarray | slice) -> Recording:
        """The recording restricted to the samples ``index`` (extras too)."""
        return replace(
            self,
            t=self.t[index],
            sensors=tuple(s.take(index) for s in self.sensors),
            extras={k: v[index] for k, v in self.extras.items()},
        )

    def with_reference(self, name: str) -> Recording:
        """The same recording with the sensor ``name`` as the reference {1}.

        Raises
        ------
        OptionError
            When ``name`` is not one of the sensors.
        """
        return replace(self, reference=name)
