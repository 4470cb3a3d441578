"""Which parameters can the data determine? Physical scales, undetermined directions, and
identifiability by marginal uncertainty.

A direction of the parameter space is *undetermined* when the data hold no information on it:
its standard error, computed from the noise level of the measurements, exceeds
:data:`UNDETERMINED_STD` times the physical scale. Every other direction is kept, and a
parameter is reported as a number when its own (marginal) standard error from the fit on the
kept directions is at most a fraction ``threshold`` of its scale. The scales come from the load
itself (its weight as seen by the sensors) and from the grasp geometry, so the judgement is
made against the noise and the physics, not against an arbitrary epsilon on the singular
values.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import ConfigError
from .types import STANDARD_GRAVITY

__all__ = [
    "GRAVITY_NORM",
    "PARTICIPATION_TOLERANCE",
    "DEFAULT_THRESHOLD",
    "UNDETERMINED_STD",
    "judge_parameters",
    "physical_scales",
    "Combination",
    "Identifiability",
    "judge_directions",
    "rref",
    "format_combination",
    "evaluate_combinations",
]

#: |g| of :data:`~loadid_cli.types.STANDARD_GRAVITY`, for a recording without gravity.
GRAVITY_NORM = float(np.linalg.norm(STANDARD_GRAVITY))
#: Default ``threshold``: a parameter is reported as a number when its marginal standard error is
#: at most this fraction of its parameter scale (a fifth: the data then tell the parameter's
#: size to within ±20 % of a plausible magnitude at 1σ, and from zero at 5σ).
DEFAULT_THRESHOLD = 0.2
#: A direction whose standard error exceeds this many physical scales is undetermined: the data
#: hold no information on it that a plausible magnitude would not outweigh 10⁴ to 1 (rank
#: deficient at the noise level). Only such directions are judged by participation.
UNDETERMINED_STD = 100.0
#: A parameter is not a number when more than this fraction of it (in scaled units) lies along
#: an undetermined direction.
PARTICIPATION_TOLERANCE = 1e-2


def physical_scales(
    names: tuple[str, ...] | list[str], mass: float, length: float, gravity: float = GRAVITY_NORM
) -> np.ndarray:
    """A plausible magnitude for each parameter.

    Parameters
    ----------
    names : sequence of str
        Parameter names (``m``, ``mc_x`` …, ``I_xx`` …, ``<sensor>/f_x`` …).
    mass : float
        Mass scale (kg), e.g. the weight seen by the sensors divided by g.
    length : float
        Length scale (m): the grasp size or the distance to the centre of mass.

    Returns
    -------
    ndarray
        ``m``: mass; ``mc_*``: mass·length; ``I_*``: mass·length²; force offsets: mass·g;
        torque offsets: mass·g·length.
    """
    out = np.empty(len(names))
    for j, name in enumerate(names):
        base = name.rsplit("/", 1)[-1]
        if name == "m":
            out[j] = mass
        elif name.startswith("mc_"):
            out[j] = mass * length
        elif name.startswith("I_"):
            out[j] = mass * length**2
        elif base.startswith("f_"):
            out[j] = mass * gravity
        elif base.startswith("t_"):
            out[j] = mass * gravity * length
        else:
            raise ConfigError(f"no physical scale for parameter {name!r}")
    return out


@dataclass(frozen=True)
class Combination:
    """A linear combination ``Σ wᵢ θᵢ`` of unobservable parameters that the data determine.

    Attributes
    ----------
    weights : dict of str to float
        Parameter name → weight (the leading weight is 1).
    value, std : float
        Its estimate and standard error (NaN until an estimator fills them in).
    """

    weights: dict[str, float]
    value: float = float("nan")
    std: float = float("nan")

    @property
    def expression(self) -> str:
        return format_combination(self.weights)

    def to_dict(self) -> dict:
        return {
            "expression": self.expression,
            "weights": dict(self.weights),
            "value": self.value,
            "std": self.std,
        }


def evaluate_combinations(
    combinations: tuple[Combination, ...] | list[Combination],
    names: tuple[str, ...] | list[str],
    theta: np.ndarray,
    covariance: np.ndarray,
) -> tuple[Combination, ...]:
    """The combinations with their values ``wᵀθ`` and standard errors ``√(wᵀ C w)``.

    ``theta`` and ``covariance`` are the full estimate (any minimum-norm choice along the
    unobservable directions: a determinable combination does not depend on it).
    """
    names = list(names)
    out = []
    for c in combinations:
        w = np.zeros(len(names))
        for name, val in c.weights.items():
            w[names.index(name)] = val
        out.append(Combination(weights=c.weights, value=float(w @ theta),
                               std=float(np.sqrt(max(w @ covariance @ w, 0.0)))))
    return tuple(out)


def format_combination(weights: dict[str, float]) -> str:
    """``0.71·arm1/f_x − 0.71·arm2/f_x`` from a weight mapping."""
    parts = []
    for k, (name, w) in enumerate(weights.items()):
        sign = "−" if w < 0 else "+"
        mag = abs(w)
        coef = "" if abs(mag - 1.0) < 5e-4 else f"{mag:.3g}·"
        if k == 0:
            parts.append(f"{'−' if w < 0 else ''}{coef}{name}")
        else:
            parts.append(f"{sign} {coef}{name}")
    return " ".join(parts)


@dataclass(frozen=True)
class Identifiability:
    """The outcome of :func:`judge_directions`.

    Attributes
    ----------
    singular_values : ndarray, shape (p,)
        Of the whitened regressor with columns multiplied by the physical scales.
    right_vectors : ndarray, shape (p, p)
        Columns are the right singular vectors (scaled coordinates), same order.
    scales : ndarray, shape (p,)
        The physical scales of the solve (the column scaling).
    direction_std : ndarray, shape (p,)
        Standard error along each right singular vector, in units of the scales.
    threshold : float
        A parameter is reported as a number when its marginal standard error is at most this
        fraction of its parameter scale.
    rank : int
        Number of kept directions: those the data constrain (``direction_std`` at most
        :data:`UNDETERMINED_STD`); the solution and covariance live on them.
    observable : ndarray of bool, shape (p,)
        Parameters reported as numbers: no share in an undetermined direction and a marginal
        standard error within ``threshold`` of their scale.
    null_space : ndarray, shape (p, p - rank)
        Undetermined directions in physical parameter coordinates (unit columns).
    combinations : tuple of Combination
        Determined combinations of the parameters that are not numbers on their own.
    parameter_scales : ndarray, shape (p,)
        The scales the marginal standard errors are judged against.
    marginal_std : ndarray, shape (p,)
        Marginal standard error of every parameter over its parameter scale (inf for a
        parameter in an undetermined direction).
    """

    singular_values: np.ndarray
    right_vectors: np.ndarray
    scales: np.ndarray
    direction_std: np.ndarray
    threshold: float
    rank: int
    observable: np.ndarray
    null_space: np.ndarray
    combinations: tuple[Combination, ...]
    parameter_scales: np.ndarray | None = None
    marginal_std: np.ndarray | None = None

    @property
    def kept(self) -> np.ndarray:
        """Boolean mask over the singular values: the kept directions."""
        mask = np.zeros(self.singular_values.size, dtype=bool)
        mask[: self.rank] = True
        return mask


def rref(a: np.ndarray, tol: float = 1e-10) -> np.ndarray:
    """Reduced row echelon form with partial pivoting (small matrices); zero rows dropped."""
    a = a.astype(float).copy()
    rows, cols = a.shape
    r = 0
    for c in range(cols):
        if r >= rows:
            break
        piv = r + int(np.argmax(np.abs(a[r:, c])))
        if abs(a[piv, c]) < tol:
            continue
        a[[r, piv]] = a[[piv, r]]
        a[r] /= a[r, c]
        for i in range(rows):
            if i != r:
                a[i] -= a[i, c] * a[r]
        r += 1
    return a[:r]


#: A term of a combination below this share of the largest (at the parameters' scales) is
#: left out.
_NEGLIGIBLE_TERM = 1e-4
#: Singular values below this fraction of the largest are round-off when the basis of the
#: determinable combinations is computed.
_BASIS_RCOND = 1e-8


def judge_directions(
    r_factor: np.ndarray,
    scales: np.ndarray,
    names: tuple[str, ...] | list[str],
    noise: float = 1.0,
    threshold: float = DEFAULT_THRESHOLD,
    *,
    parameter_scales: np.ndarray | None = None,
) -> Identifiability:
    """Find what a whitened least-squares problem determines.

    Parameters
    ----------
    r_factor : ndarray, shape (k, p)
        Any matrix with the same Gram matrix as the whitened regressor (its R factor, or the
        regressor itself): rows divided by the noise deviation of their channel.
    scales : ndarray, shape (p,)
        Physical scales of the parameters (:func:`physical_scales`): the column scaling.
    names : sequence of str
        Parameter names.
    noise : float
        Residual deviation in whitened units (1 when the whitening is exact; larger when
        the residuals are correlated in time or the weights were optimistic).
    threshold : float
        Largest marginal standard error, as a fraction of the parameter scale, of a parameter
        reported as a number (default :data:`DEFAULT_THRESHOLD`).
    parameter_scales : ndarray, shape (p,), optional
        The scales the marginal standard errors are judged against (default ``scales``).

    Notes
    -----
    With ``B = W Φ diag(s)`` = ``U Σ Vᵀ``, the estimate along the right singular vector
    ``v_i`` has standard error ``noise / σ_i`` in units of the scales (Menq and Borm,
    2.20–2.23, with "negligible σ" made precise against the noise).

    1. A direction is *undetermined* when that error exceeds :data:`UNDETERMINED_STD` scales:
       the data hold no information on it at all (rank deficient at the noise level). These
       are the only directions judged by participation: a parameter with more than
       :data:`PARTICIPATION_TOLERANCE` of its (scaled) weight along them is not a number.
    2. Every other direction is kept: the solution and the covariance live on them.
    3. A parameter is a number when, in addition, its *marginal* standard error from that
       covariance is at most ``threshold`` times its parameter scale. A parameter whose
       weakly determined direction it shares with others is judged by its own error, not by
       the direction's.
    4. The combinations of the remaining parameters that are orthogonal to every undetermined
       direction and whose standard error is within ``threshold`` of their scale (the
       generalised eigenvectors of the covariance against the scales) are determined; they
       are returned in reduced row echelon form (one leading parameter each).

    See :func:`judge_parameters` for step 3–4 with a covariance other than the classical
    ``noise² (BᵀB)⁺`` (the batch-means sandwich).
    """
    scales = np.asarray(scales, dtype=float)
    b = np.asarray(r_factor, dtype=float) * scales[None, :]
    p = b.shape[1]
    _, sv, vt = np.linalg.svd(b, full_matrices=False)
    if sv.size < p:
        sv = np.concatenate([sv, np.zeros(p - sv.size)])
        _, _, vt = np.linalg.svd(np.vstack([b, np.zeros((p - b.shape[0], p))]))
    v = vt.T
    with np.errstate(divide="ignore"):
        dstd = np.where(sv > 0, noise / np.where(sv > 0, sv, 1.0), np.inf)
    rank = int(np.sum(dstd <= UNDETERMINED_STD))
    null_scaled = v[:, rank:]
    null_phys = scales[:, None] * null_scaled
    if null_phys.size:
        null_phys = null_phys / np.linalg.norm(null_phys, axis=0, keepdims=True)
    base = Identifiability(
        singular_values=sv, right_vectors=v, scales=scales, direction_std=dstd,
        threshold=threshold, rank=rank, observable=np.zeros(p, dtype=bool),
        null_space=null_phys, combinations=(),
        parameter_scales=scales if parameter_scales is None else np.asarray(
            parameter_scales, dtype=float),
    )
    cov_kept = np.diag(dstd[:rank] ** 2)  # classical: noise² Σ⁻² in V coordinates
    return judge_parameters(base, cov_kept, names)


def judge_parameters(ident: Identifiability, cov_kept: np.ndarray,
                     names: tuple[str, ...] | list[str]) -> Identifiability:
    """Steps 3–4 of :func:`judge_directions` with a given covariance of the kept directions.

    Parameters
    ----------
    ident : Identifiability
    cov_kept : ndarray, shape (rank, rank)
        Covariance of the solution in the coordinates of the kept right singular vectors,
        in units of the scales (e.g. the batch-means sandwich).
    names : sequence of str

    Returns
    -------
    Identifiability
        ``ident`` with ``observable``, ``combinations`` and ``marginal_std`` set.
    """
    names = list(names)
    k = ident.rank
    v = ident.right_vectors
    s, ps = ident.scales, ident.parameter_scales
    vk = v[:, :k]
    cov_z = vk @ cov_kept[:k, :k] @ vk.T  # scaled coordinates, p × p
    participation = np.linalg.norm(v[:, k:], axis=1)
    determined_dir = participation <= PARTICIPATION_TOLERANCE
    with np.errstate(invalid="ignore"):
        marginal = np.sqrt(np.maximum(np.diag(cov_z), 0.0)) * s / ps
    marginal = np.where(determined_dir, marginal, np.inf)
    observable = determined_dir & (marginal <= ident.threshold)
    combos = _determined_combinations(ident, cov_z, ~observable, names)
    return replace(ident, observable=observable, combinations=combos, marginal_std=marginal)


def _determined_combinations(ident: Identifiability, cov_z: np.ndarray, hidden: np.ndarray,
                             names: list[str]) -> tuple[Combination, ...]:
    """Combinations of the ``hidden`` parameters that the data determine (see step 4)."""
    j_idx = np.flatnonzero(hidden)
    if not j_idx.size:
        return ()
    s, ps = ident.scales, ident.parameter_scales
    nj = ident.right_vectors[j_idx, ident.rank:]
    # c̃ (scaled coordinates, on J) is independent of the undetermined directions iff
    # c̃ ⊥ every null direction restricted to J
    if nj.size:
        u, sing, _ = np.linalg.svd(nj, full_matrices=True)
        r = int(np.sum(sing > _BASIS_RCOND * max(1.0, sing.max(initial=0.0))))
        q = u[:, r:]
    else:
        q = np.eye(j_idx.size)
    if q.shape[1] == 0:
        return ()
    # among those, the ones with std ≤ threshold × scale: c̃ᵀ C c̃ ≤ t² c̃ᵀ D² c̃
    d2 = np.diag((ps[j_idx] / s[j_idx]) ** 2)
    m = q.T @ cov_z[np.ix_(j_idx, j_idx)] @ q
    n = q.T @ d2 @ q
    from scipy.linalg import eigh  # imported where used: io.csv loads scipy beside the parse

    w, y = eigh(0.5 * (m + m.T), 0.5 * (n + n.T))
    keep = w <= ident.threshold**2
    if not np.any(keep):
        return ()
    basis = (q @ y[:, keep]).T / s[j_idx][None, :]  # rows: physical c on J
    rows = rref(basis)
    if rows.shape[0] == 1:
        # one combination: led by its largest term at the parameters' scales (readable)
        lead = int(np.argmax(np.abs(rows[0]) * ps[j_idx]))
        rows = rows / rows[0, lead]
        order = [lead] + [i for i in range(j_idx.size) if i != lead]
        rows, j_idx = rows[:, order], j_idx[order]
    combos = []
    for row in rows:
        # terms below 1e-4 of the largest at their parameter scale change the combination by
        # far less than its standard error: left out, so that the expression stays readable
        size = np.abs(row) * ps[j_idx]
        big = size > _NEGLIGIBLE_TERM * np.max(size)
        weights = {names[j_idx[i]]: float(row[i]) for i in np.flatnonzero(big)}
        if weights:
            combos.append(Combination(weights=weights))
    return tuple(combos)
