"""Observability and persistent excitation of an identification problem (report §2.1.4).

Before an estimate is believed, the motion must have excited every parameter. Two measures
are computed here from the stacked regressor ``Φ`` (all samples' rows on top of each other,
``n_rows × L``):

- the singular values of ``Φ`` and the *observability index* of Menq and Borm (2.23),
  ``O = (σ₁ ⋯ σ_L)^(1/L) / √M`` with ``M`` the number of samples;
- the persistent-excitation (PE) condition (2.16–2.17) over sliding windows: the smallest
  eigenvalue of ``Σ_{k∈window} φ_kᵀ φ_k``, and ``O`` per window.

Which parameters are unobservable is judged against the noise by
:mod:`loadid_cli.identifiability`, through the very estimator that ``loadid estimate`` runs,
so that the two commands always agree.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import EstimationError, NotExcitingError, OptionError
from .estimators.base import Estimate, Problem
from .estimators.batch import BatchLeastSquares
from .estimators.core import check_enough_data
from .identifiability import DEFAULT_THRESHOLD, Combination, format_combination, rref

__all__ = [
    "SCALINGS",
    "Observability",
    "ExcitationSeries",
    "observability_index",
    "numerical_rank",
    "column_scale",
    "r_factor",
    "singular_analysis",
    "analyze",
    "excitation_series",
    "check_excitation",
]

SCALINGS = ("raw", "normalized")
_CHUNK = 20000


def observability_index(singular_values: np.ndarray, n_samples: int, rank: int | None = None
                        ) -> float:
    """The observability index ``O = (σ₁ ⋯ σ_L)^(1/L) / √M`` of (2.23).

    Parameters
    ----------
    singular_values : ndarray, shape (L,)
        All ``L`` singular values of the stacked regressor (zeros included).
    n_samples : int
        ``M``, the number of samples (not of rows).
    rank : int, optional
        The numerical rank; ``O = 0`` when it is below ``L``.

    Notes
    -----
    The product of ``L`` singular values under- or overflows long before ``O`` does, so the
    geometric mean is taken as ``exp(mean(log σ))``. A zero singular value, or a rank below
    ``L``, gives ``O = 0``: some direction is not excited at all.
    """
    sv = np.asarray(singular_values, dtype=float)
    if sv.size == 0 or n_samples <= 0:
        return 0.0
    if (rank is not None and rank < sv.size) or np.any(sv <= 0):
        return 0.0
    return float(np.exp(np.mean(np.log(sv))) / np.sqrt(n_samples))


def numerical_rank(r: np.ndarray, n_rows: int) -> tuple[int, float]:
    """Rank of a regressor from a matrix with the same Gram matrix, independent of units.

    Parameters
    ----------
    r : ndarray, shape (k, L)
        The regressor or its R factor.
    n_rows : int
        Number of rows of the full regressor (sets the round-off tolerance).

    Returns
    -------
    rank : int
    tolerance : float
        Relative tolerance on the singular values of the column-equilibrated matrix.

    Notes
    -----
    A singular value counts when it exceeds ``max(n_rows, L) · ε · σ_max``, the round-off
    level of the SVD (the default of ``numpy.linalg.matrix_rank``). The test is made twice,
    on the matrix as given and with its columns scaled to unit norm (an all-zero column is a
    rank loss by itself), and the smaller rank is kept: the scaled test does not depend on
    the units of the parameters, the unscaled one catches a column that holds round-off
    only (a body-axis motion with ω_x = 0 leaves ~1e-16 in the I_xx column, which unit
    scaling would blow up; the unscaled test assumes that the parameters' units do not
    spread over more than about ten decades, which SI units of a payload never do). This
    is a *structural* rank; directions that are excited but
    drowned in noise are found by :mod:`loadid_cli.identifiability`.
    """
    r = np.asarray(r, dtype=float)
    p = r.shape[1]
    tol = max(n_rows, p) * np.finfo(float).eps
    norms = np.linalg.norm(r, axis=0)
    nonzero = norms > 0
    if not np.any(nonzero):
        return 0, tol
    sv = np.linalg.svd(r, compute_uv=False)
    raw_rank = int(np.sum(sv > tol * sv[0]))
    sv = np.linalg.svd(r[:, nonzero] / norms[nonzero], compute_uv=False)
    return min(raw_rank, int(np.sum(sv > tol * sv[0]))), tol


def column_scale(r: np.ndarray, n_samples: int, scaling: str) -> np.ndarray:
    """Multipliers of the regressor's columns for a scaling.

    ``raw``: ones (SI units, as in the report). ``normalized``: each column divided by its
    RMS per sample, ``‖Φ e_j‖ / √M``, so that every column has norm ``√M``; all-zero columns
    are left as they are.
    """
    if scaling not in SCALINGS:
        raise OptionError(f"scaling must be one of {SCALINGS}, not {scaling!r}")
    p = r.shape[1]
    if scaling == "raw":
        return np.ones(p)
    rms = np.linalg.norm(r, axis=0) / np.sqrt(max(n_samples, 1))
    return np.where(rms > 0, 1.0 / np.where(rms > 0, rms, 1.0), 1.0)


def singular_analysis(r: np.ndarray, n_samples: int, scaling: str = "raw",
                      n_rows: int | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, float]:
    """SVD of a regressor in a scaling, and its structural rank.

    Parameters
    ----------
    r : ndarray, shape (k, L)
        The stacked regressor, or any matrix with its Gram matrix (its R factor).
    n_samples : int
        ``M``.
    scaling : {'raw', 'normalized'}
    n_rows : int, optional
        Rows of the stacked regressor (default ``k``).

    Returns
    -------
    singular_values : ndarray, shape (L,)
        Descending, zero-padded to ``L``.
    vt : ndarray, shape (L, L)
        Right singular vectors (rows), scaled coordinates.
    column_scale : ndarray, shape (L,)
    rank : int
    tolerance : float
    """
    r = np.asarray(r, dtype=float)
    p = r.shape[1]
    if r.shape[0] < p:
        r = np.vstack([r, np.zeros((p - r.shape[0], p))])
    d = column_scale(r, n_samples, scaling)
    _, sv, vt = np.linalg.svd(r * d[None, :], full_matrices=False)
    rank, tol = numerical_rank(r, r.shape[0] if n_rows is None else n_rows)
    return sv, vt, d, rank, tol


def r_factor(problem: Problem, index: np.ndarray | None = None, chunk_size: int = _CHUNK
             ) -> tuple[np.ndarray, int]:
    """The triangular factor ``R`` of the stacked regressor over ``index`` (default: all).

    Returns ``R`` (L × L, zero-padded) and the number of rows of the stacked regressor.
    The regressor is built and reduced chunk by chunk (tall-skinny QR), so that neither the
    memory nor the accuracy suffers on long logs: ``Φ = QR`` has the singular values of
    ``R`` exactly, without squaring the condition number as ``ΦᵀΦ`` would.
    """
    idx = problem.index if index is None else index
    p = problem.model.n_parameters
    r = np.zeros((0, p))
    rows = 0
    for k in range(0, idx.size, chunk_size):
        phi, _ = problem.model.system(problem.recording, problem.kinematics,
                                      idx[k : k + chunk_size])
        a = phi.reshape(-1, p)
        rows += a.shape[0]
        r = np.linalg.qr(np.vstack([r, a]), mode="r")
    if r.shape[0] < p:
        r = np.vstack([r, np.zeros((p - r.shape[0], p))])
    return r, rows


def _null_directions(names: tuple[str, ...], unobservable: tuple[str, ...],
                     determinable: tuple[Combination, ...]) -> list[dict[str, float]]:
    """Unit unobservable directions, sparse and readable, from the determinable combinations.

    A direction ``n`` (physical coordinates, supported on the unobservable parameters) is
    unobservable iff every determinable combination ``c`` has ``c · n = 0``: the directions
    span the null space of the matrix of combinations. The basis is put in reduced row
    echelon form (so a parameter that is unobservable on its own comes out alone) and each
    vector is scaled to unit norm (``0.71·arm1/f_x − 0.71·arm2/f_x``).
    """
    j = [n for n in names if n in unobservable]
    if not j:
        return []
    c = np.array([[comb.weights.get(n, 0.0) for n in j] for comb in determinable]) \
        if determinable else np.zeros((0, len(j)))
    if c.shape[0]:
        _, s, vt = np.linalg.svd(c, full_matrices=True)
        rank = int(np.sum(s > 1e-9 * max(s.max(initial=0.0), 1e-300)))
        basis = vt[rank:]
    else:
        basis = np.eye(len(j))
    out = []
    for row in rref(basis):
        row = row / np.linalg.norm(row)
        lead = row[np.flatnonzero(np.abs(row) > 1e-9)[0]]
        row = row * np.sign(lead)
        out.append({j[k]: float(row[k]) for k in np.flatnonzero(np.abs(row) > 1e-6)})
    return out


@dataclass(frozen=True)
class Observability:
    """Observability of the parameters of one problem over one segment.

    Attributes
    ----------
    model : str
        Model kind (``single``, ``stacked``, ``net``).
    reference : str
    offsets : bool
    scaling : {'raw', 'normalized'}
    parameter_names : tuple of str
    singular_values : ndarray, shape (L,)
        Of the stacked regressor with its columns multiplied by :attr:`column_scale`,
        descending.
    right_vectors : ndarray, shape (L, L)
        Matching right singular vectors (columns), in the scaled coordinates.
    column_scale : ndarray, shape (L,)
        Ones for ``raw``; ``√M / ‖Φ e_j‖`` for ``normalized``.
    n_samples : int
        ``M``.
    n_rows : int
        Rows of the stacked regressor (``M`` times the outputs per sample).
    rank : int
        Number of observable directions: the structural rank (:func:`numerical_rank`), less
        the directions that the noise hides when they were judged.
    rank_tolerance : float
    structural_rank : int
        The rank from round-off alone (:func:`numerical_rank`), before the noise is judged.
    unobservable : tuple of str
        Parameters the data cannot determine, judged against the noise (as
        ``loadid estimate`` does).
    unobservable_directions : tuple of dict
        Unit directions of the parameter space that the data cannot determine (physical
        coordinates), each a mapping parameter → weight.
    identifiable_combinations : tuple of Combination
        Combinations of unobservable parameters that the data still determine, with their
        estimates.
    t_span : tuple of float
    warnings : tuple of str
    """

    model: str
    reference: str
    offsets: bool
    scaling: str
    parameter_names: tuple[str, ...]
    singular_values: np.ndarray
    right_vectors: np.ndarray
    column_scale: np.ndarray
    n_samples: int
    n_rows: int
    rank: int
    rank_tolerance: float
    structural_rank: int = -1
    unobservable: tuple[str, ...] = ()
    unobservable_directions: tuple[dict[str, float], ...] = ()
    identifiable_combinations: tuple[Combination, ...] = ()
    t_span: tuple[float, float] = (float("nan"), float("nan"))
    warnings: tuple[str, ...] = field(default=())

    @property
    def n_parameters(self) -> int:
        return len(self.parameter_names)

    @property
    def sigma_max(self) -> float:
        return float(self.singular_values[0])

    @property
    def sigma_min(self) -> float:
        return float(self.singular_values[-1])

    @property
    def condition_number(self) -> float:
        """``σ_max / σ_min``; infinite when the structural rank is deficient."""
        structural = self.rank if self.structural_rank < 0 else self.structural_rank
        if structural < self.n_parameters or self.sigma_min <= 0:
            return float("inf")
        return self.sigma_max / self.sigma_min

    @property
    def O(self) -> float:  # noqa: E743 - the report's symbol
        """The observability index (2.23), 0 when the rank is deficient."""
        return observability_index(self.singular_values, self.n_samples, self.rank)

    @property
    def unobservable_combinations(self) -> tuple[str, ...]:
        """The unobservable directions that involve several parameters, as expressions."""
        return tuple(format_combination(d) for d in self.unobservable_directions if len(d) > 1)

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``loadid observability --json``."""
        return {
            "model": self.model,
            "reference": self.reference,
            "offsets": self.offsets,
            "scaling": self.scaling,
            "n_parameters": self.n_parameters,
            "n_samples": self.n_samples,
            "n_rows": self.n_rows,
            "t_span": list(self.t_span),
            "parameter_names": list(self.parameter_names),
            "singular_values": self.singular_values,
            "sigma_max": self.sigma_max,
            "sigma_min": self.sigma_min,
            "condition_number": self.condition_number,
            "O": self.O,
            "rank": self.rank,
            "rank_tolerance": self.rank_tolerance,
            "structural_rank": self.structural_rank,
            "column_scale": dict(zip(self.parameter_names, self.column_scale, strict=True)),
            "unobservable": list(self.unobservable),
            "unobservable_combinations": [
                {"expression": format_combination(d), "weights": d}
                for d in self.unobservable_directions if len(d) > 1
            ],
            "identifiable_combinations": [c.to_dict() for c in self.identifiable_combinations],
            "warnings": list(self.warnings),
        }


def analyze(problem: Problem, *, scaling: str = "raw", judge_noise: bool = True,
            threshold: float = DEFAULT_THRESHOLD, chunk_size: int = _CHUNK,
            estimate: Estimate | None = None) -> Observability:
    """SVD, rank, observability index and unobservable parameters of a problem.

    Parameters
    ----------
    problem : Problem
        From :func:`loadid_cli.estimators.base.make_problem`.
    scaling : {'raw', 'normalized'}
        ``raw``: the regressor in SI units, as the report computes it. ``normalized``: its
        columns equilibrated (RMS 1 per sample), which gives a unit-independent condition
        number and an index ``O ≤ 1``.
    judge_noise : bool
        Find the unobservable parameters against the noise (from ``estimate``, or from one
        batch fit when none is given); False skips it (a noise-free study needs only the
        σ's).
    threshold : float
        The estimator's threshold: largest standard error, in units of the physical scale,
        of an observable direction (``loadid estimate --threshold``).
    chunk_size : int
        Samples per chunk of the tall-skinny QR.
    estimate : Estimate, optional
        The batch fit of ``problem`` (with ``threshold``) when the caller has it: its
        unobservable parameters are used instead of fitting again.

    Returns
    -------
    Observability

    Raises
    ------
    EstimationError
        With fewer equations than parameters.

    Notes
    -----
    With ``Φ D = U Σ Vᵀ`` (``D`` the column scale), (2.22)–(2.23) of the report. In the
    normalized scaling every column has norm ``√M``, so by Hadamard's inequality
    ``Π σ_i ≤ M^(L/2)`` and ``O ≤ 1``, with equality only for orthogonal columns; its
    condition number is the unit-free conditioning of the least-squares problem (the one an
    estimator that scales its columns faces). In the raw scaling ``O`` and the σ's carry the
    units of the parameters (kg, kg·m, kg·m², N, N·m) and change with them.

    "Unobservable" is not read off the σ's of either scaling: it is decided by
    :func:`loadid_cli.identifiability.judge_directions` through
    :class:`~loadid_cli.estimators.batch.BatchLeastSquares`, i.e. a direction is
    unobservable when its standard error, from the measured noise, exceeds the parameter's
    physical scale. This is what ``loadid estimate`` reports.

    References
    ----------
    .. [1] C.-H. Menq, J.-H. Borm, "Estimation and observability measure of parameter errors
       in a robot kinematic model", 1991.
    """
    check_enough_data(problem)
    r, rows = r_factor(problem, chunk_size=chunk_size)
    return _from_r(problem, r, rows, scaling, judge_noise, threshold, estimate)


def _from_r(problem: Problem, r: np.ndarray, rows: int, scaling: str, judge_noise: bool,
            threshold: float, estimate: Estimate | None = None) -> Observability:
    model = problem.model
    n = problem.n_samples
    sv, vt, d, rank, tol = singular_analysis(r, n, scaling, rows)
    structural = rank
    unobs: tuple[str, ...] = ()
    dirs: tuple[dict[str, float], ...] = ()
    combos: tuple[Combination, ...] = ()
    warnings = tuple(problem.warnings)
    if judge_noise:
        est = (estimate if estimate is not None
               else BatchLeastSquares(threshold=threshold).fit(problem))
        unobs = est.unobservable
        combos = est.combinations
        dirs = tuple(_null_directions(model.parameter_names, unobs, combos))
        warnings = tuple(est.warnings)
        # a direction the noise leaves undetermined is as good as structurally absent:
        # O = 0; a weakly determined one (its parameters null by their marginal errors) is
        # kept by the estimator and counts
        kept = est.details.rank if est.details is not None else model.n_parameters - len(dirs)
        rank = min(rank, kept)
    t = problem.t
    return Observability(
        model=model.kind, reference=model.reference, offsets=model.offsets, scaling=scaling,
        parameter_names=model.parameter_names, singular_values=sv, right_vectors=vt.T,
        column_scale=d, n_samples=n, n_rows=rows, rank=rank, rank_tolerance=tol,
        structural_rank=structural, unobservable=unobs, unobservable_directions=dirs,
        identifiable_combinations=combos,
        t_span=(float(t[0]), float(t[-1])), warnings=warnings,
    )


@dataclass(frozen=True)
class ExcitationSeries:
    """The persistent-excitation condition (2.17) over sliding windows.

    Attributes
    ----------
    t_start, t_end : ndarray, shape (K,)
        Window bounds (s); a window holds the samples with ``t_start <= t < t_end``.
    n_samples : ndarray of int, shape (K,)
    lambda_min : ndarray, shape (K,)
        Smallest eigenvalue of ``Σ φ_kᵀ φ_k`` over the window, in the scaling's units.
    sigma_min, sigma_max : ndarray, shape (K,)
        Extreme singular values of the window's stacked regressor.
    O : ndarray, shape (K,)
        Observability index of the window (2.23).
    rank : ndarray of int, shape (K,)
    scaling : str
    window, step : float
        In seconds.
    """

    t_start: np.ndarray
    t_end: np.ndarray
    n_samples: np.ndarray
    lambda_min: np.ndarray
    sigma_min: np.ndarray
    sigma_max: np.ndarray
    O: np.ndarray  # the report's symbol
    rank: np.ndarray
    scaling: str
    window: float
    step: float

    COLUMNS = ("t_start", "t_end", "n_samples", "lambda_min", "sigma_min", "sigma_max", "O",
               "rank")

    def __len__(self) -> int:
        return int(self.t_start.size)

    def to_csv(self) -> str:
        """The series as CSV text, one window a row."""
        buf = io.StringIO()
        buf.write(",".join(self.COLUMNS) + "\n")
        for k in range(len(self)):
            vals = [getattr(self, c)[k] for c in self.COLUMNS]
            buf.write(",".join(
                str(int(v)) if c in ("n_samples", "rank") else repr(float(v))
                for c, v in zip(self.COLUMNS, vals, strict=True)) + "\n")
        return buf.getvalue()

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {c: getattr(self, c) for c in self.COLUMNS}
        out.update(scaling=self.scaling, window=self.window, step=self.step)
        return out


def excitation_series(
    problem: Problem,
    window: float,
    step: float | None = None,
    *,
    scaling: str = "raw",
    column_scale_: np.ndarray | None = None,
) -> ExcitationSeries:
    """Smallest eigenvalue of the windowed information matrix and ``O`` per window.

    Parameters
    ----------
    problem : Problem
    window : float
        Window length ``T`` (s). It is rounded to a whole number of steps.
    step : float, optional
        Shift between windows (s); default ``window / 2``.
    scaling : {'raw', 'normalized'}
        ``normalized`` uses the column scale of the *whole* segment, so that the windows
        stay comparable with one another.
    column_scale_ : ndarray, optional
        A column scale to use instead (from :attr:`Observability.column_scale`).

    Returns
    -------
    ExcitationSeries

    Raises
    ------
    EstimationError
        When the window is not positive or longer than the segment.

    Notes
    -----
    The discrete PE condition (2.17) asks ``C_d(t) = Σ_{k=t}^{t+T} φ_kᵀ φ_k ≥ α I`` for some
    ``α > 0`` and every ``t``; ``λ_min(C_d)`` is the largest such ``α`` for a window, and its
    time series shows when the log was exciting. The segment is cut into blocks of one step;
    each block is reduced to its R factor and a window's factor is the QR of its blocks'
    factors stacked, so ``λ_min = σ_min(R)²`` is computed without ever forming ``C_d``.
    """
    if not (np.isfinite(window) and window > 0):
        raise EstimationError(f"--window must be a positive number of seconds, not {window}")
    step = window / 2 if step is None else step
    if not (np.isfinite(step) and step > 0):
        raise EstimationError(f"--step must be a positive number of seconds, not {step}")
    t = problem.t
    span = t[-1] - t[0]
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    if step < dt:  # also keeps the number of windows (span / step) bounded
        raise EstimationError(
            f"{problem.recording.source}: --step {step:g} s is shorter than the sample period "
            f"({dt:g} s)")
    n_steps = max(1, int(round(window / step)))
    if n_steps * step > span + 1e-12 * max(1.0, abs(span)):
        raise EstimationError(
            f"{problem.recording.source}: --window {window:g} s is longer than the segment "
            f"({span:g} s)")
    p = problem.model.n_parameters
    n_blocks = int(np.floor(span / step + 1e-9))
    edges = t[0] + step * np.arange(n_blocks + 1)
    which = np.floor((t - t[0]) / step + 1e-9).astype(int)
    blocks = []
    for b in range(n_blocks):
        sel = problem.index[which == b]
        if sel.size:
            rb, rows = r_factor(problem, sel)
        else:
            rb, rows = np.zeros((p, p)), 0
        blocks.append((rb, rows, sel.size))
    if column_scale_ is None:
        full = np.linalg.qr(np.vstack([b[0] for b in blocks]), mode="r") if blocks else \
            np.zeros((p, p))
        column_scale_ = column_scale(full, problem.n_samples, scaling)
    d = np.asarray(column_scale_, dtype=float)
    k_windows = n_blocks - n_steps + 1
    out = {c: np.zeros(max(k_windows, 0)) for c in ExcitationSeries.COLUMNS}
    for k in range(max(k_windows, 0)):
        part = blocks[k : k + n_steps]
        rw = np.linalg.qr(np.vstack([b[0] for b in part]), mode="r")
        rows = sum(b[1] for b in part)
        m = sum(b[2] for b in part)
        sv = np.linalg.svd(rw * d[None, :], compute_uv=False)
        rank, _ = numerical_rank(rw, max(rows, 1))
        out["t_start"][k] = edges[k]
        out["t_end"][k] = edges[k] + n_steps * step
        out["n_samples"][k] = m
        out["sigma_min"][k] = sv[-1] if rank == p else 0.0
        out["sigma_max"][k] = sv[0]
        out["lambda_min"][k] = out["sigma_min"][k] ** 2
        out["O"][k] = observability_index(sv, m, rank) if m else 0.0
        out["rank"][k] = rank
    return ExcitationSeries(
        t_start=out["t_start"], t_end=out["t_end"], n_samples=out["n_samples"].astype(int),
        lambda_min=out["lambda_min"], sigma_min=out["sigma_min"], sigma_max=out["sigma_max"],
        O=out["O"], rank=out["rank"].astype(int), scaling=scaling, window=n_steps * step,
        step=step,
    )


def check_excitation(obs: Observability, *, require_O: float | None = None,
                     require_sigma_min: float | None = None, source: str = "log") -> None:
    """Raise :class:`~loadid_cli.errors.NotExcitingError` when a gate fails.

    Parameters
    ----------
    obs : Observability
    require_O : float, optional
        Smallest acceptable observability index (in ``obs.scaling``).
    require_sigma_min : float, optional
        Smallest acceptable singular value (in ``obs.scaling``).
    source : str
        Name of the log, for the message.
    """
    def why() -> str:
        if obs.unobservable:
            shown = ", ".join(obs.unobservable[:6]) + (" …" if len(obs.unobservable) > 6 else "")
            return f"; unobservable: {shown}"
        return ""

    if require_O is not None and not obs.O >= require_O:
        raise NotExcitingError(
            f"{source}: not exciting enough: observability index O = {obs.O:.4g} "
            f"({obs.scaling} scaling, rank {obs.rank}/{obs.n_parameters}) is below the "
            f"required {require_O:g}{why()}")
    if require_sigma_min is not None and not obs.sigma_min >= require_sigma_min:
        raise NotExcitingError(
            f"{source}: not exciting enough: smallest singular value {obs.sigma_min:.4g} "
            f"({obs.scaling} scaling) is below the required {require_sigma_min:g}{why()}")
