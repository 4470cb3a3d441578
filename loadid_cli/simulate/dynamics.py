"""Constrained multi-body dynamics of N end-effectors rigidly grasping one load (2.24–2.34).

The bodies are the load (body 0, described at its centre of mass) and the N end-effectors
(bodies 1…N, described at their frame origins). Every body has its own state: position,
rotation matrix (body axes to world axes), linear velocity and angular velocity, all in world
axes. The rigid grasps are 6N constraints between them; the constraint wrenches that keep them
satisfied are the interaction wrenches that the F/T sensors measure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..frames import skew

__all__ = [
    "MultiBody",
    "BodyState",
    "Evaluation",
    "ConstrainedDynamics",
    "cross",
    "axial",
    "orthonormalize",
]

# Levi-Civita symbol ε_ijk, for the axial vector of a batch of matrices
_EPS = np.zeros((3, 3, 3))
_EPS[0, 1, 2] = _EPS[1, 2, 0] = _EPS[2, 0, 1] = 1.0
_EPS[0, 2, 1] = _EPS[2, 1, 0] = _EPS[1, 0, 2] = -1.0


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b = S(a) b`` row by row for (n, 3) or (3,) arrays (broadcasting).

    Written with :func:`loadid_cli.frames.skew`: ``numpy.cross`` costs several times more on
    the tiny arrays of one control step.
    """
    return (skew(a) @ np.asarray(b)[..., None])[..., 0]


def axial(m: np.ndarray) -> np.ndarray:
    """The axial vector of the skew part of each 3×3 matrix: ``vee((M − Mᵀ)/2)``, (n, 3).

    For a rotation matrix it is ``sin(θ)·axis``: the rotation vector to first order.
    """
    return -0.5 * np.einsum("ijk,njk->ni", _EPS, m)


def orthonormalize(rot: np.ndarray) -> np.ndarray:
    """The nearest rotation matrices (polar factor ``U Vᵀ`` of the SVD), shape (..., 3, 3)."""
    u, _, vt = np.linalg.svd(rot)
    return u @ vt


@dataclass(frozen=True)
class MultiBody:
    """Masses and grasp geometry of the load and the end-effectors.

    Attributes
    ----------
    mass : float
        Load mass (kg).
    inertia : ndarray, shape (3, 3)
        Load inertia about its centre of mass in the load's body axes (kg·m²).
    grasp_positions : ndarray, shape (N, 3)
        ``r_i⁰``: origin of end-effector i from the centre of mass, load axes (2.24).
    grasp_rotations : ndarray, shape (N, 3, 3)
        ``R_0i``: from end-effector i's frame to the load's axes (constant for a rigid grasp).
    ee_mass, ee_inertia : ndarray, shape (N, 3)
        Diagonal translational (kg) and rotational (kg·m²) inertia ``M_i`` of each
        end-effector, in its own axes.
    gravity : ndarray, shape (3,)
        World gravity (m/s²). It acts on the load only: the robots compensate the gravity of
        their own links and end-effectors.
    baumgarte : float
        Rate α (1/s) of the constraint stabilisation (0 disables it).
    """

    mass: float
    inertia: np.ndarray
    grasp_positions: np.ndarray
    grasp_rotations: np.ndarray
    ee_mass: np.ndarray
    ee_inertia: np.ndarray
    gravity: np.ndarray
    baumgarte: float

    @property
    def n_arms(self) -> int:
        return int(self.grasp_positions.shape[0])


@dataclass
class BodyState:
    """Positions ``p``, rotations ``R``, velocities ``v`` and ``w`` of all bodies.

    Arrays of shape (N+1, 3) or (N+1, 3, 3), world axes, body 0 the load's centre of mass;
    ``R`` maps body axes to world axes.
    """

    p: np.ndarray
    R: np.ndarray
    v: np.ndarray
    w: np.ndarray


@dataclass
class Evaluation:
    """The dynamics at one state and one control input.

    Attributes
    ----------
    linear_acceleration, angular_acceleration : ndarray, shape (N+1, 3)
        Constrained accelerations of the body points, world axes.
    load_wrench : ndarray, shape (N, 6)
        Wrench ``(f, n)`` that end-effector i applies to the load, at its origin, world axes.
    position_drift, angle_drift : ndarray, shape (N, 3)
        Constraint violation of each grasp: offset of the end-effector origin from its grasp
        point on the load (m) and the axial vector of its relative rotation error (rad).
    """

    linear_acceleration: np.ndarray
    angular_acceleration: np.ndarray
    load_wrench: np.ndarray
    position_drift: np.ndarray
    angle_drift: np.ndarray

    @property
    def position_error(self) -> np.ndarray:
        """Distance of each end-effector origin from its grasp point (m), shape (N,)."""
        return np.linalg.norm(self.position_drift, axis=1)

    @property
    def angle_error(self) -> np.ndarray:
        """Angle of each grasp's rotation error, to first order (rad), shape (N,)."""
        return np.linalg.norm(self.angle_drift, axis=1)


class ConstrainedDynamics:
    """Accelerations and interaction wrenches of the grasped system (2.28–2.34).

    Parameters
    ----------
    body : MultiBody

    Notes
    -----
    The generalised acceleration ``ẍ = (p̈₀, ω̇₀, p̈₁, ω̇₁, …)`` (2.27) obeys the unconstrained
    dynamics (2.31–2.33) ``M ẍ = h^Σ + h`` with ``h^Σ`` the applied wrenches (gravity and the
    gyroscopic term ``−ω × (I ω)`` on the load, the control wrenches minus the gyroscopic
    terms on the end-effectors) and ``h`` the interaction wrenches. Differentiating the grasp
    constraints ``p_i = p₀ + R₀ r_i⁰`` and ``R_i = R₀ R_0i`` twice gives (2.26), ``A ẍ = b``
    with, for each arm (2.29–2.30)::

        [-I  S(r_i)  I  0] ẍ = ω₀ × (ω₀ × r_i)
        [ 0   -I     0  I] ẍ = 0

    The interaction wrenches of (2.34), ``h = P (b − A M⁻¹ h^Σ)`` with
    ``P = M^½ (A M^-½)⁺``, equal ``Aᵀ λ`` with ``λ = (A M⁻¹ Aᵀ)⁻¹ (b − A M⁻¹ h^Σ)`` when the
    constraints are independent (Udwadia–Kalaba [1]_): ``M^½ (A M^-½)⁺ =
    M^½ M^-½ Aᵀ (A M⁻¹ Aᵀ)⁻¹``. For a star of grasps around one load this 6N×6N system
    reduces to a 6×6 one for the load's acceleration (see :meth:`evaluate`). ``Aᵀλ`` gives
    end-effector i the wrench ``λ_i`` and the load ``−λ_i`` at the same point, so Newton's
    third law holds exactly and ``−λ_i`` is what the sensor of arm i applies to the load.

    **Drift.** Integrating ``A ẍ = b`` lets the position-level constraints drift. ``b`` is
    replaced by ``b − 2α ċ − α² c`` (Baumgarte [2]_) with ``c`` the position and orientation
    error and ``ċ`` the velocity error of each grasp, so a violation decays critically damped
    at the rate α instead of growing.

    References
    ----------
    .. [1] F. E. Udwadia, R. E. Kalaba, "A new perspective on constrained motion", Proc. R.
       Soc. Lond. A 439, 1992.
    .. [2] J. Baumgarte, "Stabilization of constraints and integrals of motion in dynamical
       systems", Comput. Methods Appl. Mech. Eng. 1, 1972.
    """

    def __init__(self, body: MultiBody) -> None:
        self.body = body
        n = body.n_arms
        self._n = n
        self._inertia = np.asarray(body.inertia, dtype=float)
        self._mass = float(body.mass)
        self._grasp_pos = np.asarray(body.grasp_positions, dtype=float)
        self._grasp_rot = np.asarray(body.grasp_rotations, dtype=float)
        self._grasp_rot_t = self._grasp_rot.transpose(0, 2, 1)
        self._gravity = np.asarray(body.gravity, dtype=float)
        # Everything below is constant in the load's axes. M_i of each end-effector in the
        # load's axes, at its grasp orientation R_0i (its own orientation up to the drift)
        rb = np.zeros((n, 6, 6))
        rb[:, :3, :3] = self._grasp_rot
        rb[:, 3:, 3:] = self._grasp_rot
        diag = np.hstack([np.asarray(body.ee_mass, dtype=float),
                          np.asarray(body.ee_inertia, dtype=float)])
        self._mi = (rb * diag[:, None, :]) @ rb.transpose(0, 2, 1)
        self._ji = self._mi[:, 3:, 3:]
        # T_i = [[I, −S(r_i⁰)], [0, I]]: twist of the load's centre of mass → of arm i
        t = np.tile(np.eye(6), (n, 1, 1))
        t[:, :3, 3:] = -skew(self._grasp_pos)
        self._tmat = t
        self._tt = t.transpose(0, 2, 1)
        self._ttm = self._tt @ self._mi
        m0 = np.zeros((6, 6))
        m0[:3, :3] = self._mass * np.eye(3)
        m0[3:, 3:] = self._inertia
        # the composite inertia M₀ + Σ T_iᵀ M_i T_i of the Schur complement (see evaluate)
        self._composite_inv = np.linalg.inv(m0 + (self._ttm @ t).sum(axis=0))

    def evaluate(
        self, state: BodyState, control: np.ndarray, external: np.ndarray | None = None
    ) -> Evaluation:
        """Constrained accelerations and interaction wrenches.

        Parameters
        ----------
        state : BodyState
        control : ndarray, shape (N, 6)
            Control wrench ``h_i^Σ`` on each end-effector at its origin, world axes.
        external : ndarray, shape (6,), optional
            An external (contact) wrench ``(f, τ)`` on the load, world axes, acting at the
            load's point that coincides with the origin of {1} (the first grasp).

        Notes
        -----
        With ``ẋ_i = T_i ẋ₀`` for a rigid grasp, ``T_i = [[I, −S(r_i)], [0, I]]``, the
        constraint rows (2.29) are ``A = [−T_i … I …]``, and the multipliers follow from the
        6×6 system of the load alone (the Schur complement of ``A M⁻¹ Aᵀ``)::

            (M₀ + Σ T_iᵀ M_i T_i) ẍ₀ = h₀^Σ + Σ T_iᵀ (h_i^Σ − M_i β_i)
            ẍ_i = T_i ẍ₀ + β_i,    λ_i = M_i ẍ_i − h_i^Σ

        with ``β_i = (ω₀ × (ω₀ × r_i), 0)`` (2.30) plus the Baumgarte terms. This is the
        unique solution of (2.33)–(2.34) (tested against the formula of (2.34) itself), at a
        cost linear in N. It is written in the load's axes, where ``r_i⁰``, ``T_i``, the
        load's inertia and (at the grasp orientation) ``M_i`` are constant, so that the
        composite inertia is inverted once: each evaluation rotates the world vectors in,
        solves with the constant inverse and rotates the accelerations and wrenches out.
        """
        n = self._n
        rot = state.R
        r0 = rot[0]
        # Within an RK4 step the stage rotations are off SO(3) by O(Δt²); one Newton–Schulz
        # step R (3I − RᵀR)/2 brings the load's back to O(Δt⁴), so that rotating in and out
        # of its axes keeps the grasp kinematics consistent
        r0 = 0.5 * r0 @ (3.0 * np.eye(3) - r0.T @ r0)
        # world vectors → load axes in one product: ω of all bodies, grasp offsets and their
        # rates, the control wrenches and gravity (row vectors: x_b = x_w R₀)
        parts = [state.w, state.p[1:] - state.p[0], state.v[1:] - state.v[0],
                 control.reshape(2 * n, 3), self._gravity[None]]
        if external is not None:
            parts.append(np.reshape(external, (2, 3)))
        loc = np.concatenate(parts) @ r0
        w = loc[:n + 1]
        w0 = w[0]
        dp, dv = loc[n + 1:2 * n + 1], loc[2 * n + 1:3 * n + 1]
        hs = loc[3 * n + 1:5 * n + 1].reshape(n, 6)
        g = loc[5 * n + 1]
        r = self._grasp_pos
        # load at its centre of mass: h₀^Σ = (m g, −ω × (I ω)) (2.1)
        h0 = np.empty(6)
        h0[:3] = self._mass * g
        h0[3:] = -cross(w0, self._inertia @ w0)
        if external is not None:
            # the contact wrench moved from the origin of {1} (r_1 from the centre of mass)
            # to the centre of mass: (f, τ + r_1 × f)
            f_ext, tau_ext = loc[5 * n + 2], loc[5 * n + 3]
            h0[:3] += f_ext
            h0[3:] += tau_ext + cross(r[0], f_ext)
        # end-effectors (2.31): h_i^Σ = control − (0, ω_i × (J_i ω_i))
        we = w[1:]
        hs[:, 3:] -= cross(we, (self._ji @ we[:, :, None])[:, :, 0])
        # grasp kinematics (2.26) and the drift: c = position and orientation error
        w0r = cross(w0, r)
        cp = dp - r
        dcp = dv - w0r
        cr = axial(r0.T @ rot[1:] @ self._grasp_rot_t)
        al = self.body.baumgarte
        beta = np.empty((n, 6))
        beta[:, :3] = cross(w0, w0r) - 2.0 * al * dcp - al * al * cp
        beta[:, 3:] = -2.0 * al * (we - w0) - al * al * cr
        rhs = h0 + np.einsum("nij,nj->i", self._tt, hs) - np.einsum("nij,nj->i", self._ttm, beta)
        acc = np.empty((n + 1, 6))
        acc[0] = self._composite_inv @ rhs
        acc[1:] = np.einsum("nij,j->ni", self._tmat, acc[0]) + beta
        lam = np.einsum("nij,nj->ni", self._mi, acc[1:]) - hs
        # back to world axes
        out = np.concatenate([acc.reshape(2 * n + 2, 3), lam.reshape(2 * n, 3), cp, cr]) @ r0.T
        acc_w = out[:2 * n + 2].reshape(n + 1, 6)
        return Evaluation(
            linear_acceleration=acc_w[:, :3],
            angular_acceleration=acc_w[:, 3:],
            load_wrench=-out[2 * n + 2:4 * n + 2].reshape(n, 6),
            position_drift=out[4 * n + 2:5 * n + 2],
            angle_drift=out[5 * n + 2:],
        )

    def rk4_step(
        self, state: BodyState, control: np.ndarray, dt: float, first: Evaluation | None = None,
        external: np.ndarray | None = None,
    ) -> BodyState:
        """One classical fourth-order Runge–Kutta step with the control held (zero-order hold).

        The rotation matrices are integrated in ℝ^{3×3} by ``Ṙ = S(ω) R`` (world-axes ω) and
        projected back onto SO(3) (:func:`orthonormalize`) after the step; the projection
        changes them by the order of the step's truncation error, O(Δt⁵). ``first`` is the
        evaluation at ``state`` if already known; ``external`` (see :meth:`evaluate`) is held
        like the control.
        """
        def deriv(s: BodyState, ev: Evaluation | None = None):
            ev = ev or self.evaluate(s, control, external)
            return (s.v, skew(s.w) @ s.R, ev.linear_acceleration, ev.angular_acceleration)

        def shifted(s: BodyState, d, h: float) -> BodyState:
            return BodyState(s.p + h * d[0], s.R + h * d[1], s.v + h * d[2], s.w + h * d[3])

        k1 = deriv(state, first)
        k2 = deriv(shifted(state, k1, 0.5 * dt))
        k3 = deriv(shifted(state, k2, 0.5 * dt))
        k4 = deriv(shifted(state, k3, dt))
        h = dt / 6.0
        return BodyState(
            p=state.p + h * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
            R=orthonormalize(state.R + h * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])),
            v=state.v + h * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
            w=state.w + h * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
        )
