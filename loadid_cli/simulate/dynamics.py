"""Constrained multi-body dynamics of N end-effectors rigidly grasping one load (2.24–2.34).

The bodies are the load (body 0, described at its centre of mass) and the N end-effectors
(bodies 1…N, described at their frame origins). Every body has its own state: position, unit
quaternion (scalar last, as ``scipy.spatial.transform.Rotation``), linear velocity and angular
velocity, all in world axes. The rigid grasps are 6N constraints between them; the constraint
wrenches that keep them satisfied are the interaction wrenches that the F/T sensors measure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "MultiBody",
    "BodyState",
    "Evaluation",
    "ConstrainedDynamics",
    "cross",
    "skew_many",
    "orthonormalize",
]

# S(r) = Σ_k r_k E_k: the generators of so(3), so that ``r @ _GEN`` is S(r) flattened
_GEN = np.zeros((3, 3, 3))
_GEN[0, 1, 2], _GEN[0, 2, 1] = -1.0, 1.0
_GEN[1, 0, 2], _GEN[1, 2, 0] = 1.0, -1.0
_GEN[2, 0, 1], _GEN[2, 1, 0] = -1.0, 1.0
_GEN = _GEN.reshape(3, 9)
_EPS = np.zeros((3, 3, 3))
_EPS[0, 1, 2] = _EPS[1, 2, 0] = _EPS[2, 0, 1] = 1.0
_EPS[0, 2, 1] = _EPS[2, 1, 0] = _EPS[1, 0, 2] = -1.0


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` row by row for (n, 3) or (3,) arrays: ``numpy.cross`` with less overhead on
    the tiny arrays of one control step (one ``einsum`` with the Levi-Civita symbol)."""
    return np.einsum("ijk,...j,...k->...i", _EPS, a, b)


def skew_many(v: np.ndarray) -> np.ndarray:
    """``S(v)`` of every row of ``v`` (n, 3), shape (n, 3, 3) (as ``frames.skew``)."""
    return (v @ _GEN).reshape(v.shape[0], 3, 3)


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
    position_error, angle_error : ndarray, shape (N,)
        Constraint drift: distance of each end-effector origin from its grasp point on the load
        (m) and angle of its relative rotation from the grasp rotation (rad, first order).
    """

    linear_acceleration: np.ndarray
    angular_acceleration: np.ndarray
    load_wrench: np.ndarray
    position_error: np.ndarray
    angle_error: np.ndarray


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
    M^½ M^-½ Aᵀ (A M⁻¹ Aᵀ)⁻¹``. That 6N×6N symmetric positive definite system is what is
    solved here. ``Aᵀλ`` gives end-effector i the wrench ``λ_i`` and the load ``−λ_i`` at the
    same point, so Newton's third law holds exactly and ``−λ_i`` is what the sensor of arm i
    applies to the load.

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
        b = n + 1
        self._n = n
        # body-axes inertias of all bodies (load full, end-effectors diagonal) and inverses
        jb = np.zeros((b, 3, 3))
        jb[0] = body.inertia
        jb[1:] = np.einsum("nj,jk->njk", np.asarray(body.ee_inertia, dtype=float), np.eye(3))
        self._jb = jb
        self._jb_inv = np.linalg.inv(jb)
        mass_inv = np.empty((b, 3))
        mass_inv[0] = 1.0 / body.mass
        mass_inv[1:] = 1.0 / np.asarray(body.ee_mass, dtype=float)
        self._mass_inv = mass_inv[:, None, :]
        # constant parts of A: -I on the load's blocks, +I on the arm's
        a = np.zeros((6 * n, 6 * b))
        for i in range(n):
            a[6 * i: 6 * i + 6, 0:6] = -np.eye(6)
            a[6 * i: 6 * i + 6, 6 * (i + 1): 6 * (i + 2)] = np.eye(6)
        self._a = a
        self._a_lever = a.reshape(n, 6, b, 6)[:, 0:3, 0, 3:6]  # the S(r_i) blocks (a view)
        self._minv = np.zeros((6 * b, 6 * b))
        self._minv_blocks = np.zeros((b, 6, 6))
        self._diag = np.arange(b)
        self._grasp_pos = np.asarray(body.grasp_positions, dtype=float)
        self._grasp_rot_t = np.asarray(body.grasp_rotations, dtype=float).transpose(0, 2, 1)
        self._applied = np.zeros((b, 6))
        self._applied[0, :3] = body.mass * np.asarray(body.gravity, dtype=float)

    def evaluate(self, state: BodyState, control: np.ndarray) -> Evaluation:
        """Constrained accelerations and interaction wrenches.

        Parameters
        ----------
        state : BodyState
        control : ndarray, shape (N, 6)
            Control wrench ``h_i^Σ`` on each end-effector at its origin, world axes.
        """
        n = self._n
        rot = state.R
        rot_t = rot.transpose(0, 2, 1)
        w = state.w
        # world-axes inverse masses and inertias, and the gyroscopic moments ω × (J ω)
        jw = rot @ self._jb @ rot_t
        blocks = self._minv_blocks
        blocks[:, :3, :3] = (rot * self._mass_inv) @ rot_t
        blocks[:, 3:, 3:] = rot @ self._jb_inv @ rot_t
        minv = self._minv
        minv.reshape(n + 1, 6, n + 1, 6)[self._diag, :, self._diag, :] = blocks
        hs = self._applied.copy()
        hs[1:] += control
        hs[:, 3:] -= cross(w, (jw @ w[:, :, None])[:, :, 0])
        # constraints (2.29–2.30), with the current lever arms r_i = R₀ r_i⁰
        w0 = w[0]
        r = self._grasp_pos @ rot_t[0]
        self._a_lever[...] = skew_many(r)
        a = self._a
        w0r = cross(w0, r)
        cp = state.p[1:] - state.p[0] - r
        dcp = state.v[1:] - state.v[0] - w0r
        # orientation error: the axial vector of the skew part of R_i (R₀ R_0i)ᵀ, the rotation
        # vector to first order (the errors are of order 1e-9 rad)
        err = rot[1:] @ self._grasp_rot_t @ rot_t[0]
        cr = 0.5 * np.stack([err[:, 2, 1] - err[:, 1, 2], err[:, 0, 2] - err[:, 2, 0],
                             err[:, 1, 0] - err[:, 0, 1]], axis=1)
        dcr = w[1:] - w0
        al = self.body.baumgarte
        rhs = np.empty((n, 6))
        rhs[:, :3] = cross(w0, w0r) - 2.0 * al * dcp - al * al * cp
        rhs[:, 3:] = -2.0 * al * dcr - al * al * cr
        au = minv @ hs.reshape(-1)
        minv_at = minv @ a.T
        lam = np.linalg.solve(a @ minv_at, rhs.reshape(-1) - a @ au)
        acc = (au + minv_at @ lam).reshape(n + 1, 6)
        return Evaluation(
            linear_acceleration=acc[:, :3],
            angular_acceleration=acc[:, 3:],
            load_wrench=-lam.reshape(n, 6),
            position_error=np.sqrt(np.sum(cp * cp, axis=1)),
            angle_error=np.sqrt(np.sum(cr * cr, axis=1)),
        )

    def rk4_step(
        self, state: BodyState, control: np.ndarray, dt: float, first: Evaluation | None = None
    ) -> BodyState:
        """One classical fourth-order Runge–Kutta step with the control held (zero-order hold).

        The rotation matrices are integrated in ℝ^{3×3} by ``Ṙ = S(ω) R`` (world-axes ω) and
        projected back onto SO(3) (:func:`orthonormalize`) after the step; the projection
        changes them by the order of the step's truncation error, O(Δt⁵).
        """
        def deriv(s: BodyState, ev: Evaluation | None = None):
            ev = ev or self.evaluate(s, control)
            return (s.v, skew_many(s.w) @ s.R, ev.linear_acceleration, ev.angular_acceleration)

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
