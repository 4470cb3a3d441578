"""Where an excitation design starts: a simulator scenario, or a recorded log.

A scenario gives the grasp, the sensor noise, the load (the nominal load by default), the
log rate and the scenario's own motion (the reference to beat). A log gives the sensors'
relative poses (measured as ``loadid estimate`` measures them), the noise level of every
wrench axis (third differences, as the estimator's weights), the rate and its motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..estimators.core import channel_noise
from ..frames import grasp_geometry, reference_kinematics
from ..types import Recording
from .fourier import MotionSamples
from .predict import ExcitationError

__all__ = [
    "Limits",
    "LIMIT_NAMES",
    "motion_usage",
    "scenario_motion",
    "recording_motion",
    "recording_noise",
    "setup_from_scenario",
    "setup_from_recording",
]

#: Names of the limits, as in plan.json and the CLI options.
LIMIT_NAMES = ("angle", "omega", "alpha", "displacement", "velocity", "acceleration")


@dataclass(frozen=True)
class Limits:
    """Limits on the motion of the load frame {1}.

    Attributes
    ----------
    angle : ndarray, shape (3,)
        Largest angle swept about each world axis: ``|r_i(t)|`` of the rotation vector of
        ``R(t) R(0)ᵀ`` (rad). Zero keeps the axis still.
    omega, alpha : float
        Largest ``|ω|`` (rad/s) and ``|ω̇|`` (rad/s²); inf for none.
    displacement : ndarray, shape (3,)
        Largest ``|p_i(t) − p_i(0)|`` of the origin of {1} per world axis (m).
    velocity, acceleration : float
        Largest ``|v|`` (m/s) and ``|a|`` (m/s²) of the origin of {1}.
    """

    angle: np.ndarray
    omega: float
    alpha: float
    displacement: np.ndarray
    velocity: float
    acceleration: float

    def __post_init__(self) -> None:
        for name in ("angle", "displacement"):
            v = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (3,)).copy()
            if not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ExcitationError(f"limit {name}: expected 3 finite values >= 0, not "
                                      f"{v.tolist()}")
            object.__setattr__(self, name, v)
        for name in ("omega", "alpha", "velocity", "acceleration"):
            v = float(getattr(self, name))
            if np.isnan(v) or v < 0:
                raise ExcitationError(f"limit {name}: expected a value >= 0, not {v}")
            object.__setattr__(self, name, v)
        if not np.any(self.angle > 0) and not np.any(self.displacement > 0):
            raise ExcitationError("limits: every angle and displacement is zero; nothing can "
                                  "move")
        if np.any(self.angle > 0) and min(self.omega, self.alpha) <= 0:
            raise ExcitationError("limits: an angle may move but omega or alpha is zero")
        if np.any(self.displacement > 0) and min(self.velocity, self.acceleration) <= 0:
            raise ExcitationError("limits: a displacement may move but velocity or "
                                  "acceleration is zero")

    @classmethod
    def reached(cls, motion: MotionSamples) -> Limits:
        """The amplitudes and rates that ``motion`` reaches (its own limits)."""
        u = motion_usage(motion)
        return cls(angle=u["angle"], omega=u["omega"], alpha=u["alpha"],
                   displacement=u["displacement"], velocity=u["velocity"],
                   acceleration=u["acceleration"])

    def replace(self, **changes: object) -> Limits:
        """A copy with some limits changed (``None`` values are ignored)."""
        kw = {k: getattr(self, k) for k in LIMIT_NAMES}
        kw.update({k: v for k, v in changes.items() if v is not None})
        return Limits(**kw)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in LIMIT_NAMES}

    def usage(self, motion: MotionSamples) -> dict[str, float]:
        """Largest value over the samples divided by the limit (≤ 1 within the limits)."""
        u = motion_usage(motion)
        out = {}
        for k in LIMIT_NAMES:
            lim = np.asarray(getattr(self, k), dtype=float)
            val = np.asarray(u[k], dtype=float)
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(lim > 0, val / np.where(lim > 0, lim, 1.0),
                             np.where(val > 0, np.inf, 0.0))
            out[k] = float(np.max(r))
        return out


def motion_usage(motion: MotionSamples) -> dict[str, np.ndarray | float]:
    """The largest angle and displacement per axis and the largest rates of a motion."""
    return {
        "angle": np.max(np.abs(motion.rotvec), axis=0),
        "omega": float(np.max(np.linalg.norm(motion.angular_velocity, axis=1))),
        "alpha": float(np.max(np.linalg.norm(motion.angular_acceleration, axis=1))),
        "displacement": np.max(np.abs(motion.displacement), axis=0),
        "velocity": float(np.max(np.linalg.norm(motion.velocity, axis=1))),
        "acceleration": float(np.max(np.linalg.norm(motion.acceleration, axis=1))),
    }


def _samples(t, position, rotation, velocity, acceleration, omega, alpha) -> MotionSamples:
    rel = Rotation.from_matrix(rotation) * Rotation.from_matrix(rotation[0]).inv()
    return MotionSamples(t=t, position=position, rotation=rotation, velocity=velocity,
                         acceleration=acceleration, angular_velocity=omega,
                         angular_acceleration=alpha, rotvec=rel.as_rotvec())


def scenario_motion(scenario, rate: float | None = None) -> MotionSamples:
    """The desired motion of {1} in a simulator scenario, at its log rate.

    Notes
    -----
    The scenario prescribes the twist of a control point ``o`` (at ``point`` in {1}) and the
    angular velocity of the load; {1}'s origin is at ``ρ = −R point`` from it:
    ``v₁ = v_o + ω × ρ``, ``a₁ = a_o + ω̇ × ρ + ω × (ω × ρ)``.
    """
    from ..simulate.control import desired_motion

    rate = scenario.output.rate if rate is None else rate
    n = int(round(scenario.duration * rate)) + 1
    t = np.arange(n) / rate
    r0 = scenario.initial_rotation
    point = scenario.motion.point
    d = desired_motion(scenario.motion, t, scenario.initial_position + r0 @ point, r0)
    rho = -d.rotation @ point
    w, dw = d.angular_velocity, d.angular_acceleration
    return _samples(t, d.position + rho, d.rotation, d.velocity + np.cross(w, rho),
                    d.acceleration + np.cross(dw, rho) + np.cross(w, np.cross(w, rho)), w, dw)


def recording_motion(recording: Recording) -> MotionSamples:
    """The motion of the reference sensor frame in a log (accelerations derived if absent)."""
    ref = recording.reference_stream
    kin = reference_kinematics(recording)
    rot = ref.rotation.as_matrix()
    acc = np.einsum("tij,tj->ti", rot, kin.acceleration)
    dw = np.einsum("tij,tj->ti", rot, kin.angular_acceleration)
    return _samples(recording.t - recording.t[0], ref.position, rot, ref.linear_velocity,
                    acc, ref.angular_velocity, dw)


def recording_noise(recording: Recording) -> tuple[tuple[str, ...], np.ndarray, np.ndarray,
                                                    np.ndarray]:
    """Sensor names (reference first), relative poses and noise deviations of a log.

    Returns
    -------
    names : tuple of str
    positions, rotations : ndarray, shapes (N, 3), (N, 3, 3)
        ``r_1i``, ``R_1i`` measured as the estimator measures them (mean over the log).
    noise_std : ndarray, shape (N, 6)
        Noise deviation of every wrench axis, from third differences (the estimator's
        weights).
    """
    grasp = grasp_geometry(recording)
    noise = np.array([channel_noise(recording.sensor(n).wrench) for n in grasp.names])
    return grasp.names, grasp.positions, grasp.rotations, noise


def setup_from_scenario(scenario, theta: np.ndarray | None = None, *, kind: str | None = None,
                        offsets: bool = True, rate: float | None = None):
    """An :class:`~loadid_cli.excite.predict.ExcitationSetup` from a simulator scenario.

    The grasp, the noise, gravity, the rest pose and the log rate are the scenario's; the
    nominal load is the scenario's load unless ``theta`` is given.
    """
    from ..simulate.engine import true_theta
    from .predict import make_setup

    arms = scenario.arms
    return make_setup(
        scenario.arm_names, np.array([a.position for a in arms]),
        np.array([a.rotation for a in arms]), np.array([a.noise_std for a in arms]),
        true_theta(scenario) if theta is None else theta, kind=kind, offsets=offsets,
        gravity=scenario.gravity, pose0=(scenario.initial_position, scenario.initial_rotation),
        rate=scenario.output.rate if rate is None else rate, source=scenario.name,
    )


def setup_from_recording(recording: Recording, theta: np.ndarray, *, kind: str | None = None,
                         offsets: bool = True, rate: float | None = None):
    """An :class:`~loadid_cli.excite.predict.ExcitationSetup` from a log.

    The sensors' relative poses and noise come from the log (:func:`recording_noise`), the
    rest pose is the reference sensor's first pose, the rate the log's median rate.
    """
    from .predict import make_setup

    names, pos, rots, noise = recording_noise(recording)
    ref = recording.reference_stream
    dt = float(np.median(np.diff(recording.t))) if recording.n_samples > 1 else 0.01
    return make_setup(
        names, pos, rots, noise, theta, kind=kind, offsets=offsets, gravity=recording.gravity,
        pose0=(ref.position[0], ref.rotation[0].as_matrix()),
        rate=1.0 / dt if rate is None else rate, source=recording.source,
    )
