"""Finite Fourier series motions of a load frame, and their exact kinematics.

Every degree of freedom ``q`` (three rotation-vector components, world axes, relative to the
start orientation; three displacements of the origin, world axes) is a finite Fourier series
of base pulsation ``w = 2π/T_f`` (Swevers et al. 1997)::

    q(t) = Σ_{l=1..N} A_l sin(l w t) + B_l (cos(l w t) − 1)

which is periodic and zero at ``t = 0``. The two linear conditions ``Σ l A_l = 0`` and
``Σ l² B_l = 0`` make the velocity and the acceleration zero at ``t = 0`` (and, by
periodicity, at every multiple of ``T_f``), so the motion starts and ends at rest. The free
coefficients are ``x`` with ``(A, B) = Z x``, ``Z`` an orthonormal basis of the null space of
those conditions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import null_space
from scipy.spatial.transform import Rotation

from ..frames import skew

__all__ = [
    "MotionSamples",
    "FourierMotion",
    "constraint_basis",
    "fourier_basis",
    "left_jacobian",
    "rotvec_rates",
]


@dataclass(frozen=True)
class MotionSamples:
    """A motion of the load frame {1} sampled in time; every vector in world axes.

    Attributes
    ----------
    t : ndarray, shape (T,)
    position : ndarray, shape (T, 3)
        Origin of {1} in the world (m).
    rotation : ndarray, shape (T, 3, 3)
        Rotation from {1} to the world.
    velocity, acceleration : ndarray, shape (T, 3)
        Of the origin of {1} (m/s, m/s²).
    angular_velocity, angular_acceleration : ndarray, shape (T, 3)
        Of the load (rad/s, rad/s²).
    rotvec : ndarray, shape (T, 3)
        Rotation vector of ``R(t) R(0)ᵀ`` (world axes, rad): the angle swept about each axis.
    """

    t: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray
    rotvec: np.ndarray

    @property
    def displacement(self) -> np.ndarray:
        """``p(t) − p(0)``, shape (T, 3)."""
        return self.position - self.position[:1]

    def point(self, offset: np.ndarray, rotation: np.ndarray | None = None) -> MotionSamples:
        """The motion of a frame rigidly attached to {1} at ``offset`` (in {1}).

        Notes
        -----
        With ``ρ = R r``: ``p_i = p + ρ``, ``v_i = v + ω × ρ``,
        ``a_i = a + ω̇ × ρ + ω × (ω × ρ)``, ``R_i = R R_1i``; ω and ω̇ are shared.
        """
        rho = self.rotation @ np.asarray(offset, dtype=float)
        w, dw = self.angular_velocity, self.angular_acceleration
        rot = self.rotation if rotation is None else self.rotation @ rotation
        return MotionSamples(
            t=self.t,
            position=self.position + rho,
            rotation=rot,
            velocity=self.velocity + np.cross(w, rho),
            acceleration=self.acceleration + np.cross(dw, rho) + np.cross(w, np.cross(w, rho)),
            angular_velocity=w,
            angular_acceleration=dw,
            rotvec=self.rotvec,
        )


def constraint_basis(harmonics: int) -> np.ndarray:
    """``Z``, shape (2N, 2N − 2): coefficients ``(A_1..A_N, B_1..B_N)`` at rest at t = 0."""
    ell = np.arange(1, harmonics + 1, dtype=float)
    cons = np.zeros((2, 2 * harmonics))
    cons[0, :harmonics] = ell
    cons[1, harmonics:] = ell**2
    z = null_space(cons)
    # a deterministic sign: the largest entry of each column positive
    sign = np.sign(z[np.argmax(np.abs(z), axis=0), np.arange(z.shape[1])])
    return z * sign[None, :]


def fourier_basis(t: np.ndarray, period: float, harmonics: int) -> np.ndarray:
    """Value, first and second derivative of the series' terms, shape (3, T, 2N).

    Column ``l`` holds ``sin(l w t)``, column ``N + l`` holds ``cos(l w t) − 1`` (and their
    derivatives), so that ``basis[k] @ (A, B)`` is the ``k``-th derivative of ``q``.
    """
    t = np.asarray(t, dtype=float)
    w = 2.0 * np.pi / period * np.arange(1, harmonics + 1)
    arg = t[:, None] * w[None, :]
    s, c = np.sin(arg), np.cos(arg)
    return np.stack([
        np.hstack([s, c - 1.0]),
        np.hstack([w * c, -w * s]),
        np.hstack([-(w**2) * s, -(w**2) * c]),
    ])


def _jacobian_scalars(theta: np.ndarray):
    """``a = (1 − cos θ)/θ²``, ``b = (θ − sin θ)/θ³`` and ``a'/θ``, ``b'/θ`` (series near 0)."""
    # below 0.1 rad the closed forms lose digits to cancellation (the numerator of b'/θ is
    # of order θ⁵); the series are exact there to round-off
    small = theta < 0.1
    th = np.where(small, 1.0, theta)
    t2 = theta**2
    a = np.where(small, 0.5 - t2 / 24.0 + t2**2 / 720.0 - t2**3 / 40320.0,
                 (1.0 - np.cos(th)) / th**2)
    b = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2**2 / 5040.0 - t2**3 / 362880.0,
                 (th - np.sin(th)) / th**3)
    da = np.where(small, -1.0 / 12.0 + t2 / 180.0 - t2**2 / 6720.0,
                  (th * np.sin(th) - 2.0 * (1.0 - np.cos(th))) / th**4)
    db = np.where(small, -1.0 / 60.0 + t2 / 1260.0 - t2**2 / 60480.0,
                  ((1.0 - np.cos(th)) * th - 3.0 * (th - np.sin(th))) / th**5)
    return a, b, da, db


def left_jacobian(r: np.ndarray) -> np.ndarray:
    """The left Jacobian of SO(3), ``J(r) = I + a S(r) + b S(r)²``, shape (..., 3, 3)."""
    r = np.asarray(r, dtype=float)
    a, b, _, _ = _jacobian_scalars(np.linalg.norm(r, axis=-1))
    s = skew(r)
    return np.eye(3) + a[..., None, None] * s + b[..., None, None] * (s @ s)


def rotvec_rates(r: np.ndarray, dr: np.ndarray, ddr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angular velocity and acceleration (world axes) of ``R(t) = exp(S(r(t))) R₀``.

    Notes
    -----
    ``Ṙ Rᵀ = S(ω)`` with ``ω = J(r) ṙ`` (left Jacobian); ``ω̇ = J r̈ + J̇ ṙ`` with
    ``J̇ = ȧ S + a Ṡ + ḃ S² + b (Ṡ S + S Ṡ)``, ``ȧ = (a'/θ)(rᵀṙ)`` and the same for ``b``.
    """
    r = np.asarray(r, dtype=float)
    theta = np.linalg.norm(r, axis=-1)
    a, b, da, db = _jacobian_scalars(theta)
    rdr = np.sum(r * dr, axis=-1)
    s, ds = skew(r), skew(dr)
    s2 = s @ s
    jac = np.eye(3) + a[..., None, None] * s + b[..., None, None] * s2
    djac = ((da * rdr)[..., None, None] * s + a[..., None, None] * ds
            + (db * rdr)[..., None, None] * s2 + b[..., None, None] * (ds @ s + s @ ds))
    w = np.einsum("...ij,...j->...i", jac, dr)
    dw = np.einsum("...ij,...j->...i", jac, ddr) + np.einsum("...ij,...j->...i", djac, dr)
    return w, dw


@dataclass(frozen=True)
class FourierMotion:
    """A periodic motion of {1} that starts and ends at rest.

    Attributes
    ----------
    period : float
        Base period ``T_f`` (s).
    harmonics : int
        ``N``.
    coefficients : ndarray, shape (6, 2N)
        ``(A_1..A_N, B_1..B_N)`` of the rotation vector (rows 0–2, rad) and of the
        displacement (rows 3–5, m), world axes.
    position0 : ndarray, shape (3,)
        Origin of {1} at t = 0 (world, m).
    rotation0 : ndarray, shape (3, 3)
        Rotation of {1} at t = 0.
    """

    period: float
    harmonics: int
    coefficients: np.ndarray
    position0: np.ndarray
    rotation0: np.ndarray

    def evaluate(self, t: np.ndarray) -> MotionSamples:
        """Pose, twist and accelerations of {1} at the times ``t``."""
        t = np.asarray(t, dtype=float)
        basis = fourier_basis(t, self.period, self.harmonics)
        q = np.einsum("ktn,dn->ktd", basis, self.coefficients)  # (3, T, 6)
        r, dr, ddr = q[0, :, :3], q[1, :, :3], q[2, :, :3]
        w, dw = rotvec_rates(r, dr, ddr)
        rot = Rotation.from_rotvec(r).as_matrix() @ self.rotation0
        return MotionSamples(
            t=t,
            position=self.position0 + q[0, :, 3:],
            rotation=rot,
            velocity=q[1, :, 3:],
            acceleration=q[2, :, 3:],
            angular_velocity=w,
            angular_acceleration=dw,
            rotvec=r,
        )
