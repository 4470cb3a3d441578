"""Prescribed-motion simulation: a rigid load moved along a given twist, sensed by F/T sensors.

Where the closed-loop simulator integrates the dynamics under a controller, this generator
*prescribes* the motion: the angular velocity ω(t) and the linear velocity of the object
frame are sums of sinusoids, given in world or in body axes. The orientation is integrated
accurately, the poses, twists and accelerations of every sensor follow from rigid-body
kinematics, and the wrenches from the Newton–Euler equations at the centre of mass,
distributed over the sensors. The result is a :class:`~loadid_cli.types.Recording` and the
true parameters, which makes it the tool of choice for excitation studies (2.3.1): the
regressor sees exactly the motion that was asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from ..errors import ConfigError
from ..frames import wrench_transform
from ..models import INERTIA_INDEX, inertia_about_origin
from ..types import OFFSET_AXES, PARAMETER_NAMES, STANDARD_GRAVITY, Recording, SensorStream

__all__ = [
    "RigidLoad",
    "GraspPoint",
    "Sinusoids",
    "PrescribedMotion",
    "PrescribedTruth",
    "PrescribedResult",
    "simulate_prescribed",
]

AXES = ("world", "body")


@dataclass(frozen=True)
class RigidLoad:
    """The inertial properties of the load, in the object frame {o}.

    Attributes
    ----------
    mass : float
        Mass (kg).
    com : ndarray, shape (3,)
        Centre of mass in {o} (m).
    inertia : ndarray, shape (3, 3)
        Inertia about the centre of mass, {o} axes (kg·m²).
    """

    mass: float
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inertia: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "com", np.asarray(self.com, dtype=float).reshape(3))
        object.__setattr__(self, "inertia", np.asarray(self.inertia, dtype=float).reshape(3, 3))
        if not self.mass > 0:
            raise ConfigError(f"load mass must be positive, not {self.mass}")


@dataclass(frozen=True)
class GraspPoint:
    """Where a sensor holds the load: its frame's pose in the object frame {o}.

    Attributes
    ----------
    name : str
        Sensor name (column prefix).
    position : ndarray, shape (3,)
        Origin of the sensor frame in {o} (m).
    rotation : Rotation
        From the sensor frame to {o}.
    """

    name: str
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation: Rotation = field(default_factory=Rotation.identity)

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", np.asarray(self.position, dtype=float).reshape(3))


@dataclass(frozen=True)
class Sinusoids:
    """Three signals ``x_i(t) = bias_i + amplitude_i · sin(2π frequency_i t + phase_i)``.

    Attributes
    ----------
    amplitude : ndarray, shape (3,)
    frequency : ndarray, shape (3,)
        In Hz.
    phase : ndarray, shape (3,)
        In rad.
    bias : ndarray, shape (3,)
        A constant part.
    """

    amplitude: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frequency: np.ndarray = field(default_factory=lambda: np.zeros(3))
    phase: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bias: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        for name in ("amplitude", "frequency", "phase", "bias"):
            value = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (3,)).copy()
            object.__setattr__(self, name, value)

    def value(self, t: np.ndarray | float) -> np.ndarray:
        """The signals at the times ``t``, shape (T, 3) (or (3,) for a scalar)."""
        t = np.asarray(t, dtype=float)
        arg = 2 * np.pi * self.frequency * t[..., None] + self.phase
        return self.bias + self.amplitude * np.sin(arg)

    def rate(self, t: np.ndarray | float) -> np.ndarray:
        """Their time derivatives."""
        t = np.asarray(t, dtype=float)
        w = 2 * np.pi * self.frequency
        return self.amplitude * w * np.cos(w * t[..., None] + self.phase)

    def masked(self, keep: tuple[bool, bool, bool]) -> Sinusoids:
        """The same signals with the axes where ``keep`` is False set to zero."""
        k = np.asarray(keep, dtype=float)
        return Sinusoids(self.amplitude * k, self.frequency, self.phase, self.bias * k)


@dataclass(frozen=True)
class PrescribedMotion:
    """The motion of the object frame {o}.

    Attributes
    ----------
    angular : Sinusoids
        Angular velocity ω(t) of the load (rad/s).
    angular_axes : {'world', 'body'}
        Axes in which ``angular`` is given: fixed world axes, or the moving axes of {o}.
    linear : Sinusoids
        Linear velocity of the origin of {o} (m/s).
    linear_axes : {'world', 'body'}
        Axes in which ``linear`` is given.
    initial_rotation : Rotation
        Orientation of {o} at t = 0 (from {o} to the world).
    initial_position : ndarray, shape (3,)
        Origin of {o} at t = 0, world (m).
    """

    angular: Sinusoids = field(default_factory=Sinusoids)
    angular_axes: str = "world"
    linear: Sinusoids = field(default_factory=Sinusoids)
    linear_axes: str = "world"
    initial_rotation: Rotation = field(default_factory=Rotation.identity)
    initial_position: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        for name in ("angular_axes", "linear_axes"):
            if getattr(self, name) not in AXES:
                raise ConfigError(f"{name} must be one of {AXES}, not {getattr(self, name)!r}")
        object.__setattr__(
            self, "initial_position", np.asarray(self.initial_position, dtype=float).reshape(3)
        )


@dataclass(frozen=True)
class PrescribedTruth:
    """The true parameters of a prescribed-motion recording, as the models define them.

    Attributes
    ----------
    reference : str
        Reference sensor {1} (the first grasp point).
    theta : ndarray, shape (10,)
        ``(m, m c, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)``: first moments and inertia about
        the reference origin, reference axes (:data:`~loadid_cli.types.PARAMETER_NAMES`).
    mass : float
    com : ndarray, shape (3,)
        Centre of mass in the reference frame (m).
    inertia_com, inertia_origin : ndarray, shape (3, 3)
        About the centre of mass and about the reference origin, reference axes.
    offsets : dict of str to ndarray
        Sensor name → constant offset ``(f, n)`` added to its measured wrench.
    lumped_offset : ndarray, shape (6,)
        ``Σ X_1i h̄_i``, the offset of the net model.
    noise_std : float
        Deviation of the white noise added to every wrench component.
    """

    reference: str
    theta: np.ndarray
    mass: float
    com: np.ndarray
    inertia_com: np.ndarray
    inertia_origin: np.ndarray
    offsets: dict[str, np.ndarray]
    lumped_offset: np.ndarray
    noise_std: float

    def parameters(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        """True values of the model parameters ``names`` (θ, ``<sensor>/f_x``, ``lumped/…``)."""
        table = dict(zip(PARAMETER_NAMES, self.theta, strict=True))
        for owner, off in [*self.offsets.items(), ("lumped", self.lumped_offset)]:
            for axis, value in zip(OFFSET_AXES, off, strict=True):
                table[f"{owner}/{axis}"] = float(value)
        return np.array([table[n] for n in names])


@dataclass(frozen=True)
class PrescribedResult:
    """A simulated :class:`Recording` and its :class:`PrescribedTruth`."""

    recording: Recording
    truth: PrescribedTruth


def _scalar_terms(s: Sinusoids) -> tuple[tuple[float, float, float, float], ...]:
    """``(bias, amplitude, 2π frequency, phase)`` of each axis, as floats."""
    k = 2 * np.pi * s.frequency
    return tuple(zip(s.bias.tolist(), s.amplitude.tolist(), k.tolist(), s.phase.tolist(),
                     strict=True))


def _integrate(motion: PrescribedMotion, t: np.ndarray) -> tuple[Rotation, np.ndarray]:
    """Orientation and position of {o} at the times ``t`` (t[0] is the initial time)."""
    world = motion.angular_axes == "world"
    linear_body = motion.linear_axes == "body"
    # the sinusoids' constants as floats: the right-hand side is called some 10⁴ times per
    # log (DOP853 at a 1e-12 tolerance), and three-element numpy operations cost microseconds
    # each, so it is written out in scalar arithmetic
    ang = _scalar_terms(motion.angular)
    lin = _scalar_terms(motion.linear)

    def rhs(time: float, state: np.ndarray) -> np.ndarray:
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = state[:9].tolist()
        wx, wy, wz = (b + a * math.sin(k * time + p) for b, a, k, p in ang)
        if world:  # Ṙ = S(ω_w) R
            d_rot = (wy * r20 - wz * r10, wy * r21 - wz * r11, wy * r22 - wz * r12,
                     wz * r00 - wx * r20, wz * r01 - wx * r21, wz * r02 - wx * r22,
                     wx * r10 - wy * r00, wx * r11 - wy * r01, wx * r12 - wy * r02)
        else:  # Ṙ = R S(ω_b)
            d_rot = (r01 * wz - r02 * wy, r02 * wx - r00 * wz, r00 * wy - r01 * wx,
                     r11 * wz - r12 * wy, r12 * wx - r10 * wz, r10 * wy - r11 * wx,
                     r21 * wz - r22 * wy, r22 * wx - r20 * wz, r20 * wy - r21 * wx)
        vx, vy, vz = (b + a * math.sin(k * time + p) for b, a, k, p in lin)
        if linear_body:
            vx, vy, vz = (r00 * vx + r01 * vy + r02 * vz, r10 * vx + r11 * vy + r12 * vz,
                          r20 * vx + r21 * vy + r22 * vz)
        return np.array((*d_rot, vx, vy, vz))

    y0 = np.concatenate([motion.initial_rotation.as_matrix().ravel(), motion.initial_position])
    if t.size == 1:
        return Rotation.from_matrix(y0[None, :9].reshape(1, 3, 3)), y0[None, 9:]
    sol = solve_ivp(rhs, (t[0], t[-1]), y0, method="DOP853", t_eval=t, rtol=1e-12,
                    atol=1e-12)
    if not sol.success:  # pragma: no cover - smooth right-hand side
        raise RuntimeError(f"orientation integration failed: {sol.message}")
    # Rotation.from_matrix projects the integrated matrices onto SO(3) (their drift from it
    # is of the order of the tolerance)
    return Rotation.from_matrix(sol.y[:9].T.reshape(-1, 3, 3)), sol.y[9:].T


def _offsets_array(offsets, names: list[str]) -> np.ndarray:
    n = len(names)
    if offsets is None:
        return np.zeros((n, 6))
    if isinstance(offsets, dict):
        return np.array([np.broadcast_to(np.asarray(offsets.get(s, 0.0), float), (6,))
                         for s in names])
    return np.broadcast_to(np.asarray(offsets, dtype=float), (n, 6)).copy()


def simulate_prescribed(  # noqa: PLR0913 - keyword-only settings with defaults, one per
    # physical effect (gravity, noise, offsets, internal wrench) that study.py and the tests
    # pass by name; a settings object would only move them
    load: RigidLoad,
    grasp: list[GraspPoint] | tuple[GraspPoint, ...],
    motion: PrescribedMotion,
    *,
    duration: float,
    rate: float,
    gravity: np.ndarray | None = None,
    noise_std: float = 0.0,
    offsets: float | np.ndarray | dict[str, np.ndarray] | None = None,
    internal_wrench: np.ndarray | None = None,
    seed: int | np.random.Generator | None = 0,
    source: str = "<prescribed>",
) -> PrescribedResult:
    """Simulate the sensors of a load moved along a prescribed twist.

    Parameters
    ----------
    load : RigidLoad
    grasp : sequence of GraspPoint
        The sensors; the first one is the reference {1}.
    motion : PrescribedMotion
    duration : float
        Length of the log (s); samples at ``k / rate`` for ``0 <= k/rate <= duration``.
    rate : float
        Sampling rate (Hz).
    gravity : ndarray, shape (3,), optional
        World gravity (default (0, 0, −9.81) m/s²).
    noise_std : float
        Deviation of the white Gaussian noise added to every wrench component (N, N·m); the
        report's variance 0.005 is ``noise_std = sqrt(0.005)``.
    offsets : float, array (6,) or (N, 6), or dict, optional
        Constant offsets ``h̄_i`` added to the measured wrenches (2.7).
    internal_wrench : ndarray, shape (6N,), optional
        A constant squeezing wrench; only its part in the null space of the grasp matrix is
        kept, so it does not change the net wrench.
    seed : int or Generator
        For the noise.
    source : str
        Name of the recording, for messages.

    Returns
    -------
    PrescribedResult

    Notes
    -----
    With ``R`` the orientation of {o}, the orientation is integrated from
    ``Ṙ = S(ω_w) R`` (world axes) or ``Ṙ = R S(ω_b)`` (body axes) as a 3×3 matrix by an
    8th-order Runge–Kutta method (tolerance 1e-12), then projected onto SO(3) by
    ``Rotation.from_matrix``. The angular acceleration in world axes is
    ``ω̇_w`` or ``R ω̇_b`` (the term ``ω_w × R ω_b`` vanishes). A point at ``ρ = R r`` from the
    origin has ``v = v_o + ω × ρ`` and ``a = a_o + ω̇ × ρ + ω × (ω × ρ)``; for body-axis linear
    velocity ``a_o = ω × v_o + R v̇_b``.

    Newton–Euler at the centre of mass (world axes) gives the net wrench applied to the load
    (2.1)::

        F = m (a_c − g),   N_c = I_w ω̇ + ω × (I_w ω),   I_w = R I_c Rᵀ

    It is moved to the reference sensor {1}, ``w_1 = (R_1ᵀ F, R_1ᵀ (N_c + (c − p_1) × F))``,
    and distributed as ``h = G₁⁺ w_1`` with the grasp matrix ``G₁ = [X_11 … X_1N]`` of the
    exact relative poses: the minimum-norm distribution, which has no internal wrench and is
    the assumption of the stacked model (2.11). ``internal_wrench`` adds a constant
    ``(I − G₁⁺G₁) h_int``.
    """
    if not (duration > 0 and rate > 0):
        raise ConfigError(f"duration and rate must be positive, not {duration!r} s and "
                          f"{rate!r} Hz")
    grasp = list(grasp)
    if not grasp:
        raise ConfigError("at least one grasp point is needed")
    names = [gp.name for gp in grasp]
    if len(set(names)) != len(names):
        raise ConfigError(f"sensor names must be unique, not {names}")
    g_w = STANDARD_GRAVITY.copy() if gravity is None else np.asarray(gravity, float).reshape(3)
    n = int(np.floor(duration * rate + 1e-9)) + 1
    t = np.arange(n) / rate
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)

    rot_o, pos_o = _integrate(motion, t)
    r_o = rot_o.as_matrix()

    # twist of {o} in world axes
    if motion.angular_axes == "world":
        w = motion.angular.value(t)
        dw = motion.angular.rate(t)
    else:
        w = rot_o.apply(motion.angular.value(t))
        dw = rot_o.apply(motion.angular.rate(t))
    if motion.linear_axes == "world":
        v_o = motion.linear.value(t)
        a_o = motion.linear.rate(t)
    else:
        v_o = rot_o.apply(motion.linear.value(t))
        a_o = np.cross(w, v_o) + rot_o.apply(motion.linear.rate(t))

    def point(r_local: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rho = rot_o.apply(r_local)
        p = pos_o + rho
        v = v_o + np.cross(w, rho)
        a = a_o + np.cross(dw, rho) + np.cross(w, np.cross(w, rho))
        return p, v, a

    # Newton–Euler at the centre of mass, world axes (2.1)
    p_c, _, a_c = point(load.com)
    force = load.mass * (a_c - g_w)
    i_w = r_o @ load.inertia @ r_o.transpose(0, 2, 1)
    moment_c = np.einsum("tij,tj->ti", i_w, dw) + np.cross(w, np.einsum("tij,tj->ti", i_w, w))

    # the sensors: poses, twists, and the exact constant grasp geometry relative to {1}
    rot_s = [rot_o * gp.rotation for gp in grasp]
    kin_s = [point(gp.position) for gp in grasp]
    ref = grasp[0]
    rel_rot = np.array([(ref.rotation.inv() * gp.rotation).as_matrix() for gp in grasp])
    rel_pos = np.array([ref.rotation.inv().apply(gp.position - ref.position) for gp in grasp])
    g1 = np.concatenate(list(wrench_transform(rel_rot, rel_pos)), axis=1)
    g1_pinv = np.linalg.pinv(g1)

    inv1 = rot_s[0].inv()
    p1 = kin_s[0][0]
    w1 = np.hstack([inv1.apply(force), inv1.apply(moment_c + np.cross(p_c - p1, force))])
    h = w1 @ g1_pinv.T  # (T, 6N)
    if internal_wrench is not None:
        hint = np.asarray(internal_wrench, dtype=float).reshape(6 * len(grasp))
        h = h + (np.eye(6 * len(grasp)) - g1_pinv @ g1) @ hint

    offs = _offsets_array(offsets, names)
    sensors = []
    for k, (gp, rot, (p, v, a)) in enumerate(zip(grasp, rot_s, kin_s, strict=True)):
        wrench = h[:, 6 * k : 6 * k + 6] + offs[k]
        if noise_std > 0:
            wrench = wrench + rng.normal(0.0, noise_std, size=wrench.shape)
        sensors.append(SensorStream(
            name=gp.name, force=wrench[:, :3], torque=wrench[:, 3:], position=p,
            rotation=rot, linear_velocity=v, angular_velocity=w.copy(),
            linear_acceleration=a, angular_acceleration=dw.copy(),
        ))
    recording = Recording(t=t, sensors=tuple(sensors), reference=names[0], gravity=g_w,
                          source=source)

    # truth in the reference frame {1}
    r1 = ref.rotation.inv()
    com1 = r1.apply(load.com - ref.position)
    rm = r1.as_matrix()
    ic1 = rm @ load.inertia @ rm.T
    io1 = inertia_about_origin(load.mass, com1, ic1)
    theta = np.concatenate([[load.mass], load.mass * com1,
                            [io1[i, j] for i, j in INERTIA_INDEX]])
    truth = PrescribedTruth(
        reference=names[0], theta=theta, mass=float(load.mass), com=com1, inertia_com=ic1,
        inertia_origin=io1, offsets={s: offs[k].copy() for k, s in enumerate(names)},
        lumped_offset=g1 @ offs.reshape(-1), noise_std=float(noise_std),
    )
    return PrescribedResult(recording=recording, truth=truth)
