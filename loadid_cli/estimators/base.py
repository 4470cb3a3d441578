"""The problem given to an estimator and the estimate it returns.

Every estimator follows one protocol: hyperparameters are keyword-only and checked in
``__init__``, and ``fit(problem)`` returns an :class:`Estimate` without changing the
estimator.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from .._json import to_jsonable
from .._parallel import background
from ..errors import EstimationError, OptionError
from ..frames import DerivativeSettings, ReferenceKinematics, reference_kinematics
from ..identifiability import Combination
from ..models import LinearModel, build_model, inertia_about_com, inertia_matrix
from ..types import Recording
from .poses import PoseSet, average_poses, find_poses

__all__ = [
    "Problem",
    "make_problem",
    "Estimator",
    "Estimate",
    "inertial_quantities",
    "quantities_jacobian",
    "QUANTITY_ROWS",
    "physical_consistency",
    "PhysicalConsistency",
    "ConsistencyChecks",
    "FitDetails",
    "BatchDetails",
    "RecursiveDetails",
    "GradientDetails",
    "ResetEvent",
    "estimate_to_json",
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
    poses : PoseSet, optional
        The held poses when the recording is a static pose set (then ``recording`` has one
        sample per pose, averaged).
    """

    recording: Recording
    model: LinearModel
    kinematics: ReferenceKinematics
    index: np.ndarray
    segment: tuple[float, float] = (-np.inf, np.inf)
    warnings: tuple[str, ...] = ()
    poses: PoseSet | None = None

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
                       self.warnings, self.poses)


#: A Savitzky–Golay window longer than this fraction of the log smooths away the motion.
_LONG_WINDOW_FRACTION = 0.25


def _window_warning(t: np.ndarray, source: str, settings: DerivativeSettings) -> list[str]:
    """A warning when the derivative window covers much of the log (``--sg-window 100``)."""
    span = float(t[-1] - t[0])
    if not settings.window > _LONG_WINDOW_FRACTION * span:
        return []
    return [f"{source}: the Savitzky–Golay window ({settings.window:g} s, --sg-window) "
            f"covers {min(100.0, 100.0 * settings.window / span):.0f} % of the log "
            f"({span:.3g} s), so the accelerations derived from the twist are smoothed over most "
            "of the motion; expected a window well below the shortest period of the motion"]


def make_problem(
    recording: Recording,
    *,
    model: str | None = None,
    offsets: bool = True,
    segment: tuple[float, float] | None = None,
    derivative: DerivativeSettings | None = None,
    poses: bool | None = None,
) -> Problem:
    """Build the :class:`Problem` of identifying ``recording`` with ``model``.

    Parameters
    ----------
    recording : Recording
    model : {'single', 'stacked', 'net'}, optional
    offsets : bool
    segment : tuple of float, optional
        ``(start, end)`` in seconds.
    derivative : DerivativeSettings, optional
    poses : bool, optional
        Static pose-set handling (:mod:`loadid_cli.estimators.poses`): None recognises a
        pose-set log by itself, True says the log is one (``--poses``), False fits every
        sample. The samples of each held pose (within the segment) are averaged into one.

    Raises
    ------
    EstimationError
        When the segment holds no sample or the model is unknown for this recording, or
        ``poses=True`` and the log holds too few held poses.
    """
    # the reference's kinematics depend on the log alone: computed on a worker thread while
    # this one measures the grasp (the model) and looks for held poses; a pose set's averaged
    # log has kinematics of its own, computed below
    logged = recording
    kin_pending = background(reference_kinematics, logged, derivative)
    try:
        try:
            lin = build_model(recording, model, offsets=offsets)
        except ValueError as err:
            raise EstimationError(f"{recording.source}: {err}") from err
        need = max(3, int(np.ceil(lin.n_parameters / lin.n_outputs)))
        pose_set = None
        if poses is not False:
            recording, segment, pose_set = _pose_recording(recording, segment, need, poses)
        if recording.n_samples < need:
            raise EstimationError(
                f"{recording.source}: {recording.n_samples} sample(s) for {lin.n_parameters} "
                f"parameters; expected at least {need} samples"
            )
    except BaseException:
        kin_pending.wait()  # no work left running behind the error
        raise
    if recording is logged:
        kin = kin_pending.result()
    else:  # a pose set: the full log's kinematics are not needed
        kin_pending.wait()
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
    if kin.derived:
        warns.extend(_window_warning(recording.t, recording.source,
                                     derivative or DerivativeSettings()))
    if lin.kind != "single":
        warns.extend(lin.grasp.slips())
    if pose_set is not None:
        warns.append(
            f"static pose set: {pose_set.n_poses} held poses (of {pose_set.counts.min()} to "
            f"{pose_set.counts.max()} samples); each pose is averaged into one sample "
            "(--no-poses fits every sample)")
    return Problem(recording, lin, kin, index, (start, end), tuple(warns), pose_set)


def _pose_recording(recording: Recording, segment: tuple[float, float] | None, need: int,
                    poses: bool | None
                    ) -> tuple[Recording, tuple[float, float] | None, PoseSet | None]:
    """The recording with its held poses averaged, when it is a pose set (see make_problem)."""
    sub = recording
    if segment is not None:
        mask = (recording.t >= segment[0]) & (recording.t < segment[1])
        if not np.any(mask):
            return recording, segment, None  # the empty segment is reported by the caller
        sub = recording.take(np.flatnonzero(mask))
    found = find_poses(sub, force=bool(poses))
    if found is not None and found.n_poses >= need:
        return average_poses(sub, found), segment, found
    if poses:
        n_found = 0 if found is None else found.n_poses
        raise EstimationError(
            f"{recording.source}: --poses: {n_found} held pose(s) found; expected at least "
            f"{need} (a pose is a stretch of samples with no twist and no change of pose)"
        )
    return recording, segment, None


def check_common_options(threshold: float, chunk_size: int, weighting: str) -> None:
    """Check the hyperparameters that every estimator shares.

    Raises
    ------
    OptionError
        ``threshold`` not positive, ``chunk_size`` below 1, or an unknown ``weighting``.
    """
    if not (np.isfinite(threshold) and threshold > 0):
        raise OptionError("threshold must be a positive number")
    if chunk_size < 1:
        raise OptionError("chunk_size must be at least 1")
    if weighting not in ("noise", "none"):
        raise OptionError("weighting must be 'noise' or 'none'")


@runtime_checkable
class Estimator(Protocol):
    """The protocol of every estimator: settings checked at construction, then ``fit``.

    ``fit`` returns an :class:`Estimate` and does not change the estimator.
    """

    def fit(self, problem: Problem) -> Estimate: ...


def inertial_quantities(theta10: np.ndarray) -> dict[str, np.ndarray]:
    """Mass, centre of mass and inertias from the ten inertial parameters.

    Parameters
    ----------
    theta10 : ndarray, shape (10,) or (..., 10)
        ``(m, m c, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)`` about the reference origin; NaN
        entries propagate to every quantity that depends on them. A stack of parameter
        vectors gives a stack of each quantity.

    Returns
    -------
    dict
        ``mass`` (...), ``com`` (..., 3), ``inertia_origin`` (..., 3, 3), ``inertia_com``
        (..., 3, 3).

    Notes
    -----
    ``c = (m c)/m`` and, by the parallel-axis theorem (2.2),
    ``I_c = I_o − m (cᵀc I₃ − c cᵀ) = I_o − ((mc)ᵀ(mc) I₃ − (mc)(mc)ᵀ)/m``.
    """
    theta10 = np.asarray(theta10, dtype=float)
    m = np.asarray(theta10[..., 0])
    io = inertia_matrix(theta10[..., 4:10])
    with np.errstate(divide="ignore", invalid="ignore"):
        com = theta10[..., 1:4] / m[..., None]
        ic = inertia_about_com(m, com, io)
    return {"mass": m, "com": com, "inertia_origin": io, "inertia_com": ic}


def _flatten_quantities(thetas: np.ndarray) -> np.ndarray:
    """:func:`inertial_quantities` and the principal moments of every row of ``thetas``
    (B, 10), flattened to (B, 25): mass, com, inertia_origin, inertia_com, moments."""
    q = inertial_quantities(thetas)
    ic = q["inertia_com"]
    moments = np.full((thetas.shape[0], 3), np.nan)
    known = np.all(np.isfinite(ic), axis=(1, 2))
    if known.any():
        sym = ic[known]
        moments[known] = np.linalg.eigvalsh(0.5 * (sym + sym.transpose(0, 2, 1)))
    return np.concatenate([q["mass"][:, None], q["com"], q["inertia_origin"].reshape(-1, 9),
                           ic.reshape(-1, 9), moments], axis=1)


#: The rows of :func:`quantities_jacobian` (and of ``_flatten_quantities``) that hold each
#: quantity, flattened row-major.
QUANTITY_ROWS: dict[str, slice] = {
    "mass": slice(0, 1),
    "com": slice(1, 4),
    "inertia_origin": slice(4, 13),
    "inertia_com": slice(13, 22),
    "principal_moments": slice(22, 25),
}


def quantities_jacobian(theta10: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Jacobian of the inertial quantities by central differences, shape (25, 10).

    Parameters
    ----------
    theta10 : ndarray, shape (10,)
        The ten inertial parameters (:func:`inertial_quantities`).
    h : ndarray, shape (10,)
        The step in each parameter.

    Returns
    -------
    ndarray, shape (25, 10)
        ``∂q / ∂θ_j`` for every finite ``θ_j`` (a zero column for the others); the rows of
        each quantity are :data:`QUANTITY_ROWS` (mass, com, inertia about the origin and
        about the centre of mass, principal moments ascending).

    Notes
    -----
    ``(q(θ + h_j e_j) − q(θ − h_j e_j)) / (2 h_j)``, all the perturbed parameter vectors
    evaluated as one stack.
    """
    jac = np.zeros((25, 10))
    cols = np.flatnonzero(np.isfinite(theta10))
    if cols.size:
        hc = np.asarray(h, dtype=float)[cols]
        steps = np.zeros((cols.size, 10))
        steps[np.arange(cols.size), cols] = hc
        out = _flatten_quantities(np.concatenate([theta10 + steps, theta10 - steps]))
        jac[:, cols] = ((out[:cols.size] - out[cols.size:]) / (2 * hc)[:, None]).T
    return jac


def _quantity_std(theta10: np.ndarray, cov10: np.ndarray) -> dict[str, np.ndarray]:
    """First-order (delta method) standard errors of :func:`inertial_quantities`.

    Also of the principal moments (the eigenvalues of the inertia about the centre of mass,
    ascending): ``∂λ_k = v_kᵀ ∂I_c v_k`` for distinct moments. Where moments coincide (a
    sphere, a cube) the sorted eigenvalues are not differentiable and their error is only a
    first-order indication.

    Notes
    -----
    The Jacobian by central differences (:func:`quantities_jacobian`), with steps of
    ``1e-6`` of each parameter (at least ``1e-9``) or ``1e-3`` of its standard error.
    """
    base = _flatten_quantities(theta10[None, :])[0]
    diag = np.diag(cov10)
    sd = np.sqrt(np.where(np.isfinite(diag) & (diag > 0), diag, 0.0))
    h = np.maximum(1e-6 * np.maximum(np.abs(theta10), 1e-3), 1e-3 * sd)
    jac = quantities_jacobian(theta10, h)
    c = np.where(np.isfinite(cov10), cov10, 0.0)
    var = np.einsum("ij,jk,ik->i", jac, c, jac)
    std = np.sqrt(np.maximum(var, 0.0))
    std[~np.isfinite(base)] = np.nan
    out = {name: std[rows] for name, rows in QUANTITY_ROWS.items()}
    out["mass"] = std[0]
    out["inertia_origin"] = out["inertia_origin"].reshape(3, 3)
    out["inertia_com"] = out["inertia_com"].reshape(3, 3)
    return out


@dataclass(frozen=True)
class ConsistencyChecks:
    """The three checks of :func:`physical_consistency`; None when unknown."""

    mass_positive: bool | None = None
    inertia_positive_definite: bool | None = None
    triangle_inequalities: bool | None = None

    def to_dict(self) -> dict[str, bool | None]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class PhysicalConsistency:
    """Whether a rigid body with the estimated parameters can exist.

    Attributes
    ----------
    ok : bool or None
        False when a known check fails; None when a check is unknown (unobservable
        parameters) and none fails.
    checks : ConsistencyChecks
    principal_moments : ndarray, shape (3,) or None
        Ascending eigenvalues of the inertia about the centre of mass.
    principal_axes : ndarray, shape (3, 3) or None
        Matching eigenvectors (columns).
    """

    ok: bool | None
    checks: ConsistencyChecks
    principal_moments: np.ndarray | None = None
    principal_axes: np.ndarray | None = None

    @property
    def failed(self) -> tuple[str, ...]:
        """Names of the checks that fail."""
        return tuple(k for k, v in self.checks.to_dict().items() if v is False)

    def to_dict(self) -> dict[str, Any]:
        """``ok`` and ``checks``, as in ``physical_consistency`` of ``--json``."""
        return {"ok": self.ok, "checks": self.checks.to_dict()}


def physical_consistency(mass: float, inertia_com: np.ndarray) -> PhysicalConsistency:
    """Check that a rigid body with these parameters can exist.

    Returns
    -------
    PhysicalConsistency

    Notes
    -----
    A rigid body has ``m > 0``, a positive definite inertia about its centre of mass, and
    principal moments that satisfy the triangle inequalities ``I₁ + I₂ ≥ I₃`` (each moment is
    at most the sum of the other two), since ``I₁ = ∫(y² + z²) dm`` etc.
    """
    mass_ok = bool(mass > 0) if np.isfinite(mass) else None
    pd_ok = tri_ok = None
    moments = axes = None
    if np.all(np.isfinite(inertia_com)):
        sym = 0.5 * (inertia_com + inertia_com.T)
        w, v = np.linalg.eigh(sym)
        moments, axes = w, v
        pd_ok = bool(w[0] > 0)
        # relative round-off allowance of the eigenvalues
        tol = 1e-9 * max(abs(w).max(), 1e-12)
        tri_ok = bool(w[0] + w[1] >= w[2] - tol)
    checks = ConsistencyChecks(mass_ok, pd_ok, tri_ok)
    values = list(checks.to_dict().values())
    known = [c for c in values if c is not None]
    ok = None if len(known) < len(values) else all(known)
    if known and not all(known):
        ok = False
    return PhysicalConsistency(ok, checks, moments, axes)


@dataclass(frozen=True)
class ResetEvent:
    """One covariance reset: when (end of the block that triggered it), why, and how much."""

    t: float
    reason: str
    statistic: float

    def to_dict(self) -> dict:
        return {"t": self.t, "reason": self.reason, "statistic": self.statistic}


@dataclass(frozen=True, kw_only=True)
class FitDetails:
    """Extras of a fit that every estimator reports.

    A field left at None was not computed for this fit and is left out of the JSON object
    (except those named in ``_ALWAYS``, which are null there).

    Attributes
    ----------
    weighting : str
        ``noise`` or ``none``.
    rank : int
        Number of observable directions.
    covariance : str
        How the covariance was computed.
    residual_correlation_lag : int, optional
        First lag at which the residuals' autocorrelation falls below 0.05.
    variance_inflation : float, optional
        Long-run variance factor applied to the classical covariance.
    accelerations : str, optional
        Set when the accelerations were derived from the twist.
    internal_wrench_rms, internal_wrench_noise : float, optional
        Stacked model: varying internal wrench above the noise, and its noise level.
    """

    _ALWAYS: ClassVar[frozenset[str]] = frozenset()

    weighting: str
    rank: int
    covariance: str
    residual_correlation_lag: int | None = None
    variance_inflation: float | None = None
    accelerations: str | None = None
    internal_wrench_rms: float | None = None
    internal_wrench_noise: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The ``details`` object of ``--json``."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name not in self._ALWAYS:
                continue
            if isinstance(v, tuple):
                v = [x.to_dict() if isinstance(x, ResetEvent) else x for x in v]
            out[f.name] = v
        return out


@dataclass(frozen=True, kw_only=True)
class BatchDetails(FitDetails):
    """Extras of :class:`~loadid_cli.estimators.batch.BatchLeastSquares`.

    Attributes
    ----------
    threshold : float
    solver : str
        ``gram`` or ``qr`` (the path that produced the solution).
    effective_noise : float
        Residual level in whitened units after the covariance correction.
    condition_number : float
        Of the observable part of the scaled, whitened regressor.
    refinement_step : float, optional
        Largest step of the iterative refinement (Gram path), in units of the scales.
    blocks, block_samples : int, optional
        Batch-means sandwich: number of blocks and samples per block.
    stacked_vs_net_max_z : float, optional
        Stacked model: largest difference to the net model's estimate in standard errors.
    reweighted : int, optional
        Number of refits with weights from the residuals (see
        :func:`~loadid_cli.estimators.core.residual_weights`).
    """

    threshold: float
    solver: str
    effective_noise: float
    condition_number: float
    refinement_step: float | None = None
    blocks: int | None = None
    block_samples: int | None = None
    stacked_vs_net_max_z: float | None = None
    reweighted: int | None = None


@dataclass(frozen=True, kw_only=True)
class RecursiveDetails(FitDetails):
    """Extras of :class:`~loadid_cli.estimators.recursive.RecursiveLeastSquares`."""

    _ALWAYS: ClassVar[frozenset[str]] = frozenset({"memory", "effective_memory_s"})

    forgetting: float
    memory: float | None = None
    effective_memory_s: float | None = None
    p0: float
    reset: str
    resets: tuple[ResetEvent, ...] = ()
    n_resets: int = 0
    block_samples: int
    residual_level: float


@dataclass(frozen=True, kw_only=True)
class GradientDetails(FitDetails):
    """Extras of :class:`~loadid_cli.estimators.gradient.GradientEstimator`."""

    gain: float
    residual_level: float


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
    details : FitDetails
        Method-specific extras (variance inflation, block size, resets, internal wrench …).
    theta_free : ndarray, shape (p,), optional
        The unconstrained least-squares solution with every component a number: on the
        observable subspace it equals ``theta``; along the directions the data cannot
        determine it is the minimum-norm choice in physically scaled coordinates (zero
        component along every dropped right singular vector of ``W Φ S``). For a recursive
        estimator it is the final state θ of the recursion (the prior fills the
        undetermined directions). The starting point of a constrained fit.
    information : ndarray, shape (p, p), optional
        Information matrix ``J`` in physical units, consistent with the covariance including
        the variance inflation (or the batch-means sandwich). Batch: with ``C`` the covariance
        before the unobservable entries are masked and ``S`` the physical scales,
        ``C J C = C`` and ``J C J = J`` (reflexive generalised inverses), and
        ``S J S = pinv(S⁻¹ C S⁻¹)``: the pseudo-inverse on the observable subspace in scaled
        coordinates; ``J`` is zero along the dropped directions, and ``J = C⁻¹`` at full
        rank. Recursive estimators: ``A / s²``, the whitened information of the replay (the
        prior's share included) over the inflated residual variance. A constrained fit or a
        prior minimises ``(θ − θ_free)ᵀ J (θ − θ_free)``.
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
    details: FitDetails | None = None
    theta_free: np.ndarray | None = None
    information: np.ndarray | None = None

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
        """Mass, com, inertias with their standard errors, and the consistency check.

        Returns
        -------
        dict
            ``values`` and ``std`` (of :func:`inertial_quantities`) and ``consistency``
            (a :class:`PhysicalConsistency`).
        """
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
        if cons.ok is False:
            out.append("estimate is not physically consistent: failed " + ", ".join(cons.failed))
        return out

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``loadid estimate --json`` (see :func:`estimate_to_json`)."""
        return estimate_to_json(self)


def estimate_to_json(est: Estimate) -> dict[str, Any]:
    """The JSON object of an estimate, made once for the CLI and the report's results.json.

    Returns a dictionary of plain Python values (floats, lists, dicts, None for NaN): the
    object that ``loadid estimate --json`` prints, and each estimate in ``results.json``.
    """
    qd = est.quantities()
    q, s, cons = qd["values"], qd["std"], qd["consistency"]
    std = np.where(est.observable, est.std, np.nan)
    offs, offs_std = est.offsets()
    details = est.details.to_dict() if isinstance(est.details, FitDetails) else \
        dict(est.details or {})
    out = {
        "method": est.method,
        "model": est.model.kind,
        "reference": est.model.reference,
        "sensors": list(est.model.sensors),
        "n_samples": est.n_samples,
        "t_span": list(est.t_span),
        "mass": q["mass"],
        "com": q["com"],
        "inertia_com": q["inertia_com"],
        "inertia_origin": q["inertia_origin"],
        "principal_moments": cons.principal_moments,
        "principal_axes": cons.principal_axes,
        "offsets": offs,
        "std": {
            "mass": s["mass"],
            "com": s["com"],
            "inertia_com": s["inertia_com"],
            "inertia_origin": s["inertia_origin"],
            "principal_moments": None if cons.principal_moments is None
            else s["principal_moments"],
            "offsets": offs_std,
        },
        "theta": dict(zip(est.parameter_names, est.theta, strict=True)),
        "theta_std": dict(zip(est.parameter_names, std, strict=True)),
        "unobservable": list(est.unobservable),
        "identifiable_combinations": [c.to_dict() for c in est.combinations],
        "physical_consistency": cons.to_dict(),
        "residual_rms": dict(zip(est.model.output_names, est.residual_rms, strict=True)),
        "noise_std": dict(zip(est.model.output_names, est.noise_std, strict=True)),
        "details": details,
        "warnings": est.all_warnings(),
    }
    return to_jsonable(out)
