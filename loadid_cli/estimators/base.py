"""The problem given to an estimator and the estimate it returns.

Every estimator follows one protocol: hyperparameters are keyword-only and checked in
``__init__``, and ``fit(problem)`` returns an :class:`Estimate` without changing the
estimator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..errors import EstimationError
from ..frames import DerivativeSettings, ReferenceKinematics, reference_kinematics
from ..identifiability import Combination
from ..models import LinearModel, build_model
from ..types import Recording

__all__ = [
    "Problem",
    "make_problem",
    "Estimator",
    "Estimate",
    "inertial_quantities",
    "physical_consistency",
    "check_common_options",
]


@dataclass(frozen=True)
class Problem:
    """A recording, a measurement model and the samples to use.

    Attributes
    ----------
    recording : Recording
    model : LinearModel
    kinematics : ReferenceKinematics
        Computed on the whole recording (so that derivatives have no edge effect at a
        segment's ends), then indexed.
    index : ndarray of int
        The samples used.
    segment : tuple of float
        The requested ``(start, end)`` in seconds.
    warnings : tuple of str
        The recording's warnings and the slip check's.
    """

    recording: Recording
    model: LinearModel
    kinematics: ReferenceKinematics
    index: np.ndarray
    segment: tuple[float, float] = (-np.inf, np.inf)
    warnings: tuple[str, ...] = ()

    @property
    def n_samples(self) -> int:
        return int(self.index.size)

    @property
    def t(self) -> np.ndarray:
        return self.recording.t[self.index]

    def chunks(self, size: int):
        """Successive sub-arrays of :attr:`index` with at most ``size`` samples."""
        for k in range(0, self.index.size, size):
            yield self.index[k : k + size]

    def restrict(self, start: float, end: float) -> Problem:
        """The same problem on the samples with ``start <= t < end``."""
        t = self.recording.t[self.index]
        keep = self.index[(t >= start) & (t < end)]
        return Problem(self.recording, self.model, self.kinematics, keep, (start, end),
                       self.warnings)


def make_problem(
    recording: Recording,
    *,
    model: str | None = None,
    offsets: bool = True,
    segment: tuple[float, float] | None = None,
    derivative: DerivativeSettings | None = None,
) -> Problem:
    """Build the :class:`Problem` of identifying ``recording`` with ``model``.

    Raises
    ------
    EstimationError
        When the segment holds no sample or the model is unknown for this recording.
    """
    try:
        lin = build_model(recording, model, offsets=offsets)
    except ValueError as err:
        raise EstimationError(f"{recording.source}: {err}") from err
    need = max(3, int(np.ceil(lin.n_parameters / lin.n_outputs)))
    if recording.n_samples < need:
        raise EstimationError(
            f"{recording.source}: {recording.n_samples} sample(s) for {lin.n_parameters} "
            f"parameters; expected at least {need} samples"
        )
    kin = reference_kinematics(recording, derivative)
    start, end = segment if segment is not None else (-np.inf, np.inf)
    mask = (recording.t >= start) & (recording.t < end)
    index = np.flatnonzero(mask)
    if index.size == 0:
        raise EstimationError(
            f"{recording.source}: segment {start:g}:{end:g} s holds no sample; the log spans "
            f"{recording.t[0]:g} to {recording.t[-1]:g} s"
        )
    warns = list(recording.warnings)
    if lin.kind != "single":
        warns.extend(lin.grasp.slips())
    return Problem(recording, lin, kin, index, (start, end), tuple(warns))


def check_common_options(threshold: float, chunk_size: int, weighting: str) -> None:
    """Check the hyperparameters that every estimator shares.

    Raises
    ------
    ValueError
        ``threshold`` not positive, ``chunk_size`` below 1, or an unknown ``weighting``.
    """
    if not (np.isfinite(threshold) and threshold > 0):
        raise ValueError("threshold must be a positive number")
    if chunk_size < 1:
        raise ValueError("chunk_size must be at least 1")
    if weighting not in ("noise", "none"):
        raise ValueError("weighting must be 'noise' or 'none'")


class Estimator(Protocol):
    """The protocol of every estimator."""

    def fit(self, problem: Problem) -> Estimate: ...


def _nan_propagate(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = values.astype(float).copy()
    out[~mask] = np.nan
    return out


def inertial_quantities(theta10: np.ndarray) -> dict[str, np.ndarray]:
    """Mass, centre of mass and inertias from the ten inertial parameters.

    Parameters
    ----------
    theta10 : ndarray, shape (10,)
        ``(m, m c, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)`` about the reference origin; NaN
        entries propagate to every quantity that depends on them.

    Returns
    -------
    dict
        ``mass``, ``com`` (3,), ``inertia_origin`` (3, 3), ``inertia_com`` (3, 3).

    Notes
    -----
    ``c = (m c)/m`` and, by the parallel-axis theorem (2.2),
    ``I_c = I_o − m (cᵀc I₃ − c cᵀ) = I_o − ((mc)ᵀ(mc) I₃ − (mc)(mc)ᵀ)/m``.
    """
    m = theta10[0]
    mc = theta10[1:4]
    ixx, ixy, ixz, iyy, iyz, izz = theta10[4:10]
    io = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    with np.errstate(divide="ignore", invalid="ignore"):
        com = mc / m
        ic = io - (np.dot(mc, mc) * np.eye(3) - np.outer(mc, mc)) / m
    return {"mass": np.array(m), "com": com, "inertia_origin": io, "inertia_com": ic}


def _flatten_quantities(q: dict[str, np.ndarray]) -> np.ndarray:
    return np.concatenate([np.atleast_1d(q[k]).ravel() for k in
                           ("mass", "com", "inertia_origin", "inertia_com")])


def _quantity_std(theta10: np.ndarray, cov10: np.ndarray) -> dict[str, np.ndarray]:
    """First-order (delta method) standard errors of :func:`inertial_quantities`."""
    base = _flatten_quantities(inertial_quantities(theta10))
    jac = np.zeros((base.size, 10))
    finite = np.isfinite(theta10)
    for j in np.flatnonzero(finite):
        sd = np.sqrt(cov10[j, j]) if np.isfinite(cov10[j, j]) else 0.0
        h = max(1e-6 * max(abs(theta10[j]), 1e-3), 1e-3 * sd)
        tp, tm = theta10.copy(), theta10.copy()
        tp[j] += h
        tm[j] -= h
        jac[:, j] = (_flatten_quantities(inertial_quantities(tp))
                     - _flatten_quantities(inertial_quantities(tm))) / (2 * h)
    c = np.where(np.isfinite(cov10), cov10, 0.0)
    var = np.einsum("ij,jk,ik->i", jac, c, jac)
    std = np.sqrt(np.maximum(var, 0.0))
    std[~np.isfinite(base)] = np.nan
    return {
        "mass": std[0],
        "com": std[1:4],
        "inertia_origin": std[4:13].reshape(3, 3),
        "inertia_com": std[13:22].reshape(3, 3),
    }


def physical_consistency(mass: float, inertia_com: np.ndarray) -> dict[str, Any]:
    """Check that a rigid body with these parameters can exist.

    Returns
    -------
    dict
        ``ok`` (bool or None when unknown), ``checks`` (name → bool or None),
        ``principal_moments`` (ascending) and ``principal_axes`` (columns), or None.

    Notes
    -----
    A rigid body has ``m > 0``, a positive definite inertia about its centre of mass, and
    principal moments that satisfy the triangle inequalities ``I₁ + I₂ ≥ I₃`` (each moment is
    at most the sum of the other two), since ``I₁ = ∫(y² + z²) dm`` etc.
    """
    checks: dict[str, bool | None] = {"mass_positive": None, "inertia_positive_definite": None,
                                      "triangle_inequalities": None}
    moments = axes = None
    if np.isfinite(mass):
        checks["mass_positive"] = bool(mass > 0)
    if np.all(np.isfinite(inertia_com)):
        sym = 0.5 * (inertia_com + inertia_com.T)
        w, v = np.linalg.eigh(sym)
        moments, axes = w, v
        checks["inertia_positive_definite"] = bool(w[0] > 0)
        tol = 1e-9 * max(abs(w).max(), 1e-12)
        checks["triangle_inequalities"] = bool(w[0] + w[1] >= w[2] - tol)
    known = [c for c in checks.values() if c is not None]
    ok = None if len(known) < len(checks) else all(known)
    if known and not all(known):
        ok = False
    return {"ok": ok, "checks": checks, "principal_moments": moments, "principal_axes": axes}


@dataclass(frozen=True)
class Estimate:
    """The result of an estimator.

    Attributes
    ----------
    method : str
        ``batch``, ``rls`` or ``gradient``.
    model : LinearModel
    theta : ndarray, shape (p,)
        Estimates; NaN for the parameters the data cannot determine.
    covariance : ndarray, shape (p, p)
        Parameter covariance; NaN rows and columns for unobservable parameters.
    observable : ndarray of bool, shape (p,)
    combinations : tuple of Combination
        Determinable combinations of the unobservable parameters.
    n_samples : int
    t_span : tuple of float
    residual_rms, noise_std : ndarray, shape (r,)
        Residual RMS and the estimated noise deviation of every measured channel.
    singular_values : ndarray
        Of the whitened, physically scaled regressor.
    warnings : tuple of str
    details : dict
        Method-specific extras (variance inflation, block size, resets, internal wrench …).
    """

    method: str
    model: LinearModel
    theta: np.ndarray
    covariance: np.ndarray
    observable: np.ndarray
    combinations: tuple[Combination, ...]
    n_samples: int
    t_span: tuple[float, float]
    residual_rms: np.ndarray
    noise_std: np.ndarray
    singular_values: np.ndarray
    warnings: tuple[str, ...] = ()
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return self.model.parameter_names

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    @property
    def unobservable(self) -> tuple[str, ...]:
        return tuple(n for n, o in zip(self.parameter_names, self.observable, strict=True)
                     if not o)

    def value(self, name: str) -> float:
        return float(self.theta[self.parameter_names.index(name)])

    def quantities(self) -> dict[str, Any]:
        """Mass, com, inertias with their standard errors, and the consistency check."""
        th = self.theta[:10]
        q = inertial_quantities(th)
        s = _quantity_std(th, self.covariance[:10, :10])
        return {"values": q, "std": s,
                "consistency": physical_consistency(float(q["mass"]), q["inertia_com"])}

    def offsets(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Offsets and their standard errors by owner (sensor name or ``lumped``)."""
        vals: dict[str, np.ndarray] = {}
        stds: dict[str, np.ndarray] = {}
        std = self.std
        for k, owner in enumerate(self.model.offset_groups):
            sl = slice(10 + 6 * k, 16 + 6 * k)
            vals[owner] = self.theta[sl]
            stds[owner] = np.where(self.observable[sl], std[sl], np.nan)
        return vals, stds

    def all_warnings(self) -> list[str]:
        out = list(self.warnings)
        cons = self.quantities()["consistency"]
        if cons["ok"] is False:
            failed = [k for k, v in cons["checks"].items() if v is False]
            out.append("estimate is not physically consistent: failed " + ", ".join(failed))
        return out

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``loadid estimate --json``."""
        qd = self.quantities()
        q, s, cons = qd["values"], qd["std"], qd["consistency"]
        std = np.where(self.observable, self.std, np.nan)
        offs, offs_std = self.offsets()
        return {
            "method": self.method,
            "model": self.model.kind,
            "reference": self.model.reference,
            "sensors": list(self.model.sensors),
            "n_samples": self.n_samples,
            "t_span": list(self.t_span),
            "mass": q["mass"],
            "com": q["com"],
            "inertia_com": q["inertia_com"],
            "inertia_origin": q["inertia_origin"],
            "principal_moments": cons["principal_moments"],
            "principal_axes": cons["principal_axes"],
            "offsets": offs,
            "std": {
                "mass": s["mass"],
                "com": s["com"],
                "inertia_com": s["inertia_com"],
                "inertia_origin": s["inertia_origin"],
                "offsets": offs_std,
            },
            "theta": dict(zip(self.parameter_names, self.theta, strict=True)),
            "theta_std": dict(zip(self.parameter_names, std, strict=True)),
            "unobservable": list(self.unobservable),
            "identifiable_combinations": [c.to_dict() for c in self.combinations],
            "physical_consistency": {"ok": cons["ok"], "checks": cons["checks"]},
            "residual_rms": dict(zip(self.model.output_names, self.residual_rms, strict=True)),
            "noise_std": dict(zip(self.model.output_names, self.noise_std, strict=True)),
            "details": self.details,
            "warnings": self.all_warnings(),
        }
