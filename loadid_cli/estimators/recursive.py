"""Recursive least squares (2.14) with forgetting (2.15), covariance resetting and replay.

Two faces of one recursion:

* :class:`OnlineRLS` — one sample at a time, as inside an adaptive controller. It is a
  square-root information filter: the information matrix ``A = F⁻¹`` is kept as its triangular
  factor ``R`` (``A = RᵀR``) and every update is one QR factorisation.

The recursion, with forgetting factor ``λ`` and the prior ``(θ₀, P₀)``, is::

    A_k = λ A_{k-1} + (1 − λ) P₀⁻¹ + Φ_kᵀ Φ_k
    b_k = λ b_{k-1} + (1 − λ) P₀⁻¹ θ₀ + Φ_kᵀ y_k
    θ_k = A_k⁻¹ b_k,   F_k = A_k⁻¹

With ``A_0 = P₀⁻¹`` this is the exact minimiser of
``‖θ − θ₀‖²_{P₀⁻¹} + Σ_j λ^{k−j} ‖y_j − Φ_j θ‖²``: the data are forgotten, the prior is not.
For λ = 1 the extra terms vanish and this is (2.14) exactly; for λ < 1 the term
``(1 − λ) P₀⁻¹`` is the safeguard against covariance wind-up (see the notes of
:class:`OnlineRLS`).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack, solve_triangular

_dgeqrf = lapack.dgeqrf
_dtrtrs = lapack.dtrtrs

__all__ = [
    "OnlineRLS",
    "textbook_rls",
]


def _prior_information(n: int, p0) -> np.ndarray:
    """Upper Cholesky factor of ``P₀⁻¹`` from a scalar, a diagonal or a full SPD ``P₀``."""
    p0 = np.asarray(p0, dtype=float)
    if p0.ndim == 0:
        p0 = np.full(n, float(p0))
    if p0.ndim == 1:
        if p0.shape != (n,) or not np.all(np.isfinite(p0)) or np.any(p0 <= 0):
            raise ValueError(f"p0 must be a positive number or {n} positive variances")
        return np.diag(1.0 / np.sqrt(p0))
    if p0.shape != (n, n) or not np.all(np.isfinite(p0)):
        raise ValueError(f"p0 must be a positive number, {n} variances or an {n}×{n} matrix")
    sym = 0.5 * (p0 + p0.T)
    try:
        low = np.linalg.cholesky(sym)  # P0 = L Lᵀ  →  P0⁻¹ = L⁻ᵀ L⁻¹ = RᵀR with R = L⁻¹
    except np.linalg.LinAlgError as err:
        raise ValueError("p0 must be symmetric positive definite") from err
    return solve_triangular(low, np.eye(n), lower=True)


class OnlineRLS:
    """Recursive least squares, one sample at a time, in square-root information form.

    Parameters
    ----------
    n_parameters : int
        Length ``p`` of θ.
    forgetting : float
        Forgetting factor ``0 < λ ≤ 1`` (2.15); 1 keeps every sample.
    theta0 : array_like, shape (p,), optional
        Initial estimate (default zeros).
    p0 : float or array_like
        Initial covariance ``P₀``: a number (``p0·I``), ``p`` variances, or a ``p×p`` SPD
        matrix, in the units of θ². A large value is a diffuse start.

    Attributes
    ----------
    theta : ndarray, shape (p,)
    covariance : ndarray, shape (p, p)
        ``F = A⁻¹``, symmetric positive definite by construction. It is the parameter
        covariance only once multiplied by the noise variance (for whitened rows it is).
    n_updates : int

    Notes
    -----
    **Square-root information form.** The state is the upper-triangular ``R`` and ``z`` with
    ``RᵀR = A = F⁻¹`` and ``θ = R⁻¹ z``. One update is the QR factorisation::

        ⎡ √λ R        √λ z      ⎤        ⎡ R⁺  z⁺ ⎤
        ⎢ √(1−λ) R₀   √(1−λ) z₀ ⎥  = Q   ⎢ 0   ε  ⎥ ,   R₀ᵀR₀ = P₀⁻¹,  z₀ = R₀ θ₀
        ⎣ Φ_k         y_k       ⎦        ⎣ 0   0  ⎦

    which is (2.14)–(2.15) written on the information ``A = RᵀR``: no subtraction ever
    happens, ``A`` stays a sum of positive semidefinite terms plus ``(1 − λ) P₀⁻¹``, and the
    condition number handled by the solve ``R θ = z`` is the square root of that of ``A``.
    The covariance ``F = R⁻¹R⁻ᵀ`` is symmetric positive definite by construction, for any
    number of steps. The textbook update ``F ← F − FΦ(I + ΦᵀFΦ)⁻¹ΦᵀF`` subtracts two nearly
    equal matrices; rounding makes it indefinite within seconds at λ = 0.99, and with
    ``P₀ = 10⁶ I`` its first updates cancel catastrophically (see :func:`textbook_rls`).

    **Wind-up safeguard (λ < 1).** Plain exponential forgetting multiplies the information of
    a direction that the data do not excite by λ at every step, so ``F`` grows without bound
    ("wind-up") while the excitation is weak, and the next excitation produces a burst. Here
    the forgotten share ``(1 − λ)`` of the information is replaced by the prior's
    ``(1 − λ) P₀⁻¹`` (regularised or "stabilised" forgetting, [1]_, [2]_): the recursion
    minimises ``‖θ − θ₀‖²_{P₀⁻¹} + Σ_j λ^{k−j}‖y_j − Φ_jθ‖²``, so ``F ≤ P₀`` at all times and
    an unexcited direction relaxes to the prior instead of drifting. The bias it adds in an
    excited direction is the ratio of ``P₀⁻¹`` to the data's information, negligible for a
    diffuse ``P₀``.

    References
    ----------
    .. [1] R. Kulhavý, "Restricted exponential forgetting in real-time identification",
       Automatica 23(5), 1987.
    .. [2] S. Gunnarsson, "Combining tracking and regularization in recursive least squares
       identification", Proc. 35th IEEE CDC, 1996.
    .. [3] G. J. Bierman, *Factorization Methods for Discrete Sequential Estimation*,
       Academic Press, 1977 (square-root information filter).
    """

    def __init__(
        self,
        n_parameters: int,
        *,
        forgetting: float = 1.0,
        theta0: np.ndarray | None = None,
        p0: float | np.ndarray = 1e2,
    ) -> None:
        if int(n_parameters) != n_parameters or n_parameters < 1:
            raise ValueError(f"n_parameters must be a positive integer, not {n_parameters!r}")
        n = int(n_parameters)
        if not (0.0 < float(forgetting) <= 1.0):
            raise ValueError(f"forgetting must satisfy 0 < λ ≤ 1, not {forgetting!r}")
        th0 = np.zeros(n) if theta0 is None else np.asarray(theta0, dtype=float).copy()
        if th0.shape != (n,) or not np.all(np.isfinite(th0)):
            raise ValueError(f"theta0 must be {n} finite numbers")
        self._n = n
        self._lambda = float(forgetting)
        self._r0 = _prior_information(n, p0)
        self._prior = th0
        self._work: np.ndarray | None = None
        self.n_updates = 0
        self._reset_state(th0)

    # -- state ------------------------------------------------------------------------------
    def _reset_state(self, theta: np.ndarray) -> None:
        self._prior = theta.copy()
        self._z0 = self._r0 @ theta
        self._r = self._r0.copy()
        self._z = self._z0.copy()
        self._theta = theta.copy()
        self._cov: np.ndarray | None = None

    @property
    def n_parameters(self) -> int:
        return self._n

    @property
    def forgetting(self) -> float:
        return self._lambda

    @property
    def theta(self) -> np.ndarray:
        """The current estimate θ_k (a copy)."""
        return self._theta.copy()

    @property
    def covariance(self) -> np.ndarray:
        """``F_k = A_k⁻¹ = R⁻¹R⁻ᵀ``, symmetric positive definite."""
        if self._cov is None:
            rinv = solve_triangular(self._r, np.eye(self._n), lower=False)
            cov = rinv @ rinv.T
            self._cov = 0.5 * (cov + cov.T)
        return self._cov.copy()

    @property
    def information(self) -> np.ndarray:
        """``A_k = F_k⁻¹ = RᵀR``."""
        return self._r.T @ self._r

    @property
    def sqrt_information(self) -> np.ndarray:
        """The upper-triangular factor ``R`` of the information (a copy)."""
        return self._r.copy()

    # -- updates ----------------------------------------------------------------------------
    def update(self, phi: np.ndarray, y: np.ndarray, forgetting: float | None = None) -> np.ndarray:
        """Add one sample and return the new estimate.

        Parameters
        ----------
        phi : ndarray, shape (r, p)
            Regressor rows of the sample (one row is accepted as shape (p,)).
        y : ndarray, shape (r,)
            Measurements.
        forgetting : float, optional
            λ for this step only (e.g. ``exp(−Δt/τ)`` for irregular sampling).

        Returns
        -------
        ndarray, shape (p,)
            θ_k.
        """
        phi = np.atleast_2d(np.asarray(phi, dtype=float))
        y = np.atleast_1d(np.asarray(y, dtype=float))
        if phi.shape[1] != self._n or y.shape != (phi.shape[0],):
            raise ValueError(
                f"phi must be (r, {self._n}) and y (r,), got {phi.shape} and {y.shape}"
            )
        return self._update_rows(phi, y, self._lambda if forgetting is None else forgetting)

    def update_many(
        self, phi: np.ndarray, y: np.ndarray, forgetting: float | None = None
    ) -> np.ndarray:
        """Add ``T`` samples at once; the result equals ``T`` calls of :meth:`update`.

        Parameters
        ----------
        phi : ndarray, shape (T, r, p)
        y : ndarray, shape (T, r)
        forgetting : float, optional

        Notes
        -----
        With λ constant the ``T`` steps are one stacked QR: sample ``j`` of the block enters
        with weight ``λ^{T−j}`` (its rows times ``λ^{(T−j)/2}``), the previous state with
        ``λ^T`` and the prior with ``1 − λ^T`` (the geometric sum of ``(1 − λ) λ^i``).
        """
        phi = np.asarray(phi, dtype=float)
        y = np.asarray(y, dtype=float)
        if phi.ndim != 3 or phi.shape[2] != self._n or y.shape != phi.shape[:2]:
            raise ValueError(f"phi must be (T, r, {self._n}) and y (T, r)")
        lam = self._lambda if forgetting is None else float(forgetting)
        t = phi.shape[0]
        if t == 0:
            return self.theta
        ages = np.arange(t - 1, -1, -1, dtype=float)
        sw = np.sqrt(lam**ages)[:, None]
        rows = (phi * sw[:, :, None]).reshape(-1, self._n)
        rhs = (y * sw).reshape(-1)
        out = self._update_rows(rows, rhs, lam**t)
        self.n_updates += t - 1
        return out

    def _update_rows(self, phi: np.ndarray, y: np.ndarray, lam: float) -> np.ndarray:
        if not (0.0 < lam <= 1.0):
            raise ValueError(f"forgetting must satisfy 0 < λ ≤ 1, not {lam!r}")
        n = self._n
        k = phi.shape[0]
        floor = lam < 1.0
        rows = n + (n if floor else 0) + k
        work = self._work
        if work is None or work.shape[0] != rows:
            work = self._work = np.zeros((rows, n + 1), order="F")
        # the stacked array of the class notes, filled in place (LAPACK, no temporaries)
        sl = np.sqrt(lam)
        work[:n, :n] = self._r
        work[:n, :n] *= sl
        work[:n, n] = sl * self._z
        at = n
        if floor:
            f = np.sqrt(1.0 - lam)
            work[n : 2 * n, :n] = self._r0
            work[n : 2 * n, :n] *= f
            work[n : 2 * n, n] = f * self._z0
            at = 2 * n
        work[at:, :n] = phi
        work[at:, n] = y
        qr, _, _, info = _dgeqrf(work, overwrite_a=1)
        if info != 0:  # pragma: no cover - LAPACK argument error
            raise RuntimeError(f"QR factorisation failed (LAPACK info {info})")
        self._r = np.triu(qr[:n, :n])
        self._z = qr[:n, n].copy()
        theta, info = _dtrtrs(self._r, self._z)
        if info != 0:  # pragma: no cover - R always holds the prior's information
            raise RuntimeError("singular square-root information factor")
        self._theta = theta
        self._cov = None
        self.n_updates += 1
        return theta.copy()

    def reset(self, p0: float | np.ndarray | None = None) -> None:
        """Covariance resetting: forget all data, keep θ as the new prior (and ``P₀``)."""
        if p0 is not None:
            self._r0 = _prior_information(self._n, p0)
        self._reset_state(self._theta)


def textbook_rls(
    phi: np.ndarray,
    y: np.ndarray,
    *,
    forgetting: float = 1.0,
    theta0: np.ndarray | None = None,
    p0: float = 1e2,
) -> tuple[np.ndarray, np.ndarray]:
    """The textbook covariance-form RLS (2.14)–(2.15), one ``solve`` per sample.

    A reference and a baseline only (tests and benchmarks): it is not numerically sound.

    Parameters
    ----------
    phi : ndarray, shape (T, r, p)
    y : ndarray, shape (T, r)
    forgetting, theta0, p0
        As for :class:`OnlineRLS` (``p0`` a number: ``P₀ = p0·I``).

    Returns
    -------
    theta : ndarray, shape (p,)
    covariance : ndarray, shape (p, p)

    Notes
    -----
    ::

        K = F Φᵀ (λ I + Φ F Φᵀ)⁻¹
        θ ← θ + K (y − Φ θ)
        F ← (F − K Φ F) / λ
    """
    phi = np.asarray(phi, dtype=float)
    y = np.asarray(y, dtype=float)
    p = phi.shape[2]
    theta = np.zeros(p) if theta0 is None else np.asarray(theta0, dtype=float).copy()
    cov = float(p0) * np.eye(p)
    eye = np.eye(phi.shape[1])
    lam = float(forgetting)
    for k in range(phi.shape[0]):
        ph = phi[k]
        fp = cov @ ph.T
        gain = np.linalg.solve(lam * eye + ph @ fp, fp.T).T
        theta = theta + gain @ (y[k] - ph @ theta)
        cov = (cov - gain @ fp.T) / lam
    return theta, cov
