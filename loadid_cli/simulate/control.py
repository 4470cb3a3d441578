"""The decentralised adaptive controller of the report (2.35–2.39, figure 2.3).

Per control step:

1. **Kinematic coordination (2.38):** the desired object twist is turned into the desired twist
   (and pose and acceleration) of every end-effector.
2. **Inverse object dynamics:** the net wrench that the arms must apply to the load, at the
   reference end-effector {1}, from the desired accelerations and the current estimate θ̂.
3. **Load distribution (2.35–2.37):** ``h^d = G⁺ h₀`` over the arms, external wrenches only,
   with the full wrench transforms of non-aligned frames in ``G``.
4. **Impedance control (2.39)** of every end-effector about its desired motion, with the
   distributed wrench as feed-forward.
5. **Adaptive law:** the library's :class:`~loadid_cli.estimators.recursive.OnlineRLS` is
   updated with the measured wrenches and feeds θ̂ to step 2 at the next step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import RotationSpline

from ..errors import DataFormatError
from ..estimators.recursive import OnlineRLS
from ..frames import skew, wrench_transform
from ..models import regressor
from ..types import OFFSET_AXES, PARAMETER_NAMES, offset_names
from .dynamics import axial, cross, orthonormalize
from .scenario import MotionSpec
from .trajectory import Trajectory

__all__ = [
    "DesiredMotion",
    "desired_motion",
    "desired_from_trajectory",
    "Gains",
    "Adaptation",
    "AdaptiveController",
    "estimator_parameter_names",
]


@dataclass(frozen=True)
class DesiredMotion:
    """The desired motion of the object frame {O} at the control times.

    {O} has its origin at the control point and the axes of {1} at the grasp. All vectors are
    in world axes.

    Attributes
    ----------
    t : ndarray, shape (T,)
    rotation : ndarray, shape (T, 3, 3)
        Desired rotation of {O} (and of {1}) to the world.
    position, velocity, acceleration : ndarray, shape (T, 3)
        Desired control point.
    angular_velocity, angular_acceleration : ndarray, shape (T, 3)
        ``ω^d`` and ``ω̇^d``.
    """

    t: np.ndarray
    rotation: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray


def _sample(sines, t: np.ndarray, start: float) -> tuple[np.ndarray, np.ndarray]:
    vals = [s.evaluate(t, start) for s in sines]
    return (np.stack([v[0] for v in vals], axis=1), np.stack([v[1] for v in vals], axis=1))


def desired_motion(
    motion: MotionSpec, t: np.ndarray, position0: np.ndarray, rotation0: np.ndarray,
    *, fast: bool = False,
) -> DesiredMotion:
    """Sample the desired twist and integrate the desired pose of {O}.

    Parameters
    ----------
    motion : MotionSpec
    t : ndarray, shape (T,)
        Equally spaced control times.
    position0 : ndarray, shape (3,)
        Control point at ``t[0]`` (world).
    rotation0 : ndarray, shape (3, 3)
        Rotation of {O} at ``t[0]``.
    fast : bool
        Form the rotation steps, chain them and project them onto SO(3) in a compiled kernel
        (:func:`loadid_cli.simulate.fast.rk4_rotations`, Newton–Schulz instead of the SVD):
        the same rotations to rounding.

    Notes
    -----
    The pose is integrated with the same fourth-order Runge–Kutta rule as the plant, using the
    analytic twist at the step's start, middle and end: Simpson's rule for the position, RK4 on
    ``Ṙ = S(ω^d) R`` for the rotation (projected onto SO(3)).
    """
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    v, a = _sample(motion.linear, t, motion.start)
    w, dw = _sample(motion.angular, t, motion.start)
    vm, _ = _sample(motion.linear, t + 0.5 * dt, motion.start)
    wm, _ = _sample(motion.angular, t + 0.5 * dt, motion.start)
    steps = dt / 6.0 * (v[:-1] + 4.0 * vm[:-1] + v[1:])
    pos = position0 + np.vstack([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    # Ṙ = S(ω) R is linear in R: one RK4 step is R_{k+1} = Φ_k R_k with the 3×3 matrix
    # Φ_k = I + h/6 (K1 + 2 K2 + 2 K3 + K4) built from S(ω) at the start, middle and end, so
    # all the steps are formed at once and only their product is sequential
    if fast:
        from .fast import rk4_rotations

        rot = rk4_rotations(w, wm[:-1], dt, rotation0)
    else:
        s0, sm, s1 = skew(w[:-1]), skew(wm[:-1]), skew(w[1:])
        eye = np.eye(3)
        k1 = s0
        k2 = sm @ (eye + 0.5 * dt * k1)
        k3 = sm @ (eye + 0.5 * dt * k2)
        k4 = s1 @ (eye + dt * k3)
        phi = eye + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        rot = np.empty((t.size, 3, 3))
        rot[0] = rotation0
        rk = np.asarray(rotation0, dtype=float)
        for k in range(t.size - 1):
            rk = phi[k] @ rk
            rot[k + 1] = rk
        rot = orthonormalize(rot)
    return DesiredMotion(
        t=t,
        rotation=rot,
        position=pos,
        velocity=v,
        acceleration=a,
        angular_velocity=w,
        angular_acceleration=dw,
    )


#: A control time past the trajectory's last by less than this (s) is rounding of k·Δt.
_END_TOLERANCE = 1e-9


def _linear(t_s: np.ndarray, x: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t, t_s, x[:, j]) for j in range(x.shape[1])], axis=1)


def desired_from_trajectory(traj: Trajectory, t: np.ndarray, point: np.ndarray) -> DesiredMotion:
    """The desired motion of the control point {O} at the control times ``t``.

    Parameters
    ----------
    traj : Trajectory
    t : ndarray, shape (K,)
        Control times from 0; ``t = 0`` is the trajectory's first sample ``traj.t[0]``.
    point : ndarray, shape (3,)
        The control point in {1} (:attr:`MotionSpec.point`).

    Returns
    -------
    DesiredMotion

    Notes
    -----
    Each quantity is interpolated with its derivative where the file gives it: the position
    by cubic Hermite splines through ``(p, v)``, the velocities by cubic Hermite splines
    through ``(v, a)`` and ``(ω, ω̇)``, the accelerations linearly, the orientation by
    :class:`scipy.spatial.transform.RotationSpline` (cubic in the rotation vector, continuous
    angular rate). At the file's own times the samples are reproduced exactly. The control
    point ``ρ = R r_O`` from the origin of {1} then moves with ``p + ρ``, ``v + ω × ρ`` and
    ``a + ω̇ × ρ + ω × (ω × ρ)`` (rigid-body kinematics).
    """
    # imported here: scipy.interpolate costs a third of a second to import, and only a run
    # that follows a trajectory needs it
    from scipy.interpolate import CubicHermiteSpline

    tq = np.asarray(t, dtype=float) + traj.t[0]
    if tq[-1] > traj.t[-1] + _END_TOLERANCE:
        raise DataFormatError(f"{traj.source}: the trajectory lasts {traj.duration:g} s; the "
                              f"run asks for {tq[-1] - traj.t[0]:g} s")
    tq = np.minimum(tq, traj.t[-1])
    pos = CubicHermiteSpline(traj.t, traj.position, traj.velocity, axis=0)(tq)
    vel = CubicHermiteSpline(traj.t, traj.velocity, traj.acceleration, axis=0)(tq)
    w = CubicHermiteSpline(traj.t, traj.angular_velocity, traj.angular_acceleration,
                           axis=0)(tq)
    acc = _linear(traj.t, traj.acceleration, tq)
    dw = _linear(traj.t, traj.angular_acceleration, tq)
    rot = RotationSpline(traj.t, traj.rotation)(tq).as_matrix()
    rho = rot @ np.asarray(point, dtype=float)
    return DesiredMotion(
        t=np.asarray(t, dtype=float),
        rotation=rot,
        position=pos + rho,
        velocity=vel + cross(w, rho),
        acceleration=acc + cross(dw, rho) + cross(w, cross(w, rho)),
        angular_velocity=w,
        angular_acceleration=dw,
    )


@dataclass(frozen=True)
class Gains:
    """Diagonal impedance ``M_i, D_i, K_i`` of every arm in its own axes, shape (N, 6)."""

    inertia: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray


def estimator_parameter_names(sensors: tuple[str, ...], model: str) -> tuple[str, ...]:
    """Names of the estimator's parameters: θ, then the lumped or per-sensor offsets."""
    if model == "net":
        return PARAMETER_NAMES + tuple(f"lumped/{a}" for a in OFFSET_AXES)
    return PARAMETER_NAMES + tuple(x for s in sensors for x in offset_names(s))


@dataclass(frozen=True)
class Adaptation:
    """The adaptive law's RLS: measurement model and settings.

    Attributes
    ----------
    model : {'net', 'stacked'}
        Measurement model of the RLS.
    forgetting : float
        Forgetting factor λ per control step.
    p0 : float
        Initial covariance ``p0 · I``.
    """

    model: str = "net"
    forgetting: float = 1.0
    p0: float = 1e2


#: indices of θ that fill the symmetric inertia matrix (I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)
_VECH = np.array([[4, 5, 6], [5, 7, 8], [6, 8, 9]])


class AdaptiveController:
    """Kinematic coordination, inverse dynamics, G⁺ load distribution, impedance, RLS.

    Parameters
    ----------
    sensors : tuple of str
        Arm names, the reference first.
    grasp_positions : ndarray, shape (N, 3)
        ``r_1i``: origin of arm i in {1} (m), the known grasp kinematics.
    grasp_rotations : ndarray, shape (N, 3, 3)
        ``R_1i``: from arm i's frame to {1}.
    point : ndarray, shape (3,)
        The control point of {O} in {1}.
    gains : Gains
    gravity : ndarray, shape (3,)
    theta_nominal : ndarray, shape (10,)
        The controller's nominal θ (about the origin of {1}, its axes).
    adaptation : Adaptation, optional
        Adapt θ̂ with RLS; without it θ̂ stays nominal.

    Notes
    -----
    **Inverse dynamics.** With the desired accelerations of {1} (from the desired object
    motion by (2.26)) in its axes, the net wrench that the arms must apply to the load at the
    origin of {1} is the regressor of the identification model, ``h₀ = φ(p̈₁^d, ω^d, ω̇^d, g) θ̂``
    (2.4): the estimate is used in the very parametrisation in which it is identified.

    **Load distribution.** ``G₁ = [X_11 … X_1N]`` maps the arm wrenches, each in its own sensor
    frame, to the net wrench at {1} with the full transforms ``X = [[R, 0], [S(r)R, R]]``
    (``frames.wrench_transform``). ``h^d = G₁⁺ h₀`` (2.37). Moving the reference point of ``G``
    (the report's geometric centre in (2.36)) multiplies ``G`` on the left by an invertible
    transform ``X``, and ``(X G)⁺ = G⁺ X⁻¹`` for a full-row-rank ``G``: the distribution does
    not depend on that point, so the estimated centre of mass is not needed for it.

    **Impedance (2.39).** Each end-effector has the closed-loop dynamics
    ``M_i (ẍ_i − ẍ_i^d) + D_i (ẋ_i − ẋ_i^d) + K_i (x_i − x_i^d) = h_i^d − h_i^load``, the
    force error between the distributed and the actual wrench on the load. It is realised by
    the control wrench ``u_i = M_i ẍ_i^d + D_i (ẋ_i^d − ẋ_i) + K_i e_i + h_i^d + ω_i × (J_i ω_i)``
    on a body of inertia ``M_i`` (the apparent inertia of an ideally impedance-controlled arm),
    with the orientation error ``e_i`` the axial vector of the skew part of ``R_i^d R_iᵀ``.
    """

    def __init__(
        self,
        sensors: tuple[str, ...],
        grasp_positions: np.ndarray,
        grasp_rotations: np.ndarray,
        point: np.ndarray,
        gains: Gains,
        gravity: np.ndarray,
        theta_nominal: np.ndarray,
        adaptation: Adaptation | None = None,
    ) -> None:
        self.sensors = tuple(sensors)
        self.n = len(sensors)
        self.gains = gains
        self.gravity = np.asarray(gravity, dtype=float)
        self.lever = np.asarray(grasp_positions, dtype=float) - np.asarray(point, dtype=float)
        self.grasp_rotations = np.asarray(grasp_rotations, dtype=float)
        self.transforms = wrench_transform(self.grasp_rotations, grasp_positions)  # X_1i
        self.grasp = np.concatenate(list(self.transforms), axis=1)  # G₁, (6, 6N)
        self.grasp_pinv = np.linalg.pinv(self.grasp)
        self.point = np.asarray(point, dtype=float)
        self.theta_nominal = np.asarray(theta_nominal, dtype=float).copy()
        self.model = "net" if adaptation is None else adaptation.model
        self.parameter_names = estimator_parameter_names(self.sensors, self.model)
        self.rls: OnlineRLS | None = None
        if adaptation is not None:
            theta0 = np.zeros(len(self.parameter_names))
            theta0[:10] = self.theta_nominal
            # the numpy recursion: the simulator's reference path; the compiled loop
            # (simulate/fast.py) has its own and only starts from this one's state
            self.rls = OnlineRLS(len(theta0), forgetting=adaptation.forgetting, theta0=theta0,
                                 p0=adaptation.p0, fast=False)
        self.theta = self.theta_nominal.copy()

    # -- kinematic coordination (2.38) --------------------------------------------------------
    def arm_targets(self, d: DesiredMotion, k: int) -> tuple[np.ndarray, ...]:
        """Desired pose, twist and acceleration of every end-effector at step ``k``.

        Returns ``p (N,3), R (N,3,3), v (N,3), w (3,), a (N,3), dw (3,)``, world axes.
        """
        rd = d.rotation[k]
        w, dw = d.angular_velocity[k], d.angular_acceleration[k]
        r = self.lever @ rd.T  # R^d r_i^O: lever arms from the control point
        p = d.position[k] + r
        v = d.velocity[k] + cross(w, r)  # Gᵀ ẋ^d (2.38)
        a = d.acceleration[k] + cross(dw, r) + cross(w, cross(w, r))  # (2.26)
        rot = rd @ self.grasp_rotations
        return p, rot, v, w, a, dw

    # -- inverse dynamics and load distribution (2.35–2.37) -----------------------------------
    def distributed_wrench(
        self, rot1: np.ndarray, a1: np.ndarray, w: np.ndarray, dw: np.ndarray
    ) -> np.ndarray:
        """``h^d = G₁⁺ φ(p̈₁^d, ω^d, ω̇^d, g) θ̂``, shape (N, 6), each in its sensor frame."""
        # φ θ̂ of (2.3)–(2.5) evaluated as Newton–Euler, without forming φ:
        # f = m a + ω̇ × mc + ω × (ω × mc),  n = I ω̇ + ω × (I ω) + mc × a,  a = p̈ − g
        th = self.theta
        acc = (a1 - self.gravity) @ rot1
        w1, dw1 = w @ rot1, dw @ rot1
        mc = th[1:4]
        inertia = th[_VECH]
        h0 = np.empty(6)
        h0[:3] = th[0] * acc + cross(dw1, mc) + cross(w1, cross(w1, mc))
        h0[3:] = inertia @ dw1 + cross(w1, inertia @ w1) + cross(mc, acc)
        return (self.grasp_pinv @ h0).reshape(self.n, 6)

    def command(
        self, d: DesiredMotion, k: int, rotations: np.ndarray, position: np.ndarray,
        velocity: np.ndarray, angular_velocity: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Control wrenches on the end-effectors at step ``k``.

        Parameters
        ----------
        d : DesiredMotion
        k : int
        rotations : ndarray, shape (N, 3, 3)
            Measured end-effector rotations.
        position, velocity, angular_velocity : ndarray, shape (N, 3)
            Measured end-effector origins and twists, world axes.

        Returns
        -------
        control : ndarray, shape (N, 6)
            ``u_i`` on each end-effector, world axes.
        desired : ndarray, shape (N, 6)
            The distributed wrench ``h_i^d`` in each sensor frame.
        """
        p_d, rot_d, v_d, w_d, a_d, dw_d = self.arm_targets(d, k)
        hd = self.distributed_wrench(rotations[0], a_d[0], w_d, dw_d)
        g = self.gains
        # orientation error: the axial vector of the skew part of R_i^d R_iᵀ, i.e. sin(θ)·axis
        # of the error rotation (the rotation vector to first order; a common choice in
        # impedance control, cf. Caccavale et al. 1999)
        e_rot = axial(rot_d @ rotations.transpose(0, 2, 1))
        # the diagonal gains act in the end-effector axes: rotate the errors there, weight
        # them, and rotate the sum back to world axes
        n = self.n
        vecs = np.empty((n, 3, 6))  # columns: lin acc, lin vel err, pos err, then angular
        vecs[:, :, 0] = a_d
        vecs[:, :, 1] = v_d - velocity
        vecs[:, :, 2] = p_d - position
        vecs[:, :, 3] = dw_d
        vecs[:, :, 4] = w_d - angular_velocity
        vecs[:, :, 5] = e_rot
        local = rotations.transpose(0, 2, 1) @ vecs  # (n, 3, 6) in end-effector axes
        lin = (local[:, :, 0] * g.inertia[:, :3] + local[:, :, 1] * g.damping[:, :3]
               + local[:, :, 2] * g.stiffness[:, :3] + hd[:, :3])
        ang = (local[:, :, 3] * g.inertia[:, 3:] + local[:, :, 4] * g.damping[:, 3:]
               + local[:, :, 5] * g.stiffness[:, 3:] + hd[:, 3:])
        u = (rotations @ np.stack([lin, ang], axis=2)).transpose(0, 2, 1).reshape(n, 6)
        # cancel the end-effector's own gyroscopic moment ω × (J ω), so that the closed loop
        # is exactly the linear impedance (2.39)
        jw = (rotations @ (g.inertia[:, 3:] * (angular_velocity[:, None, :] @ rotations)[:, 0])
              [:, :, None])[:, :, 0]
        u[:, 3:] += cross(angular_velocity, jw)
        return u, hd

    # -- adaptive law -------------------------------------------------------------------------
    def observe(
        self, wrench: np.ndarray, rot1: np.ndarray, a1: np.ndarray, w1: np.ndarray,
        dw1: np.ndarray,
    ) -> None:
        """Feed measured samples to the RLS and update θ̂.

        Parameters
        ----------
        wrench : ndarray, shape (K, N, 6)
            Measured wrenches (with offset and noise), each in its sensor frame, of ``K``
            consecutive samples (usually one).
        rot1 : ndarray, shape (K, 3, 3)
            Rotation of {1}.
        a1, w1, dw1 : ndarray, shape (K, 3)
            Acceleration, angular velocity and angular acceleration of {1}, world axes.

        Notes
        -----
        ``K`` samples go through :meth:`OnlineRLS.update_many`, which equals ``K`` calls of
        :meth:`OnlineRLS.update`; only the refresh of the θ̂ that the inverse dynamics use is
        then every ``K`` steps.
        """
        if self.rls is None:
            return
        def local(v: np.ndarray) -> np.ndarray:  # world → {1} axes, row by row
            return (v[:, None, :] @ rot1)[:, 0, :]

        phi0 = regressor(local(a1), local(w1), local(dw1),
                         local(np.broadcast_to(self.gravity, a1.shape)))
        k = phi0.shape[0]
        if self.model == "net":
            y = np.einsum("nij,knj->ki", self.transforms, wrench)
            eye = np.broadcast_to(np.eye(6), (k, 6, 6))
        else:
            y = wrench.reshape(k, -1)
            phi0 = self.grasp_pinv @ phi0
            eye = np.broadcast_to(np.eye(6 * self.n), (k, 6 * self.n, 6 * self.n))
        phi = np.concatenate([phi0, eye], axis=2)
        if k == 1:
            theta = self.rls.update(phi[0], y[0])
        else:
            theta = self.rls.update_many(phi, y)
        # a non-physical transient estimate (m ≤ 0) is not fed to the inverse dynamics
        if np.all(np.isfinite(theta[:10])) and theta[0] > 0:
            self.theta = theta[:10].copy()
