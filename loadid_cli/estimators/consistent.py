"""Physically consistent estimates: least squares over the rigid bodies that can exist.

The unconstrained fit ``θ̂`` with information ``J`` (p × p, physical units) summarises the
data: for linear least squares ``‖A θ − b‖² = (θ − θ̂)ᵀ J (θ − θ̂) + const`` with ``J = AᵀA``
(whitened rows), so the constrained fit needs nothing else. It minimises

    ½ (θ − θ̂)ᵀ J (θ − θ̂) + (γ/2) d(P(θ), P₀)²

over the ten inertial parameters with a positive definite pseudo-inertia ``P(θ)`` (Wensing,
Kim and Slotine), the sensor offsets staying free; the second term is there only with a
prior ``P₀`` (:mod:`loadid_cli.priors`). The inertial parameters are written in the
log-Cholesky coordinates of Rucker and Wensing, which map R¹⁰ one to one onto the positive
definite pseudo-inertias, and the problem is solved by ``scipy.optimize.least_squares``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from ..errors import EstimationError, LoadidError
from ..identifiability import GRAVITY_NORM, physical_scales
from ..priors import BoxPrior, PriorSpec, box_inertia
from .base import Estimate, Problem, inertial_quantities
from .core import load_scales

__all__ = [
    "ConsistentEstimate",
    "fit_consistent",
    "consistent_from_estimate",
    "pseudo_inertia",
    "theta_from_pseudo",
    "log_cholesky_to_theta",
    "theta_to_log_cholesky",
    "geodesic_distance",
    "QUANTITY_KEYS",
    "DATA_SHARE_DATA",
    "DATA_SHARE_PRIOR",
]

#: A quantity comes from the data when at least this share of its information does.
DATA_SHARE_DATA = 0.9
#: ... and from the prior when at most this share does; in between, from both.
DATA_SHARE_PRIOR = 0.1
#: Relative size below which an eigenvalue of the scaled pseudo-inertia is at its bound.
_ACTIVE_TOL = 1e-6
#: Regularisation of the covariance in units of the physical scales (a direction that only
#: it determines has a standard error of 10⁶ scales: undetermined).
_EPS_COV = 1e-12
#: Pull towards the start along directions that nothing determines (uniqueness only), in
#: units of the physical scales; without a prior only.
_EPS_PULL = 1e-10
#: Duality gap (units of χ²) at which the barrier method stops.
_BARRIER_GAP = 1e-8

_AXES = "xyz"
_PAIRS = [(i, j) for i in range(3) for j in range(3)]
#: Names of the reported quantities, in the order of :func:`_quantity_vector`.
QUANTITY_KEYS: tuple[str, ...] = (
    "mass", *(f"com_{a}" for a in _AXES),
    *(f"inertia_com_{_AXES[i]}{_AXES[j]}" for i, j in _PAIRS),
    *(f"inertia_origin_{_AXES[i]}{_AXES[j]}" for i, j in _PAIRS),
)
_URDF_KEYS = {"mass": "mass", "com_x": "origin x", "com_y": "origin y", "com_z": "origin z",
              "inertia_com_xx": "ixx", "inertia_com_xy": "ixy", "inertia_com_xz": "ixz",
              "inertia_com_yy": "iyy", "inertia_com_yz": "iyz", "inertia_com_zz": "izz"}


# -- pseudo-inertia and log-Cholesky coordinates ----------------------------------------------
def pseudo_inertia(theta10: np.ndarray) -> np.ndarray:
    """The 4 × 4 pseudo-inertia of the ten inertial parameters.

    Notes
    -----
    ``P = [[Σ, h], [hᵀ, m]]`` with ``h = m c`` and the second moment ``Σ = ∫ r rᵀ dm
    = ½ tr(I) E₃ − I`` (``I`` about the origin). A rigid body exists if and only if ``P`` is
    positive semidefinite [1]_ (definite for a body with volume).

    References
    ----------
    .. [1] P. M. Wensing, S. Kim, J.-J. E. Slotine, "Linear matrix inequalities for physically
       consistent inertial parameter identification: a statistical perspective on the mass
       distribution", IEEE Robotics and Automation Letters 3(1), 2018 (arXiv 2017).
    """
    m = theta10[0]
    h = np.asarray(theta10[1:4], float)
    ixx, ixy, ixz, iyy, iyz, izz = theta10[4:10]
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], float)
    out = np.empty((4, 4))
    out[:3, :3] = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    out[:3, 3] = out[3, :3] = h
    out[3, 3] = m
    return out


def theta_from_pseudo(p: np.ndarray) -> np.ndarray:
    """The ten inertial parameters of a (symmetric) pseudo-inertia: ``I = tr(Σ) E₃ − Σ``."""
    p = 0.5 * (p + p.T)
    sigma = p[:3, :3]
    inertia = np.trace(sigma) * np.eye(3) - sigma
    return np.r_[p[3, 3], p[:3, 3], inertia[0, 0], inertia[0, 1], inertia[0, 2],
                 inertia[1, 1], inertia[1, 2], inertia[2, 2]]


def _upper(x: np.ndarray) -> np.ndarray:
    """The upper-triangular factor ``U`` of the log-Cholesky coordinates ``x``."""
    a, d1, d2, d3, s12, s23, s13, t1, t2, t3 = x
    return np.exp(a) * np.array([[np.exp(d1), s12, s13, t1],
                                 [0.0, np.exp(d2), s23, t2],
                                 [0.0, 0.0, np.exp(d3), t3],
                                 [0.0, 0.0, 0.0, 1.0]])


def _upper_derivatives(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``∂U/∂x_k``, shape (10, 4, 4)."""
    a = x[0]
    du = np.zeros((10, 4, 4))
    du[0] = u
    for k, i in ((1, 0), (2, 1), (3, 2)):
        du[k, i, i] = np.exp(a + x[k])
    for k, (i, j) in zip(range(4, 10), ((0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3)),
                         strict=True):
        du[k, i, j] = np.exp(a)
    return du


def _reverse_cholesky(p: np.ndarray) -> np.ndarray:
    """Upper-triangular ``U`` with positive diagonal and ``U Uᵀ = p`` (p positive definite)."""
    flip = np.eye(p.shape[0])[::-1]
    low = np.linalg.cholesky(flip @ p @ flip)
    return flip @ low @ flip


def log_cholesky_to_theta(x: np.ndarray) -> np.ndarray:
    """Inertial parameters of the log-Cholesky coordinates ``x``.

    Parameters
    ----------
    x : ndarray, shape (10,)
        ``(α, d₁, d₂, d₃, s₁₂, s₂₃, s₁₃, t₁, t₂, t₃)``.

    Notes
    -----
    ``P = U Uᵀ`` with ``U = e^α [[e^{d₁}, s₁₂, s₁₃, t₁], [0, e^{d₂}, s₂₃, t₂],
    [0, 0, e^{d₃}, t₃], [0, 0, 0, 1]]`` [1]_. Then ``m = e^{2α}``, ``h = m t`` (the published
    Eq. 9 omits the factor m on the first moment; the correction is checked numerically in
    the tests) and ``Σ = m (L Lᵀ + t tᵀ)`` with ``L`` the upper-left 3 × 3 of ``U e^{−α}``.
    Every positive definite pseudo-inertia has exactly one such ``x``.

    References
    ----------
    .. [1] C. Rucker, P. M. Wensing, "Smooth parameterization of rigid-body inertia", IEEE
       Robotics and Automation Letters 7(2), 2022.
    """
    u = _upper(np.asarray(x, float))
    return theta_from_pseudo(u @ u.T)


def theta_to_log_cholesky(theta10: np.ndarray) -> np.ndarray:
    """Log-Cholesky coordinates of consistent inertial parameters (P positive definite).

    Raises
    ------
    numpy.linalg.LinAlgError
        When the pseudo-inertia is not positive definite.
    """
    u = _reverse_cholesky(pseudo_inertia(theta10))
    a = np.log(u[3, 3])
    v = u / u[3, 3]
    return np.r_[a, np.log(v[0, 0]), np.log(v[1, 1]), np.log(v[2, 2]), v[0, 1], v[1, 2],
                 v[0, 2], v[0, 3], v[1, 3], v[2, 3]]


def _theta_jacobian(x: np.ndarray) -> np.ndarray:
    """``∂θ/∂x`` (10 × 10) of :func:`log_cholesky_to_theta`: ``dP = dU Uᵀ + U dUᵀ``."""
    u = _upper(x)
    du = _upper_derivatives(x, u)
    return np.column_stack([theta_from_pseudo(d @ u.T + u @ d.T) for d in du])


def geodesic_distance(p: np.ndarray, p0: np.ndarray) -> float:
    """The affine-invariant Riemannian distance ``‖log(P₀^{−½} P P₀^{−½})‖_F``.

    Notes
    -----
    ``d(P, P₀)² = Σ_i log² λ_i`` over the eigenvalues of ``P₀⁻¹ P``: the geometric distance
    between pseudo-inertias that Lee and Park [1]_ propose for regularising inertial
    identification. It does not depend on the frame or the units,
    ``d(X P Xᵀ, X P₀ Xᵀ) = d(P, P₀)``, it tends to infinity at the boundary of the cone of
    positive definite matrices, and near ``P₀`` it is ``‖P₀^{−½} (P − P₀) P₀^{−½}‖_F``.

    References
    ----------
    .. [1] T. Lee, F. C. Park, "A geometric algorithm for robust multibody inertial parameter
       identification", IEEE Robotics and Automation Letters 3(3), 2018.
    """
    lam = np.linalg.eigvals(np.linalg.solve(p0, p)).real
    if np.any(lam <= 0):
        return float("inf")
    return float(np.sqrt(np.sum(np.log(lam) ** 2)))


# -- residuals of the fit --------------------------------------------------------------------
def _shape_factor(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``L`` (upper-left 3 × 3 of ``U e^{−α}``), ``∂L/∂x``, ``log diag L`` and its derivative.

    ``Σ_c / m = L Lᵀ``: the second moment about the centre of mass per unit mass.
    """
    a, d1, d2, d3, s12, s23, s13 = x[:7]
    lmat = np.array([[np.exp(d1), s12, s13], [0.0, np.exp(d2), s23], [0.0, 0.0, np.exp(d3)]])
    dl = np.zeros((10, 3, 3))
    for k, i in ((1, 0), (2, 1), (3, 2)):
        dl[k, i, i] = np.exp(x[k])
    for k, (i, j) in ((4, (0, 1)), (5, (1, 2)), (6, (0, 2))):
        dl[k, i, j] = 1.0
    dlog = np.zeros((3, 10))
    dlog[0, 1] = dlog[1, 2] = dlog[2, 3] = 1.0
    return lmat, dl, np.array([d1, d2, d3]), dlog


def _full_factor(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``U`` and ``∂U/∂x``: ``P = U Uᵀ``."""
    u = _upper(x)
    return u, _upper_derivatives(x, u)


def _shape_factor(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``L`` (upper-left 3 × 3 of ``U e^{−α}``) and ``∂L/∂x``: ``Σ_c / m = L Lᵀ``, the second
    moment about the centre of mass per unit mass."""
    lmat = _upper(np.r_[0.0, x[1:]])[:3, :3]
    dl = np.zeros((10, 3, 3))
    for k, i in ((1, 0), (2, 1), (3, 2)):
        dl[k, i, i] = np.exp(x[k])
    for k, (i, j) in ((4, (0, 1)), (5, (1, 2)), (6, (0, 2))):
        dl[k, i, j] = 1.0
    return lmat, dl


@dataclass(frozen=True)
class _PriorTerm:
    """The prior's squared geodesic distance as a sum of squares.

    With ``P₀ = L₀ L₀ᵀ`` and ``M = L₀⁻¹ U``, ``P₀^{−½} P P₀^{−½}`` is similar to
    ``S = M Mᵀ``, so ``d² = ‖log S‖²_F``: the residuals are the entries of ``log S`` (the
    off-diagonal ones times √2), weighted by √γ. The derivative of the matrix logarithm at
    ``S = V Λ Vᵀ`` is ``V (Γ ∘ Vᵀ dS V) Vᵀ`` with ``Γ_ij = (log λ_i − log λ_j)/(λ_i − λ_j)``
    (``1/λ_i`` on the diagonal; Daleckii–Krein). The full prior compares the 4 × 4
    pseudo-inertias; the shape prior (a box that moves with the estimate) compares
    ``Σ_c/m = L Lᵀ`` with the box's, ``diag(L_x², L_y², L_z²)/12``.
    """

    l0_inv: np.ndarray
    weight: float
    shape_only: bool

    @classmethod
    def of(cls, prior: PriorSpec) -> _PriorTerm:
        if isinstance(prior, BoxPrior):
            p0 = np.diag(np.square(prior.sides)) / 12.0
        else:
            p0 = pseudo_inertia(prior.theta10())
        return cls(np.linalg.inv(_reverse_cholesky(p0)), float(prior.weight),
                   isinstance(prior, BoxPrior))

    def residuals(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u, du = (_shape_factor if self.shape_only else _full_factor)(x)
        n = u.shape[0]
        m = self.l0_inv @ u
        dm = np.einsum("ij,kjl->kil", self.l0_inv, du)
        lam, v = np.linalg.eigh(m @ m.T)
        lam = np.maximum(lam, 1e-300)
        loglam = np.log(lam)
        diff = lam[:, None] - lam[None, :]
        close = np.abs(diff) <= 1e-9 * lam[:, None]
        gamma = np.where(close, 1.0 / lam[:, None],
                         (loglam[:, None] - loglam[None, :]) / np.where(close, 1.0, diff))
        logs = (v * loglam) @ v.T
        ds = np.einsum("kij,lj->kil", dm, m) + np.einsum("ij,klj->kil", m, dm)
        dlogs = np.einsum("ia,kab,jb->kij", v, gamma * np.einsum("ai,kab,bj->kij", v, ds, v),
                          v)
        iu = np.triu_indices(n, 1)
        di = np.arange(n)
        r = np.r_[logs[di, di], np.sqrt(2.0) * logs[iu]]
        jac = np.vstack([dlogs[:, di, di].T, np.sqrt(2.0) * dlogs[:, iu[0], iu[1]].T])
        sw = np.sqrt(self.weight)
        return sw * r, sw * jac

    def distance(self, x: np.ndarray) -> float:
        r, _ = self.residuals(x)
        return float(np.sqrt(r @ r / self.weight))

    def information(self, x: np.ndarray) -> np.ndarray:
        """Gauss–Newton information of the prior in θ: ``D⁻ᵀ J_rᵀ J_r D⁻¹``, ``D = ∂θ/∂x``."""
        _, jr = self.residuals(x)
        dinv = np.linalg.inv(_theta_jacobian(x))
        g = jr @ dinv
        return g.T @ g


# -- the result ------------------------------------------------------------------------------
@dataclass(frozen=True)
class ConsistentEstimate:
    """A physically consistent estimate, with where each number came from.

    Attributes
    ----------
    parameter_names : tuple of str
    theta : ndarray, shape (p,)
        The constrained solution (every component a number; see :attr:`determined`).
    covariance : ndarray, shape (p, p)
        First-order covariance on the active face of the constraint (see
        :func:`fit_consistent`, Notes).
    active_constraints : tuple of str
        The bounds the solution lies on, in words (empty with a prior: the distance keeps
        the solution inside).
    values, std : dict of str to float
        Every quantity of :data:`QUANTITY_KEYS` and every offset, NaN when not determined.
    source : dict of str to str
        Same keys: ``data``, ``prior``, ``both``, ``constraint`` (the bound alone fixes it)
        or ``none`` (nothing determines it; the value is NaN).
    data_share : dict of str to float
        The share of each quantity's posterior information that comes from the data.
    prior : InertialPrior, BoxPrior or None
    details : dict
        Solver status, cost, distance from the prior, the unconstrained start's
        consistency.
    """

    parameter_names: tuple[str, ...]
    theta: np.ndarray
    covariance: np.ndarray
    active_constraints: tuple[str, ...]
    values: dict[str, float]
    std: dict[str, float]
    source: dict[str, str]
    data_share: dict[str, float]
    prior: PriorSpec | None = None
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def determined(self) -> dict[str, bool]:
        return {k: s != "none" for k, s in self.source.items()}

    @property
    def complete(self) -> bool:
        """Mass, centre of mass and inertia all determined: a payload model exists."""
        keys = [k for k in QUANTITY_KEYS if not k.startswith("inertia_origin")]
        return all(self.source[k] != "none" for k in keys)

    def prior_entries(self) -> dict[str, list[str]]:
        """URDF entries set by the prior alone, and by the prior and the data together."""
        out: dict[str, list[str]] = {"prior": [], "both": []}
        for key, name in _URDF_KEYS.items():
            if self.source[key] in out:
                out[self.source[key]].append(name)
        return out

    def urdf_note(self) -> str:
        """The URDF comment: where the entries came from (naming those the prior set)."""
        if self.prior is None:
            bounds = "; ".join(self.active_constraints)
            return ("physically consistent estimate, every entry from the data"
                    + (f"; on the bound: {bounds}" if bounds else ""))
        e = self.prior_entries()
        parts = [f"physically consistent estimate with the prior {self.prior.source}"]
        parts.append("entries set by the prior: " + (", ".join(e["prior"]) or "none"))
        if e["both"]:
            parts.append("by the prior and the data: " + ", ".join(e["both"]))
        parts.append("all other entries by the data")
        return "; ".join(parts)

    def _matrix(self, prefix: str, table: dict) -> np.ndarray:
        return np.array([[table[f"{prefix}_{_AXES[i]}{_AXES[j]}"] for j in range(3)]
                         for i in range(3)])

    def _prior_dict(self) -> dict[str, Any] | None:
        pr = self.prior
        if pr is None:
            return None
        if isinstance(pr, BoxPrior):
            # the box moves with the estimate: its mass and centre of mass are the estimate's
            m = self.values["mass"]
            return {"source": pr.source, "kind": "box", "weight": pr.weight,
                    "sides": list(pr.sides), "mass": m,
                    "com": [self.values[f"com_{a}"] for a in _AXES],
                    "inertia_com": box_inertia(m, pr.sides).tolist()
                    if np.isfinite(m) else None}
        return {"source": pr.source, "kind": "body", "weight": pr.weight, "mass": pr.mass,
                "com": np.asarray(pr.com).tolist(),
                "inertia_com": np.asarray(pr.inertia_com).tolist()}

    def to_dict(self) -> dict[str, Any]:
        """The ``consistent`` object of ``loadid estimate --json``."""
        def block(table: dict) -> dict[str, Any]:
            offs: dict[str, list] = {}
            for name in self.parameter_names[10:]:
                owner = name.rsplit("/", 1)[0]
                offs.setdefault(owner, []).append(table[name])
            return {"mass": table["mass"], "com": [table[f"com_{a}"] for a in _AXES],
                    "inertia_com": self._matrix("inertia_com", table).tolist(),
                    "inertia_origin": self._matrix("inertia_origin", table).tolist(),
                    "offsets": offs}

        out = block(self.values)
        out["std"] = block(self.std)
        out["source"] = block(self.source)
        out["data_share"] = block(self.data_share)
        out["active_constraints"] = list(self.active_constraints)
        out["prior"] = self._prior_dict()
        ic = self._matrix("inertia_com", self.values)
        out["principal_moments"] = (np.linalg.eigvalsh(0.5 * (ic + ic.T)).tolist()
                                    if np.all(np.isfinite(ic)) else None)
        out["details"] = dict(self.details)
        return out


# -- the fit ---------------------------------------------------------------------------------
def _default_scales(theta_hat: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """Physical scales from the estimate itself: its mass and its distance to the com."""
    mass = max(abs(float(theta_hat[0])), 0.05)
    length = 0.1
    if abs(theta_hat[0]) > 1e-3:
        length = max(length, min(float(np.linalg.norm(theta_hat[1:4] / theta_hat[0])), 5.0))
    return physical_scales(names, mass, length, GRAVITY_NORM)


def _psd_pinv(a: np.ndarray, scales: np.ndarray, rcond: float = 1e-12) -> np.ndarray:
    """Pseudo-inverse of a positive semidefinite matrix, cut in scaled coordinates."""
    if a.size == 0:
        return a.copy()
    d = np.asarray(scales, float)
    w, v = np.linalg.eigh(d[:, None] * a * d[None, :])
    keep = w > rcond * max(w.max(), 1e-300)
    inv = (v[:, keep] / w[keep]) @ v[:, keep].T
    return d[:, None] * inv * d[None, :]


def _pseudo_units(scales: np.ndarray) -> np.ndarray:
    """``√m_s (L, L, L, 1)``: the pseudo-inertia's natural units from the mass and length
    scales (``scales[0]`` is the mass scale, ``scales[1]`` the first moments' ``m_s L``)."""
    length = scales[1] / scales[0]
    return np.sqrt(scales[0]) * np.array([length, length, length, 1.0])


def _scaled_pseudo(p: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """``D⁻¹ P D⁻¹`` with ``D = diag(`` :func:`_pseudo_units` ``)``: entries of order one."""
    dd = _pseudo_units(scales)
    return p / dd[:, None] / dd[None, :]


def _start(theta_hat10: np.ndarray, scales: np.ndarray) -> tuple[np.ndarray, bool]:
    """Log-Cholesky start: θ̂ itself when consistent, else its pseudo-inertia clipped."""
    p = pseudo_inertia(theta_hat10)
    ps = _scaled_pseudo(p, scales)
    w, v = np.linalg.eigh(ps)
    if w[0] > _ACTIVE_TOL * max(w[-1], 1e-300):
        try:
            return theta_to_log_cholesky(theta_hat10), True
        except np.linalg.LinAlgError:
            pass
    floor = 1e-3 * max(w[-1], 1.0)
    ps_clip = (v * np.maximum(w, floor)) @ v.T
    dd = _pseudo_units(scales)
    return theta_to_log_cholesky(theta_from_pseudo(dd[:, None] * ps_clip * dd[None, :])), False


def _active(p: np.ndarray, scales: np.ndarray) -> tuple[list[str], np.ndarray]:
    """The bounds a solution lies on, and the null vectors of the scaled pseudo-inertia."""
    ps = _scaled_pseudo(p, scales)
    w, v = np.linalg.eigh(ps)
    zero = w < _ACTIVE_TOL * max(w[-1], 1e-300)
    if not np.any(zero):
        return [], np.zeros((4, 0))
    out = []
    m = p[3, 3]
    if m <= _ACTIVE_TOL * scales[0]:
        out.append("mass ≥ 0 (at zero)")
    else:
        sigma_c = p[:3, :3] - np.outer(p[:3, 3], p[:3, 3]) / m
        ws, vs = np.linalg.eigh(sigma_c / (scales[0] * (scales[1] / scales[0]) ** 2))
        flat = ws < _ACTIVE_TOL * max(ws[-1], 1e-300)
        kind = {1: "the mass lies in a plane through the com (flat body)",
                2: "the mass lies on a line through the com (thin rod)",
                3: "a point mass"}.get(int(flat.sum()), "")
        for k in np.flatnonzero(flat):
            n = vs[:, k] * np.sign(vs[np.argmax(np.abs(vs[:, k])), k])
            out.append("pseudo-inertia eigenvalue at zero: no second moment along "
                       f"({n[0]:.3f}, {n[1]:.3f}, {n[2]:.3f}); {kind}")
    return out, v[:, zero]


def _tangent(p: np.ndarray, null: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Basis (10 × k) of the θ-directions that keep the null space of P (the active face).

    Notes
    -----
    At ``P = V_r Λ V_rᵀ`` of rank r the rank-r positive semidefinite matrices have the
    tangent space ``{V_r A V_rᵀ + V_r B V₀ᵀ + V₀ Bᵀ V_rᵀ}``; the directions ``V₀ C V₀ᵀ`` leave
    it (they would make an eigenvalue negative, or leave the bound).
    """
    if null.shape[1] == 0:
        return np.eye(10)
    ps = _scaled_pseudo(p, scales)
    w, v = np.linalg.eigh(ps)
    rng = v[:, w >= _ACTIVE_TOL * max(w[-1], 1e-300)]
    dd = _pseudo_units(scales)
    cols = []
    r = rng.shape[1]
    for i in range(r):
        for j in range(i, r):
            e = np.outer(rng[:, i], rng[:, j])
            cols.append(e + e.T)
        for j in range(null.shape[1]):
            e = np.outer(rng[:, i], null[:, j])
            cols.append(e + e.T)
    basis = np.column_stack([theta_from_pseudo(dd[:, None] * c * dd[None, :]) for c in cols])
    q, _ = np.linalg.qr(basis / scales[:10, None])
    return scales[:10, None] * q


def fit_consistent(
    theta_hat: np.ndarray,
    information: np.ndarray,
    parameter_names: tuple[str, ...] | list[str],
    *,
    prior: PriorSpec | None = None,
    scales: np.ndarray | None = None,
    threshold: float = 1.0,
) -> ConsistentEstimate:
    """The physically consistent estimate closest to ``θ̂`` in the metric of the data.

    Parameters
    ----------
    theta_hat : ndarray, shape (p,)
        Unconstrained solution, every component a number (``Estimate.theta_free``); the
        first ten are the inertial parameters, the rest offsets.
    information : ndarray, shape (p, p)
        Information matrix in physical units (``Estimate.information``), possibly singular.
    parameter_names : sequence of str
    prior : InertialPrior or BoxPrior, optional
        Pulls the estimate towards a rigid body (InertialPrior: mass, centre of mass and
        inertia) or a shape (BoxPrior: the second moment per unit mass about the centre of
        mass of a uniform box) where the data leave it open.
    scales : ndarray, shape (p,), optional
        Physical scales of the parameters (default: from ``θ̂``'s mass and centre of mass).
    threshold : float
        A quantity is reported only when its standard error is below ``threshold`` times
        its physical scale (mass, length, mass·length²; the offsets' scales).

    Returns
    -------
    ConsistentEstimate

    Raises
    ------
    EstimationError
        Shapes that do not match, or values that are not finite.

    Notes
    -----
    *Objective.* ``½ (θ − θ̂)ᵀ J (θ − θ̂) + (γ/2) d(P(θ), P₀)²`` over ``P(θ) ≻ 0``. The offsets
    enter quadratically and are eliminated exactly, ``o = ô − J_oo⁺ J_oI (θ_I − θ̂_I)``,
    leaving the Schur complement ``S = J_II − J_Io J_oo⁺ J_oI`` on the inertial block.

    *Solvers.* When ``θ̂`` is already consistent and there is no prior, it is the solution
    and is returned unchanged. With a prior, the inertial parameters are written as
    ``θ_I = θ(x)`` in log-Cholesky coordinates and ``least_squares`` minimises
    ``‖F (θ(x) − θ̂_I)‖² + ‖r_prior(x)‖²`` with ``FᵀF = S`` (analytic Jacobians); the prior
    keeps the minimum inside the cone. Without one the minimum may lie on the boundary, and
    the semidefinite program is solved by a log-barrier method (:func:`_barrier_solve`),
    with a pull of weight 10⁻¹⁰ (in units of the physical scales) towards the start that
    makes the solution unique along directions that nothing determines. Eigenvalues of the
    scaled pseudo-inertia below 10⁻⁶ of the largest are reported as active bounds.

    *Prior.* ``d`` is the geodesic (affine-invariant Riemannian) distance of Lee and Park
    (:func:`geodesic_distance`), the objective's second term ``(γ/2) d²``. It does not
    depend on the frame or the units, it grows without bound at the boundary of the cone (so
    the solution is positive definite), and to second order it is a Gaussian with a relative
    standard deviation of about ``1/(2√γ)`` (mass, moments; 50 % at the default γ = 1).
    It is preferred to the entropic (Bregman, log-det) divergence of the later convex
    formulations because its pull grows only as the logarithm of a wrong ratio: the entropic
    divergence's ``tr(P₀⁻¹P)`` grows linearly with slope ``P₀⁻¹``, so a prior far too thin
    along one axis drags even a well determined moment.
    Directions that the data determine much better than the prior follow the data; the
    others follow the prior.

    *Standard errors.* ``C = T (Tᵀ (J + J_prior) T)⁻¹ Tᵀ``, with ``T`` a basis of the face of
    the constraint that the solution lies on (the whole space when no bound is active):
    first order, conditional on the active set. When the unconstrained estimate lies near
    a bound this understates the uncertainty towards the inside (the sampling distribution
    is then a truncated one), and a quantity fixed by the bound alone is reported with source
    ``constraint``.

    *Source.* With ``g`` the gradient of a quantity, its posterior variance splits as
    ``gᵀCg = gᵀC J C g + gᵀC J_prior C g``; the data's share is the first term over the sum:
    ≥ 0.9 ``data``, ≤ 0.1 ``prior``, otherwise ``both``.
    """
    try:
        return _fit_consistent(theta_hat, information, parameter_names, prior, scales,
                               threshold)
    except LoadidError:
        raise
    except (np.linalg.LinAlgError, ValueError) as err:  # ValueError: non-finite in a solver
        # a prior or an estimate far outside the payload's scale (under- or overflowing
        # second moments) is the user's input, not an internal failure
        what = "the unconstrained estimate" if prior is None else f"the prior {prior.source}"
        raise EstimationError(f"consistent fit: {what} makes the problem numerically singular "
                              f"({err}); expected a body of the payload's scale") from err


def _fit_consistent(theta_hat, information, parameter_names, prior, scales, threshold
                    ) -> ConsistentEstimate:
    names = tuple(parameter_names)
    th = np.asarray(theta_hat, float)
    info = np.asarray(information, float)
    p = th.size
    if p < 10 or info.shape != (p, p) or len(names) != p:
        raise EstimationError(f"consistent fit: θ̂ has {p} entries, the information "
                              f"{info.shape} and {len(names)} names; expected p ≥ 10, (p, p), p")
    if not (np.all(np.isfinite(th)) and np.all(np.isfinite(info))):
        raise EstimationError("consistent fit: the unconstrained estimate and its information "
                              "must be finite (use Estimate.theta_free and .information)")
    sc = _default_scales(th, names) if scales is None else np.asarray(scales, float)
    info = 0.5 * (info + info.T)
    ii, oo = slice(0, 10), slice(10, p)
    j_oo_pinv = _psd_pinv(info[oo, oo], sc[oo])
    gain = j_oo_pinv @ info[oo, ii]  # o = ô − gain (θ_I − θ̂_I)
    schur = info[ii, ii] - info[ii, oo] @ gain
    w, v = np.linalg.eigh(sc[ii, None] * schur * sc[None, ii])
    w = np.maximum(w, 0.0)
    factor = (np.sqrt(w)[:, None] * v.T) / sc[None, ii]
    x0, inside = _start(th[ii], sc)
    theta_start = log_cholesky_to_theta(x0)
    pull = 0.0 if prior is not None else np.sqrt(_EPS_PULL)
    term = None if prior is None else _PriorTerm.of(prior)
    details: dict[str, Any] = {"unconstrained_consistent": bool(inside)}
    if term is not None:
        x, nfev = _solve_prior(x0, _Residuals(factor, th[ii], pull, theta_start, sc[ii]),
                               term)
        theta_i = log_cholesky_to_theta(x)
        details.update(solver="scipy.optimize.least_squares (trf), log-Cholesky", nfev=nfev)
    elif inside:
        theta_i = th[ii].copy()
        details.update(solver="none: the unconstrained estimate is consistent", nfev=0)
    else:
        theta_i, steps = _barrier_solve(th[ii], schur, theta_start, sc[ii])
        details.update(solver="log-barrier Newton (semidefinite program)", newton_steps=steps)
    theta = th.copy()
    theta[ii] = theta_i
    theta[oo] = th[oo] - gain @ (theta_i - th[ii])
    pmat = pseudo_inertia(theta_i)
    active, null = ([], np.zeros((4, 0))) if term is not None else _active(pmat, sc)
    details["cost"] = float(0.5 * (theta - th) @ info @ (theta - th))
    prior_info = np.zeros((p, p))
    if term is not None:
        details["prior_distance"] = term.distance(x)
        prior_info[ii, ii] = term.information(x)
    t_i = _tangent(pmat, null, sc)
    tangent = np.zeros((p, t_i.shape[1] + p - 10))
    tangent[ii, : t_i.shape[1]] = t_i
    tangent[oo, t_i.shape[1]:] = np.eye(p - 10)
    cov = _face_covariance(info + prior_info, tangent, sc)
    # what the data and the prior determine is judged without the face: a bound that the
    # solution merely rests on (an undetermined inertia at zero) does not determine it
    covs = _Covariances(cov, _face_covariance(info + prior_info, np.eye(p), sc),
                        _face_covariance(info, np.eye(p), sc))
    values, std, source, share = _report(theta, covs, info, sc, names, threshold)
    return ConsistentEstimate(names, theta, cov, tuple(active), values, std, source, share,
                              prior, details)


@dataclass(frozen=True)
class _Residuals:
    """The data residual ``F (θ(x) − θ̂_I)`` and the uniqueness pull."""

    factor: np.ndarray
    theta_hat: np.ndarray
    pull: float
    theta_start: np.ndarray
    scales: np.ndarray

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = log_cholesky_to_theta(x)
        dt = _theta_jacobian(x)
        r = np.r_[self.factor @ (t - self.theta_hat), self.pull * (t - self.theta_start)
                  / self.scales]
        return r, np.vstack([self.factor @ dt, self.pull * dt / self.scales[:, None]])


def _solve_prior(x0: np.ndarray, data: _Residuals, term: _PriorTerm) -> tuple[np.ndarray, int]:
    """Minimise data misfit plus prior distance with ``least_squares`` (log-Cholesky)."""
    def fun_jac(z):
        r, jac = data(z)
        rp, jp = term.residuals(z)
        return np.r_[r, rp], np.vstack([jac, jp])

    sol = least_squares(lambda z: fun_jac(z)[0], x0, jac=lambda z: fun_jac(z)[1],
                        method="trf", ftol=1e-14, xtol=1e-14, gtol=1e-12, max_nfev=2000)
    return sol.x, int(sol.nfev)


def _barrier_solve(theta_hat: np.ndarray, schur: np.ndarray, theta_start: np.ndarray,
                   scales: np.ndarray) -> tuple[np.ndarray, int]:
    """``min ½ (θ − θ̂)ᵀ S (θ − θ̂)`` subject to ``P(θ) ⪰ 0``: a primal log-barrier method.

    Notes
    -----
    Without a prior the minimum may lie on the boundary of the cone, where a log-Cholesky
    coordinate tends to −∞ and a least-squares solver crawls. The problem is a small
    semidefinite program (a convex quadratic over a linear matrix inequality), solved as in
    Boyd and Vandenberghe [1]_ §11.3: Newton's method on ``t f₀(θ) − log det P(θ)`` for
    ``t`` growing tenfold, from a gap ``4/t`` of the start's misfit, until the gap is below
    10⁻⁸ (in units of χ²), each
    centring started from the last, with a backtracking line search that keeps ``P`` positive
    definite. The Hessian of the barrier is ``tr(P⁻¹ ∂_a P P⁻¹ ∂_b P)``.

    References
    ----------
    .. [1] S. Boyd, L. Vandenberghe, Convex Optimization, Cambridge University Press, 2004.
    """
    # the pseudo-inertia in units of the scales (entries of order one): log det P changes by
    # a constant only
    basis = np.stack([_scaled_pseudo(pseudo_inertia(e * s), scales)
                      for e, s in zip(np.eye(10), scales, strict=True)])
    ss = scales[:, None] * schur * scales[None, :]
    eps = _EPS_PULL
    z_hat, z_s = theta_hat / scales, theta_start / scales
    z = z_s.copy()

    def f0(zz):
        d, e = zz - z_hat, zz - z_s
        return 0.5 * d @ ss @ d + 0.5 * eps * e @ e

    def barrier(zz):
        try:  # positive definite, not merely a positive determinant
            chol = np.linalg.cholesky(np.tensordot(zz, basis, axes=1))
        except np.linalg.LinAlgError:
            return np.inf
        return -2.0 * float(np.sum(np.log(np.diag(chol))))

    steps = 0
    # first centring with a gap 4/t of the order of the start's own misfit (B & V §11.3.1)
    t = 0.4 / max(f0(z), 1e-300)
    while 4.0 / t >= _BARRIER_GAP:
        t *= 10.0
        for _ in range(200):
            pm = np.tensordot(z, basis, axes=1)
            w_p, v_p = np.linalg.eigh(pm)
            if w_p[0] <= 1e-14 * w_p[-1]:
                return z * scales, steps  # at the precision of the arithmetic
            q = np.einsum("ij,ajk->aik", (v_p / w_p) @ v_p.T, basis)
            grad = t * (ss @ (z - z_hat) + eps * (z - z_s)) - np.einsum("aii->a", q)
            hess = t * (ss + eps * np.eye(10)) + np.einsum("aij,bji->ab", q, q)
            step = -np.linalg.solve(hess, grad)
            dec = float(-grad @ step)
            if not np.isfinite(dec) or dec / 2 < 1e-12:
                break
            val = t * f0(z) + barrier(z)
            a = 1.0
            while a > 1e-12 and not (t * f0(z + a * step) + barrier(z + a * step)
                                     <= val - 0.25 * a * dec):
                a *= 0.5
            if a <= 1e-12:
                break
            z = z + a * step
            steps += 1
    return z * scales, steps


def _face_covariance(h: np.ndarray, tangent: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """``T (Tᵀ H T + ε)⁻¹ Tᵀ``, computed in units of the scales."""
    t = tangent / scales[:, None]
    q, _ = np.linalg.qr(t)
    hs = scales[:, None] * h * scales[None, :]
    w, v = np.linalg.eigh(q.T @ hs @ q)
    inner = (v / (np.maximum(w, 0.0) + _EPS_COV)) @ v.T
    cov_s = q @ inner @ q.T
    return scales[:, None] * (0.5 * (cov_s + cov_s.T)) * scales[None, :]


def _quantity_vector(theta10: np.ndarray) -> np.ndarray:
    q = inertial_quantities(theta10)
    return np.concatenate([np.atleast_1d(q["mass"]), q["com"], q["inertia_com"].ravel(),
                           q["inertia_origin"].ravel()])


def _quantity_scales(scales: np.ndarray) -> np.ndarray:
    m_s, mc_s, i_s = scales[0], scales[1], scales[4]
    return np.r_[m_s, np.full(3, mc_s / m_s), np.full(18, i_s)]


@dataclass(frozen=True)
class _Covariances:
    """The covariances that :func:`_report` judges with (all p × p, physical units).

    ``face``: on the active face, data and prior (the reported one); ``posterior``: data and
    prior without the face; ``data``: the data alone without the face.
    """

    face: np.ndarray
    posterior: np.ndarray
    data: np.ndarray


def _report(theta, covs: _Covariances, info, scales, names, threshold):
    """Values, standard errors, sources and data shares of every quantity and offset.

    A quantity mostly from the data (share ≥ 0.9) is reported when the data alone determine it
    as ``loadid estimate`` judges (standard error ≤ ``threshold`` × scale); one that the prior
    supports (≥ 10 % of its information) when its posterior standard error is within its
    physical scale. Otherwise it is ``none`` (NaN).
    """
    p = theta.size
    base = _quantity_vector(theta[:10])
    grad = np.zeros((base.size, p))
    for j in range(10):
        h = 1e-6 * scales[j]
        tp, tm = theta[:10].copy(), theta[:10].copy()
        tp[j] += h
        tm[j] -= h
        grad[:, j] = (_quantity_vector(tp) - _quantity_vector(tm)) / (2 * h)
    grad = np.vstack([grad, np.eye(p)[10:]])
    vals = np.r_[base, theta[10:]]
    qscale = np.r_[_quantity_scales(scales), scales[10:]]
    keys = list(QUANTITY_KEYS) + list(names[10:])
    gc = grad @ covs.face
    var = np.einsum("ij,ij->i", gc, grad)

    def sd(c):
        return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", grad, c, grad), 0.0))

    sd_post, sd_data = sd(covs.posterior), sd(covs.data)
    data_var = np.einsum("ij,jk,ik->i", gc, info, gc)
    values, std, source, share = {}, {}, {}, {}
    for k, key in enumerate(keys):
        s = float(np.sqrt(max(var[k], 0.0)))
        if var[k] <= (1e-9 * qscale[k]) ** 2:
            f, src = 1.0, "constraint"
        else:
            f = float(np.clip(data_var[k] / var[k], 0.0, 1.0))
            src = ("data" if f >= DATA_SHARE_DATA else "prior" if f <= DATA_SHARE_PRIOR
                   else "both")
        ok = (sd_data[k] <= threshold * qscale[k] if f >= DATA_SHARE_DATA
              else sd_post[k] <= qscale[k])
        if not (np.isfinite(vals[k]) and ok):
            src = "none"
        values[key] = float(vals[k]) if src != "none" else float("nan")
        std[key] = s if src != "none" else float("nan")
        source[key] = src
        share[key] = f
    return values, std, source, share


def consistent_from_estimate(
    est: Estimate,
    prior: PriorSpec | None = None,
    *,
    problem: Problem | None = None,
    scales: np.ndarray | None = None,
    threshold: float | None = None,
) -> ConsistentEstimate:
    """:func:`fit_consistent` of an :class:`~loadid_cli.estimators.base.Estimate`.

    Parameters
    ----------
    est : Estimate
        With ``theta_free`` and ``information``.
    prior : InertialPrior or BoxPrior, optional
        A :class:`~loadid_cli.priors.BoxPrior` is a shape prior: the box has the mass and the
        centre of mass of the consistent estimate itself.
    problem : Problem, optional
        The problem ``est`` was fitted on: the physical scales are then the estimator's own
        (:func:`~loadid_cli.estimators.core.load_scales`, from the weight the sensors see
        and the grasp), so that both estimates judge what the data determine alike.
    scales : ndarray, optional
        Physical scales (default: from ``problem``, else from ``θ̂``).
    threshold : float, optional
        Default: the estimator's.

    Raises
    ------
    EstimationError
        When the estimate carries no ``theta_free`` and ``information``.
    """
    if est.theta_free is None or est.information is None:
        raise EstimationError(f"--consistent needs the {est.method} estimator's unconstrained "
                              "solution and information, which it does not provide")
    th = np.asarray(est.theta_free, float)
    if scales is None and problem is not None:
        scales = load_scales(problem, th)
    if threshold is None:
        threshold = float(getattr(est.details, "threshold", 1.0) or 1.0)
    return fit_consistent(th, est.information, est.parameter_names, prior=prior,
                          scales=scales, threshold=threshold)
