"""Optimal excitation: the Fourier motion that minimises a criterion within the limits.

The coefficients of the six finite Fourier series (:mod:`loadid_cli.excite.fourier`) are found
by SLSQP from several seeded random starts. Every limit is imposed at every point of a grid
over one period; the best plan is then checked on a grid 32 times denser and, if a limit is
exceeded between the optimiser's points, shrunk until none is anywhere (with the margin of
:func:`_shrink`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import null_space
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from ..frames import ReferenceKinematics
from .fourier import FourierMotion, fourier_basis, rotvec_rates
from .predict import (
    ExcitationError,
    ExcitationSetup,
    Prediction,
    channel_noise_model,
    inertia_com_jacobian,
    motion_kinematics,
    predict,
    setup_scales,
)
from .sources import Limits

__all__ = ["CRITERIA", "Plan", "design", "plan_times", "dense_check", "balanced_basis"]

#: ``logdet``: D-optimal; ``O``: the index (2.23); ``sigma-min``: the smallest singular value
#: of the whitened, scaled regressor; ``worst-se``: the largest standard error relative to
#: the scale that the estimator judges it against.
CRITERIA = ("logdet", "O", "sigma-min", "worst-se")
_SOFT = 12.0  # exponent of the smooth max/min used while optimising sigma-min and worst-se
_FEASIBLE = 1e-6


@dataclass(frozen=True)
class Plan:
    """An optimised excitation.

    Attributes
    ----------
    motion : FourierMotion
    limits : Limits
    criterion : str
    value : float
        The criterion of the plan (logdet, O, σ_min or the worst relative standard error).
    prediction : Prediction
        Predicted precision over ``duration`` at the setup's rate.
    duration : float
    usage : dict of str to float
        Largest value of every limited quantity on the dense grid divided by its limit.
    shrink : float
        Factor applied to the optimiser's coefficients to satisfy the dense check (1: none).
    starts : tuple of float
        The smoothed criterion reached from every start (an iterate that SLSQP left outside
        the limits is first shrunk into them).
    iterations : int
        SLSQP iterations of the best start.
    prediction_full : Prediction or None
        The same motion's prediction for an estimator that weights the channels with their
        full noise covariance (``predict(..., weighting='full')``), for comparison.
    """

    motion: FourierMotion
    limits: Limits
    criterion: str
    value: float
    prediction: Prediction
    duration: float
    usage: dict
    shrink: float
    starts: tuple[float, ...]
    iterations: int
    prediction_full: Prediction | None = None


def plan_times(duration: float, rate: float) -> np.ndarray:
    """The sample times of a log of ``duration`` at ``rate``, both ends included."""
    return np.arange(int(round(duration * rate)) + 1) / rate


def criterion_value(pred: Prediction, criterion: str) -> float:
    """The criterion's value for a prediction (larger is better except ``worst-se``)."""
    return {"logdet": pred.logdet, "O": pred.O, "sigma-min": pred.sigma_min,
            "worst-se": pred.worst_se}[criterion]


class _Problem:
    """The optimisation problem in normalised variables, evaluated in batches."""

    def __init__(self, setup: ExcitationSetup, limits: Limits, period: float, harmonics: int,
                 weight: float, criterion: str, grid: int) -> None:
        self.setup, self.limits, self.criterion = setup, limits, criterion
        self.period, self.harmonics, self.weight = period, harmonics, weight
        amp = np.concatenate([limits.angle, limits.displacement])
        self.active = np.flatnonzero(amp > 0)
        self.amp = amp
        self.z = balanced_basis(harmonics)
        self.nz = self.z.shape[1]
        self.n = self.active.size * self.nz
        t = np.arange(grid) * period / grid
        self.bz = fourier_basis(t, period, harmonics) @ self.z  # (3, M, nz)
        self.sigma, cov = channel_noise_model(setup)
        # the whitened noise covariance of one sample: not diagonal for the net model, whose
        # torques carry the other arms' force noise through the grasp's lever arms
        ct = cov / self.sigma[:, None] / self.sigma[None, :]
        # kept as its Cholesky factor: Σ AₖᵀC̃Aₖ = Σ (LᵀAₖ)ᵀ(LᵀAₖ) is a matmul, not an einsum
        self.ct_factor = (None if np.allclose(ct, np.eye(ct.shape[0]))
                          else np.linalg.cholesky(ct).T)
        self.scales = setup_scales(setup)
        # worst-se is judged against the estimator's judging scales, the columns scaled by
        # the solving scales: (std/judge)² = diag(F⁻¹) (scale/judge)²
        self.rel = (self.scales / setup.judge_scales) ** 2
        # ... and so is the inertia about the com (xx, yy, zz, xy, xz, yz), which the
        # first moments move too: rows of its Jacobian in the scaled variables
        jac = inertia_com_jacobian(setup.theta)[[0, 4, 8, 1, 2, 5]]
        inertia = np.array([n.startswith("I_") for n in setup.parameter_names])
        self.com_rows = np.zeros((6, self.scales.size))
        self.com_rows[:, :10] = jac * self.scales[None, :10] / np.max(
            setup.judge_scales[inertia])
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def coefficients(self, x: np.ndarray) -> np.ndarray:
        """Full (6, 2N) coefficients from the normalised variables."""
        c = np.zeros((6, 2 * self.harmonics))
        xs = np.asarray(x, dtype=float).reshape(self.active.size, self.nz)
        c[self.active] = self.amp[self.active, None] * (xs @ self.z.T)
        return c

    def _quantities(self, xb: np.ndarray):
        """Kinematics over the grid for a batch of variables (P, n)."""
        p = xb.shape[0]
        m = self.bz.shape[1]
        xs = xb.reshape(p, self.active.size, self.nz) * self.amp[self.active][None, :, None]
        q = np.zeros((3, p, m, 6))
        q[:, :, :, self.active] = np.einsum("kmz,pdz->kpmd", self.bz, xs)
        r, dr, ddr = q[0, ..., :3], q[1, ..., :3], q[2, ..., :3]
        w, dw = rotvec_rates(r, dr, ddr)
        return q, r, w, dw

    def _evaluate(self, xb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Objective (P,) and constraints (P, K) for a batch of variables."""
        q, r, w, dw = self._quantities(xb)
        p, m = r.shape[:2]
        lim = self.limits
        # every limit at every grid point, as smooth functions (squares, not |q|): a fixed
        # set of constraints, which SLSQP's linearisation needs (a set chosen anew at every
        # iterate, e.g. the points nearest to the limit, changes under its line search)
        fams = [1.0 - (q[0, :, :, d] / self.amp[d]) ** 2 for d in self.active]
        for val, bound in ((w, lim.omega), (dw, lim.alpha), (q[1, ..., 3:], lim.velocity),
                           (q[2, ..., 3:], lim.acceleration)):
            if np.isfinite(bound) and bound > 0:
                fams.append(1.0 - np.sum(val**2, axis=-1) / bound**2)
        g = np.concatenate(fams, axis=1)
        # regressor in {1} axes: R = exp(S(r)) R₀, so a vector in {1} is R₀ᵀ exp(S(r))ᵀ v
        e = Rotation.from_rotvec(r.reshape(-1, 3)).as_matrix()
        rt = self.setup.rotation0.T[None] @ np.swapaxes(e, 1, 2)
        kin = ReferenceKinematics(
            acceleration=_apply(rt, q[2, ..., 3:].reshape(-1, 3)),
            angular_velocity=_apply(rt, w.reshape(-1, 3)),
            angular_acceleration=_apply(rt, dw.reshape(-1, 3)),
            gravity=_apply(rt, np.broadcast_to(self.setup.gravity, (p * m, 3))),
            derived=False,
        )
        phi = self.setup.model.regressor_rows(kin)
        npar = phi.shape[2]
        if self.criterion == "O":
            a = phi.reshape(p, -1, npar)
        else:
            a = (phi / self.sigma[None, :, None] * self.scales[None, None, :]).reshape(
                p, -1, npar)
        f = np.matmul(np.swapaxes(a, 1, 2), a) * self.weight
        meat = None
        if self.criterion == "worst-se" and self.ct_factor is not None:
            # the "meat" Σₖ AₖᵀC̃Aₖ of the estimator's sandwich covariance
            b = np.matmul(self.ct_factor, a.reshape(p, m, -1, npar)).reshape(p, -1, npar)
            meat = np.matmul(np.swapaxes(b, 1, 2), b) * self.weight
        return self._objective(f, meat), g

    def _objective(self, f: np.ndarray, meat: np.ndarray | None = None) -> np.ndarray:
        k = f.shape[-1]
        ridge = 1e-12 * np.trace(f, axis1=1, axis2=2)[:, None, None] / k * np.eye(k)
        lam = np.maximum(np.linalg.eigvalsh(f + ridge), 1e-300)
        if self.criterion in ("logdet", "O"):
            return -np.mean(np.log(lam), axis=1)
        if self.criterion == "sigma-min":
            # smooth min of the eigenvalues: −(1/q) log Σ λ^(−q) ≈ log λ_min
            z = -_SOFT * np.log(lam)
            top = z.max(axis=1, keepdims=True)
            return (top[:, 0] + np.log(np.sum(np.exp(z - top), axis=1))) / _SOFT
        inv = np.linalg.inv(f + ridge)
        # the estimator's covariance: F⁻¹ for independent channels, else the sandwich
        # F⁻¹ (Σ AₖᵀC̃Aₖ) F⁻¹ that it reports for correlated ones
        cov = inv if meat is None else inv @ meat @ inv
        var = np.concatenate([
            np.diagonal(cov, axis1=1, axis2=2) * self.rel,
            np.einsum("ri,pij,rj->pr", self.com_rows, cov, self.com_rows)], axis=1)
        v = np.log(np.maximum(var, 1e-300))
        z = 0.5 * _SOFT * v
        top = z.max(axis=1, keepdims=True)
        return (top[:, 0] + np.log(np.sum(np.exp(z - top), axis=1))) / _SOFT

    # -- scipy callbacks with forward differences in one batch -------------------------------
    def _value(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        key = x.tobytes()
        if key not in self._cache:
            f, g = self._evaluate(x[None, :])
            self._cache = {key: (f[0], g[0])}
        return self._cache[key]

    def _jacobians(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = 1e-6
        xb = np.vstack([x[None, :], x[None, :] + h * np.eye(x.size)])
        f, g = self._evaluate(xb)
        return (f[1:] - f[0]) / h, ((g[1:] - g[0]) / h).T

    def solve(self, x0: np.ndarray, maxiter: int):
        jac_cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

        def jacs(x):
            key = x.tobytes()
            if key not in jac_cache:
                jac_cache.clear()
                jac_cache[key] = self._jacobians(x)
            return jac_cache[key]

        return minimize(
            lambda x: self._value(x)[0], x0, jac=lambda x: jacs(x)[0], method="SLSQP",
            constraints=[{"type": "ineq", "fun": lambda x: self._value(x)[1],
                          "jac": lambda x: jacs(x)[1]}],
            options={"maxiter": maxiter, "ftol": 1e-7},
        )

    def feasible(self, x: np.ndarray) -> np.ndarray:
        """``x``, or the largest ``s x`` (0 < s < 1) within the limits on the grid."""
        if np.min(self._value(x)[1]) >= -_FEASIBLE:
            return x
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if np.min(self._value(mid * x)[1]) >= 0.0:
                lo = mid
            else:
                hi = mid
        return lo * x

    def feasible_start(self, rng: np.random.Generator) -> np.ndarray:
        # standard normal in the balanced basis: every harmonic adds alike to ω̇, and a start
        # is not all high-frequency jitter scaled down to tiny angles
        x = rng.standard_normal(self.n)
        for _ in range(4):  # the rates are nearly linear in a common scale of x
            viol = 1.0 - np.min(self._value(x)[1])
            x = x * 0.8 / np.sqrt(max(viol, 1e-12))
        return x


def balanced_basis(harmonics: int) -> np.ndarray:
    """Coefficients ``(A, B) = Z x`` at rest at t = 0, each variable as strong on ``q̈``.

    Returns
    -------
    ndarray, shape (2N, 2N − 2)
        ``Z = diag(1/l²) Z₀`` with ``Z₀`` an orthonormal basis of the null space of the
        rest conditions written for ``l² A_l`` and ``l² B_l``.

    Notes
    -----
    Harmonic ``l`` contributes ``l² w²`` times its coefficient to the acceleration, which is
    the binding limit at small rates. In the orthonormal basis of
    :func:`~loadid_cli.excite.fourier.constraint_basis`, a unit step of a variable moved the
    fifth harmonic's ``ω̇`` 25 times more than the first's: a badly scaled problem for SLSQP.
    """
    ell = np.arange(1, harmonics + 1, dtype=float)
    dev = np.concatenate([1.0 / ell**2, 1.0 / ell**2])
    cons = np.zeros((2, 2 * harmonics))
    cons[0, :harmonics] = ell
    cons[1, harmonics:] = ell**2
    z = null_space(cons * dev[None, :])
    # a deterministic sign: the largest entry of each column positive
    sign = np.sign(z[np.argmax(np.abs(z), axis=0), np.arange(z.shape[1])])
    return dev[:, None] * z * sign[None, :]


def _apply(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("tij,tj->ti", rot, v)


def dense_check(motion: FourierMotion, limits: Limits, points: int) -> dict[str, float]:
    """Usage of every limit over one period sampled at ``points`` points."""
    t = np.arange(points) * motion.period / points
    return limits.usage(motion.evaluate(t))


def _shrink(motion: FourierMotion, limits: Limits, points: int) -> tuple[FourierMotion, float]:
    """The largest common scale ≤ 1 of the coefficients that keeps every limit.

    Between two of the ``points`` grid points a quantity with harmonics up to ``2N`` (the
    norms of products) can exceed its largest grid value by a relative ``(2πN/points)²/2``
    at most; the limits are kept on the grid with twice that margin, so they hold everywhere.
    """
    margin = 1.0 - (2.0 * np.pi * motion.harmonics / points) ** 2

    def at(s: float) -> FourierMotion:
        return FourierMotion(motion.period, motion.harmonics, motion.coefficients * s,
                             motion.position0, motion.rotation0)

    if max(dense_check(motion, limits, points).values()) <= margin:
        return motion, 1.0
    lo, hi = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if max(dense_check(at(mid), limits, points).values()) <= margin:
            lo = mid
        else:
            hi = mid
    return at(lo), lo


def design(  # noqa: PLR0913 - keyword-only settings with defaults, one per option
    setup: ExcitationSetup,
    limits: Limits,
    *,
    duration: float,
    period: float,
    harmonics: int = 5,
    criterion: str = "worst-se",
    starts: int = 4,
    seed: int = 0,
    maxiter: int = 100,
    grid: int | None = None,
) -> Plan:
    """Optimise a periodic excitation of {1} for ``duration`` seconds.

    Parameters
    ----------
    setup : ExcitationSetup
    limits : Limits
    duration : float
        Length of the experiment (s), a whole number of base periods.
    period : float
        Base period ``T_f`` of the Fourier series (s).
    harmonics : int
        ``N``, harmonics per degree of freedom.
    criterion : {'logdet', 'O', 'sigma-min', 'worst-se'}
    starts : int
        Random starts; the best feasible result is kept.
    seed : int
        Seed of ``numpy.random.default_rng`` for the starts: a seed gives one plan.
    maxiter : int
        SLSQP iterations per start.
    grid : int, optional
        Points per period where the limits are imposed (default ``max(96, 24 N)``).

    Returns
    -------
    Plan

    Raises
    ------
    ExcitationError
        A bad period, duration, criterion or harmonics, or no feasible start.

    Notes
    -----
    Over a whole number ``K`` of periods at rate ``f`` the information matrix is ``K`` times
    that of one period; over one period it is approximated by the grid's, weighted by
    ``f T_f / M``. The criteria are taken on the whitened information with the estimator's
    physical scales, ``F = D Φᵀ W² Φ D`` (``O`` on the raw ``ΦᵀΦ``): ``logdet`` maximises
    ``log det F``; ``sigma-min`` a smooth minimum of its eigenvalues; ``worst-se`` minimises a
    smooth maximum (a 12-norm) of the squared relative standard errors of the estimator's
    covariance: ``diag(F⁻¹ S F⁻¹)`` with ``S = Σₖ AₖᵀC̃Aₖ`` for correlated channels (the
    sandwich that ``loadid estimate`` reports), ``diag(F⁻¹)`` otherwise, and the entries of
    the inertia about the com through their Jacobian. The variables are the coefficients in
    :func:`balanced_basis`; every limit is imposed at every grid point; the gradients are
    forward differences. The reported values are the exact ones.

    References
    ----------
    .. [1] J. Swevers, C. Ganseman, D. B. Tükel, J. De Schutter, H. Van Brussel, "Optimal
       robot excitation and identification", IEEE Trans. Robotics and Automation 13(5), 1997.
    """
    if criterion not in CRITERIA:
        raise ExcitationError(f"criterion must be one of {', '.join(CRITERIA)}, not "
                              f"{criterion!r}")
    if not (np.isfinite(period) and period > 0 and np.isfinite(duration) and duration > 0):
        raise ExcitationError(f"period and duration must be positive, not {period:g} and "
                              f"{duration:g} s")
    k = duration / period
    if abs(k - round(k)) > 1e-9 * max(k, 1.0) or round(k) < 1:
        raise ExcitationError(
            f"duration {duration:g} s is not a whole number of base periods of {period:g} s; "
            "the motion is at rest only at multiples of the period")
    if harmonics < 2:
        raise ExcitationError(f"harmonics must be at least 2 (rest at both ends takes two "
                              f"conditions per axis), not {harmonics}")
    if starts < 1:
        raise ExcitationError(f"starts must be at least 1, not {starts}")
    grid = grid or max(96, 24 * harmonics)
    weight = duration * setup.rate / grid
    prob = _Problem(setup, limits, period, harmonics, weight, criterion, grid)
    rng = np.random.default_rng(seed)
    best = None
    values = []
    for _ in range(starts):
        x0 = prob.feasible_start(rng)
        res = prob.solve(x0, maxiter)
        x = prob.feasible(res.x) if np.all(np.isfinite(res.x)) else x0
        f = float(prob._value(x)[0])
        values.append(f)
        if best is None or f < best[0]:
            best = (f, res, x)
    _, res, x = best
    motion = FourierMotion(period, harmonics, prob.coefficients(x), setup.position0,
                           setup.rotation0)
    dense = 32 * grid
    motion, shrink = _shrink(motion, limits, dense)
    t = np.arange(int(round(duration * setup.rate)) + 1) / setup.rate
    kin = motion_kinematics(motion.evaluate(t), setup.gravity)
    pred = predict(setup, kin)
    return Plan(
        motion=motion, limits=limits, criterion=criterion,
        value=criterion_value(pred, criterion), prediction=pred, duration=float(duration),
        usage=dense_check(motion, limits, dense), shrink=shrink,
        starts=tuple(values), iterations=int(res.nit),
        prediction_full=predict(setup, kin, weighting="full"),
    )
