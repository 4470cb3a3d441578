"""Which parameters can the data determine? Physical scales and unobservable directions.

A direction of the parameter space is *unobservable* when the data determine it no better
than the parameter's own physical scale: its standard error, computed from the noise level
of the measurements, exceeds that scale. The scales come from the load itself (its weight as
seen by the sensors) and from the grasp geometry, so the judgement is made against the noise
and the physics, not against an arbitrary epsilon on the singular values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "GRAVITY_NORM",
    "PARTICIPATION_TOLERANCE",
    "physical_scales",
    "Combination",
    "Identifiability",
    "analyze",
    "format_combination",
    "evaluate_combinations",
]

GRAVITY_NORM = 9.81
#: A parameter is unobservable when more than this fraction of it (in scaled units) lies along
#: an unobservable direction.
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
            raise ValueError(f"no physical scale for parameter {name!r}")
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
    """The outcome of :func:`analyze`.

    Attributes
    ----------
    singular_values : ndarray, shape (p,)
        Of the whitened regressor with columns multiplied by the physical scales.
    right_vectors : ndarray, shape (p, p)
        Columns are the right singular vectors (scaled coordinates), same order.
    scales : ndarray, shape (p,)
        The physical scales used.
    direction_std : ndarray, shape (p,)
        Standard error along each right singular vector, in units of the scales.
    threshold : float
        A direction is unobservable when its ``direction_std`` exceeds this.
    rank : int
        Number of observable directions.
    observable : ndarray of bool, shape (p,)
        Parameters that do not lie along any unobservable direction.
    null_space : ndarray, shape (p, p - rank)
        Unobservable directions in physical parameter coordinates (unit columns).
    combinations : tuple of Combination
        Determinable combinations of the unobservable parameters.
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

    @property
    def kept(self) -> np.ndarray:
        """Boolean mask over the singular values: the observable directions."""
        mask = np.zeros(self.singular_values.size, dtype=bool)
        mask[: self.rank] = True
        return mask


def _rref(a: np.ndarray, tol: float = 1e-10) -> np.ndarray:
    """Reduced row echelon form with partial pivoting (small matrices)."""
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


def analyze(
    r_factor: np.ndarray,
    scales: np.ndarray,
    names: tuple[str, ...] | list[str],
    noise: float = 1.0,
    threshold: float = 1.0,
) -> Identifiability:
    """Find the unobservable directions of a whitened least-squares problem.

    Parameters
    ----------
    r_factor : ndarray, shape (k, p)
        Any matrix with the same Gram matrix as the whitened regressor (its R factor, or the
        regressor itself): rows divided by the noise deviation of their channel.
    scales : ndarray, shape (p,)
        Physical scales of the parameters (:func:`physical_scales`).
    names : sequence of str
        Parameter names.
    noise : float
        Residual deviation in whitened units (1 when the whitening is exact; larger when
        the residuals are correlated in time or the weights were optimistic).
    threshold : float
        Largest standard error, in units of the physical scale, of an observable direction.

    Notes
    -----
    With ``B = W Φ diag(s)`` = ``U Σ Vᵀ``, the estimate along the right singular vector
    ``v_i`` has standard error ``noise / σ_i`` in units of the scales. The direction is
    unobservable when ``noise / σ_i > threshold``: the data cannot tell its size from zero
    within the parameter's plausible magnitude. This is the numerical observability test of
    Menq and Borm (2.20–2.23) with "negligible σ" made precise against the noise.

    A parameter is reported unobservable when its weight in an unobservable direction exceeds
    :data:`PARTICIPATION_TOLERANCE`; the combinations of such parameters that are orthogonal
    to every unobservable direction are determinable and are returned in reduced row echelon
    form (one leading parameter each).
    """
    names = list(names)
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
    rank = int(np.sum(dstd <= threshold))
    null_scaled = v[:, rank:]
    participation = np.linalg.norm(null_scaled, axis=1)
    observable = participation <= PARTICIPATION_TOLERANCE
    # unobservable directions in physical coordinates: θ = s ∘ z
    null_phys = scales[:, None] * null_scaled
    if null_phys.size:
        null_phys = null_phys / np.linalg.norm(null_phys, axis=0, keepdims=True)
    combos: list[Combination] = []
    j_idx = np.flatnonzero(~observable)
    if j_idx.size and null_scaled.size:
        # c (physical) is determinable iff c · n_phys = 0 for every null direction; in scaled
        # coordinates (c̃ = c ∘ s) that is c̃ ⊥ null_scaled restricted to J.
        nj = null_scaled[j_idx]
        u, s, _ = np.linalg.svd(nj, full_matrices=True)
        r = int(np.sum(s > 1e-8 * max(1.0, s.max(initial=0.0))))
        basis_scaled = u[:, r:].T  # rows: c̃ restricted to J
        if basis_scaled.size:
            basis = basis_scaled / scales[j_idx][None, :]
            for row in _rref(basis):
                keep = np.abs(row) > 1e-9 * np.max(np.abs(row))
                weights = {names[j_idx[k]]: float(row[k]) for k in np.flatnonzero(keep)}
                if weights:
                    combos.append(Combination(weights=weights))
    return Identifiability(
        singular_values=sv,
        right_vectors=v,
        scales=scales,
        direction_std=dstd,
        threshold=threshold,
        rank=rank,
        observable=observable,
        null_space=null_phys,
        combinations=tuple(combos),
    )
