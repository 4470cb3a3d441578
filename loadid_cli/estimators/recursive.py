"""Recursive least squares (2.14) with forgetting (2.15), covariance resetting and replay.

Two faces of one recursion:

* :class:`OnlineRLS` — one sample at a time, as inside an adaptive controller. It is a
  square-root information filter: the information matrix ``A = F⁻¹`` is kept as its triangular
  factor ``R`` (``A = RᵀR``) and every update is one QR factorisation.
* :func:`replay_arrays` / :class:`RecursiveLeastSquares` — a whole log, evaluated exactly at
  the end of blocks of samples in information form (:class:`_BlockReplay`).

Both run compiled with numba when it is installed (:mod:`._rls_kernels`, imported on first use);
the numpy code here is the reference path (``fast=False``) that the tests compare them with.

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

import threading
from dataclasses import dataclass
from functools import partial
from typing import Protocol, runtime_checkable

import numpy as np

from .._parallel import background, ordered_map, thread_count
from ..errors import EstimationError, OptionError
from ..identifiability import DEFAULT_THRESHOLD
from .base import Estimate, Problem, RecursiveDetails, ResetEvent, check_common_options
from .core import (
    RecursionState,
    check_enough_data,
    estimate_from_recursion,
    index_as_slice,
    internal_wrench_check,
    mean_net_force,
    model_load_scales,
    noise_weights,
    sample_period,
    theta0_vector,
    with_offsets,
)
from .detect import ChiSquareDetector

#: LAPACK's QR and triangular solve for :meth:`OnlineRLS.update`, resolved by the first
#: update of the process (:func:`_load_lapack`): scipy is imported where it is first needed,
#: so that a CSV log's reader imports it beside its parse (``io.csv``)
_dgeqrf = _dtrtrs = None


def _load_lapack() -> None:
    global _dgeqrf, _dtrtrs
    if _dgeqrf is None:
        from scipy.linalg import lapack

        _dgeqrf, _dtrtrs = lapack.dgeqrf, lapack.dtrtrs

_KERNELS: object = None  # the module of compiled kernels, False without numba (see _kernels)


def _kernels():
    """:mod:`._rls_kernels` (compiled with numba), or None when numba is not installed.

    Imported on first use: numba takes about 0.3 s to import, which a command that never runs
    a recursion should not pay.
    """
    global _KERNELS
    if _KERNELS is None:
        try:
            from . import _rls_kernels
        except ImportError:  # pragma: no cover - depends on the environment
            _KERNELS = False
        else:
            _KERNELS = _rls_kernels
    return _KERNELS or None


def preload_kernels() -> threading.Thread | None:
    """Start importing numba and loading a kernel on a thread of its own (None: not started).

    For a command that will replay a long log and reads it first: importing numba and
    setting up its compiler target (:func:`._rls_kernels.warm_up`; the first calls "from the
    cache" that ``benchmarks/bench_rls.py`` prints) is Python that holds the GIL, which the
    reading of a CSV log (pandas parses it without the GIL) hides. It does not set
    what :func:`_kernels` returns, so that which path a replay takes (:func:`_use_fast`) never
    depends on how far the thread got. Not started with one worker thread
    (``LOADID_NUM_THREADS=1``), or when the kernels are loaded already.
    """
    if _KERNELS is not None or thread_count() == 1:
        return None

    def load() -> None:
        try:
            from . import _rls_kernels
            _rls_kernels.warm_up()
        except Exception:  # noqa: BLE001, S110 - a head start only: the replay loads them itself
            pass

    thread = threading.Thread(target=load, name="loadid-preload", daemon=False)
    thread.start()
    return thread


#: Blocks whose sums the compiled replay computes at a time (0.5 MB for 22 parameters; at
#: most two batches a worker thread ahead of the solves)
_SUM_BLOCKS = 128
#: Below these sizes a ``fast=None`` job runs the numpy path unless numba is already loaded:
#: importing numba and loading the cached kernels (about 0.4 s) would cost more than it saves.
_FAST_MIN_SAMPLES = 50_000  # samples of a replay
_FAST_MIN_VALUES = 500_000  # numbers of a trajectory file


def _use_fast(fast: bool | None, size: int | None = None, minimum: int = 0) -> bool:
    """Resolve a ``fast`` option: None means the compiled kernels when numba is installed
    (and, for a job of ``size`` below ``minimum``, only when they are loaded already)."""
    if fast is None:
        if size is not None and size < minimum and _KERNELS is None:
            return False
        return _kernels() is not None
    if fast and _kernels() is None:
        raise OptionError("fast=True needs numba (pip install 'loadid[fast]')")
    return bool(fast)

__all__ = [
    "OnlineRLS",
    "reordered_sqrt_information",
    "textbook_rls",
    "RESET_KINDS",
    "ResetPolicy",
    "ResetEvent",
    "Trajectory",
    "replay_arrays",
    "Replay",
    "RecursiveLeastSquares",
    "RecursiveEstimator",
    "preload_kernels",
]


def _prior_information(n: int, p0) -> np.ndarray:
    """Upper Cholesky factor of ``P₀⁻¹`` from a scalar, a diagonal or a full SPD ``P₀``."""
    p0 = np.asarray(p0, dtype=float)
    if p0.ndim == 0:
        p0 = np.full(n, float(p0))
    if p0.ndim == 1:
        if p0.shape != (n,) or not np.all(np.isfinite(p0)) or np.any(p0 <= 0):
            raise OptionError(f"p0 must be a positive number or {n} positive variances")
        return np.diag(1.0 / np.sqrt(p0))
    if p0.shape != (n, n) or not np.all(np.isfinite(p0)):
        raise OptionError(f"p0 must be a positive number, {n} variances or an {n}×{n} matrix")
    sym = 0.5 * (p0 + p0.T)
    try:
        low = np.linalg.cholesky(sym)  # P0 = L Lᵀ  →  P0⁻¹ = L⁻ᵀ L⁻¹
    except np.linalg.LinAlgError as err:
        raise OptionError("p0 must be symmetric positive definite") from err
    from scipy.linalg import solve_triangular

    # R upper with RᵀR = P0⁻¹: the R factor of L⁻¹ (L⁻¹ = Q R, so L⁻ᵀL⁻¹ = RᵀR)
    return np.triu(np.linalg.qr(solve_triangular(low, np.eye(n), lower=True), mode="r"))


_F64 = np.dtype(np.float64)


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
    fast : bool, optional
        Run the update compiled with numba (:func:`._rls_kernels.sri_update`, Householder
        reflections on preallocated arrays) instead of the numpy reference (LAPACK's QR).
        Default: compiled when numba is installed. Both give the same ``RᵀR`` and θ to
        rounding (``tests/estimators/test_recursive_fast.py``).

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
        fast: bool | None = None,
    ) -> None:
        if int(n_parameters) != n_parameters or n_parameters < 1:
            raise OptionError(f"n_parameters must be a positive integer, not {n_parameters!r}")
        n = int(n_parameters)
        if not (0.0 < float(forgetting) <= 1.0):
            raise OptionError(f"forgetting must satisfy 0 < λ ≤ 1, not {forgetting!r}")
        th0 = np.zeros(n) if theta0 is None else np.asarray(theta0, dtype=float).copy()
        if th0.shape != (n,) or not np.all(np.isfinite(th0)):
            raise OptionError(f"theta0 must be {n} finite numbers")
        self._n = n
        self._lambda = float(forgetting)
        self._r0 = _prior_information(n, p0)
        self._prior = th0
        self._work: np.ndarray | None = None
        self._fast = _use_fast(fast)
        self._fs: _FastState | None = None
        self._kernel = _kernels().sri_update if self._fast else None
        self.n_updates = 0
        self._reset_state(th0)

    # -- state ------------------------------------------------------------------------------
    def _reset_state(self, theta: np.ndarray) -> None:
        self._fs = None
        self._prior = theta.copy()
        self._z0 = self._r0 @ theta
        self._r = self._r0.copy()
        self._z = self._z0.copy()
        self._theta = theta.copy()
        self._cov: np.ndarray | None = None

    # ``R`` and ``z`` in the order of the parameters. On the compiled path the factor is kept
    # with its columns permuted (``_FastState``); these rebuild the user-order factor on
    # demand, so that readers (``covariance``, the simulator's compiled loop) see one state.
    @property
    def _r(self) -> np.ndarray:
        if self._fs is not None and self._fs.stale:
            self._sync_from_fast()
        return self._r_user

    @_r.setter
    def _r(self, value: np.ndarray) -> None:
        self._leave_fast_state()
        self._r_user = value

    @property
    def _z(self) -> np.ndarray:
        if self._fs is not None and self._fs.stale:
            self._sync_from_fast()
        return self._z_user

    @_z.setter
    def _z(self, value: np.ndarray) -> None:
        self._leave_fast_state()
        self._z_user = value

    def _leave_fast_state(self) -> None:
        """Before ``R`` or ``z`` is replaced: the permuted copy is rebuilt at the next update."""
        if self._fs is not None:
            if self._fs.stale:
                self._sync_from_fast()
            self._fs = None

    def _sync_from_fast(self) -> None:
        fs = self._fs
        n = self._n
        m = np.empty((n, n + 1))
        m[:, fs.perm] = fs.rz[:, :n]
        m[:, n] = fs.rz[:, n]
        # the R factor of [R_p Pᵀ  z_p]: the same information RᵀR in the parameters' order
        rz = np.linalg.qr(m, mode="r")
        self._r_user, self._z_user = np.triu(rz[:, :n]), rz[:, n].copy()
        fs.stale = False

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
            from scipy.linalg import solve_triangular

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
        fs = self._fs
        if (fs is not None and forgetting is None and type(phi) is np.ndarray
                and type(y) is np.ndarray and phi.dtype == _F64 and y.dtype == _F64
                and y.ndim == 1 and phi.shape == (y.shape[0], self._n)
                and y.shape[0] <= fs.rows and phi.flags.c_contiguous and y.flags.c_contiguous):
            # the compiled path with arrays as a controller passes them: as few checks as
            # keep the call safe, since at 1 kHz they are a fifth of its cost
            return self._step(fs, phi, y, self._lambda)
        phi = np.asarray(phi, dtype=float)
        if phi.ndim == 1:
            phi = phi[None]
        y = np.asarray(y, dtype=float)
        if y.ndim == 0:
            y = y[None]
        if phi.ndim != 2 or phi.shape[1] != self._n or y.shape != (phi.shape[0],):
            raise OptionError(
                f"phi must be (r, {self._n}) and y (r,), got {phi.shape} and {y.shape}"
            )
        if forgetting is not None:
            return self._update_rows(phi, y, forgetting)  # checks the λ of this step
        if self._fast:  # λ was checked at construction: straight to the kernel
            return self._update_rows_fast(phi, y, self._lambda)
        return self._update_rows(phi, y, self._lambda)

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
            raise OptionError(f"phi must be (T, r, {self._n}) and y (T, r)")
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
            raise OptionError(f"forgetting must satisfy 0 < λ ≤ 1, not {lam!r}")
        if self._fast:
            return self._update_rows_fast(phi, y, float(lam))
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
        if _dgeqrf is None:  # the first update of the process
            _load_lapack()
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

    def _update_rows_fast(self, phi: np.ndarray, y: np.ndarray, lam: float) -> np.ndarray:
        """:meth:`_update_rows` by the compiled kernel, on preallocated arrays."""
        fs = self._fs
        if fs is None or fs.rows < phi.shape[0]:
            fs = self._fs = _FastState.start(self, phi)
        return self._step(fs, np.ascontiguousarray(phi), np.ascontiguousarray(y), lam)

    def _step(self, fs: _FastState, phi: np.ndarray, y: np.ndarray, lam: float) -> np.ndarray:
        """The kernel on C-contiguous float64 rows that fit ``fs``; the new θ (a copy)."""
        if self._kernel(fs.state, phi, y, fs.perm, lam, self._theta):
            raise RuntimeError("singular square-root information factor")  # pragma: no cover
        fs.stale = True
        self._cov = None
        self.n_updates += 1
        return self._theta.copy()

    def reset(self, p0: float | np.ndarray | None = None) -> None:
        """Covariance resetting: forget all data, keep θ as the new prior (and ``P₀``)."""
        if p0 is not None:
            self._r0 = _prior_information(self._n, p0)
        self._reset_state(self._theta)


class _FastState:
    """The state of :class:`OnlineRLS` on the compiled path.

    ``[R z]`` with its columns in the order ``perm``: the parameters whose columns have the
    fewest nonzero entries first (the identity columns of the offsets). Eliminated first,
    they leave their rows of ``R`` zero outside the diagonal, and the reflections skip them:
    for the stacked two-arm model (22 parameters, 12 rows) 40 % of the multiply-adds of the
    parameters' own order. The order is chosen at the first update from its rows' zero
    pattern; it changes the rounding, not the result.
    """

    __slots__ = ("perm", "state", "rz", "rz0", "work", "stale", "rows")

    def __init__(self, perm, rz, rz0, work):
        # one array for the kernel (see _rls_kernels.sri_update); rz, rz0, work are its views
        n = rz.shape[0]
        self.rows = work.shape[0] - n - 1  # the most rows an update may have
        self.state = np.empty((2 * n + work.shape[0], n + 1))
        self.rz, self.rz0, self.work = (self.state[:n], self.state[n : 2 * n],
                                        self.state[2 * n :])
        self.rz[:], self.rz0[:], self.work[:] = rz, rz0, work
        self.perm = perm
        self.stale = False

    @classmethod
    def start(cls, est: OnlineRLS, phi: np.ndarray) -> _FastState:
        n = est._n
        old = est._fs
        if old is not None:
            perm, rz, rz0 = old.perm, old.rz, old.rz0
        else:
            perm = np.argsort(np.count_nonzero(phi, axis=0), kind="stable").astype(np.int64)
            rz = reordered_sqrt_information(est._r, est._z, perm)
            rz0 = reordered_sqrt_information(est._r0, est._z0, perm)
            # θ is written in place by the kernel from now on: an own, contiguous array
            est._theta = np.array(est._theta, dtype=float)
        work = np.zeros((n + 1 + max(phi.shape[0], 1), n + 1))
        return cls(perm, rz, rz0, work)


def reordered_sqrt_information(r: np.ndarray, z: np.ndarray, perm: np.ndarray) -> np.ndarray:
    """A square-root information ``[R z]`` with its columns in the order ``perm``.

    Parameters
    ----------
    r : ndarray, shape (p, p)
        Upper-triangular ``R`` (``RᵀR = A``, the information).
    z : ndarray, shape (p,)
        ``R θ``.
    perm : ndarray of int, shape (p,)
        Column ``q`` of the result is parameter ``perm[q]``.

    Returns
    -------
    ndarray, shape (p, p + 1)
        ``[R' z']``, upper triangular in its first ``p`` columns, C-contiguous.

    Notes
    -----
    ``[R' z']`` is the R factor of the QR factorisation of ``[R P  z]`` (``P`` the permutation
    matrix), so ``R'ᵀR' = Pᵀ A P`` and ``R'ᵀz' = Pᵀ Rᵀz``: an orthogonal transformation of the
    rows changes neither the information nor the information vector, and ``R'⁻¹z'`` is θ in
    the order ``perm``. The compiled updates keep their factor in an order that saves work
    (the offsets' columns first).
    """
    n = r.shape[0]
    m = np.empty((n, n + 1))
    m[:, :n] = np.asarray(r, dtype=float)[:, perm]
    m[:, n] = z
    if np.array_equal(perm, np.arange(n)):
        return m
    return np.ascontiguousarray(np.triu(np.linalg.qr(m, mode="r")))


def textbook_rls(
    phi: np.ndarray,
    y: np.ndarray,
    *,
    forgetting: float = 1.0,
    theta0: np.ndarray | None = None,
    p0: float | np.ndarray = 1e2,
) -> tuple[np.ndarray, np.ndarray]:
    """The textbook covariance-form RLS (2.14)–(2.15), one ``solve`` per sample.

    A reference and a baseline only (tests and benchmarks): it is not numerically sound.

    Parameters
    ----------
    phi : ndarray, shape (T, r, p)
    y : ndarray, shape (T, r)
    forgetting, theta0, p0
        As for :class:`OnlineRLS` (``p0``: a number, ``p`` variances or a ``p×p`` matrix, so
        that a run can be continued from a returned covariance).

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
    p0 = np.asarray(p0, dtype=float)
    cov = p0.copy() if p0.ndim == 2 else np.diag(np.broadcast_to(p0, (p,))).astype(float)
    eye = np.eye(phi.shape[1])
    lam = float(forgetting)
    for k in range(phi.shape[0]):
        ph = phi[k]
        fp = cov @ ph.T
        gain = np.linalg.solve(lam * eye + ph @ fp, fp.T).T
        theta = theta + gain @ (y[k] - ph @ theta)
        cov = (cov - gain @ fp.T) / lam
    return theta, cov


# =========================================================================================
# Replay of a whole log: the same recursion, block by block
# =========================================================================================

RESET_KINDS = ("none", "trace", "eig", "detect")


@dataclass(frozen=True)
class ResetPolicy:
    """When to reset the covariance (2.1.3, "covariance resetting").

    Attributes
    ----------
    kind : {'none', 'trace', 'eig', 'detect'}
        ``trace``: when ``tr P̃ < value``; ``eig``: when the smallest eigenvalue of ``P̃`` is
        below ``value`` (the most certain direction has become too certain, Goodwin and
        Sin's minimum-eigenvalue rule); ``P̃ = S⁻¹ P S⁻¹`` is the covariance in units of the
        physical parameter scales ``S``. ``detect``: when the χ² test of
        :mod:`loadid_cli.estimators.detect` finds a change in the residuals.
    value : float or None
    """

    kind: str = "none"
    value: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in RESET_KINDS:
            raise OptionError(f"reset must be one of {RESET_KINDS}, not {self.kind!r}")
        if self.kind in ("trace", "eig"):
            if self.value is None or not (np.isfinite(self.value) and self.value > 0):
                raise OptionError(
                    f"reset {self.kind} needs a positive bound, e.g. {self.kind}:1e-4")

    @classmethod
    def parse(cls, text: str | None) -> ResetPolicy:
        """``None``/``none``, ``trace:V``, ``eig:V`` or ``detect``."""
        if text is None:
            return cls()
        kind, _, value = str(text).partition(":")
        kind = kind.strip().lower()
        if kind in ("none", "detect"):
            if value:
                raise OptionError(f"reset {kind!r} takes no value")
            return cls(kind)
        try:
            v = float(value)
        except ValueError:
            raise OptionError(
                f"reset {text!r}: expected trace:VALUE, eig:VALUE or detect"
            ) from None
        return cls(kind, v)

    def __str__(self) -> str:
        return self.kind if self.value is None else f"{self.kind}:{self.value:g}"


@dataclass(frozen=True)
class Trajectory:
    """The estimate over time, decimated.

    Attributes
    ----------
    names : tuple of str
        Parameter names.
    t : ndarray, shape (K,)
        Time of every row (end of its block, s).
    theta, std : ndarray, shape (K, p)
        Estimate and standard deviation ``√diag P`` (whitened rows: the covariance when the
        noise deviations are right; for λ < 1 an upper bound).
    resets : ndarray of int, shape (K,)
        Number of resets so far.
    """

    names: tuple[str, ...]
    t: np.ndarray
    theta: np.ndarray
    std: np.ndarray
    resets: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)

    def column(self, name: str) -> np.ndarray:
        return self.theta[:, self.names.index(name)]

    def to_csv(self, fast: bool | None = None) -> str:
        """CSV text: ``t``, every parameter, ``<name>_std`` for each, ``resets``.

        ``t`` as ``%.6f``, the estimates and deviations as ``%.10g``, ``resets`` as ``%d``.
        ``fast`` writes the same text by a compiled kernel
        (:func:`loadid_cli._numtext.write_rows`);
        Python's formatting is the reference. Default: when numba is installed, for 500 000
        numbers or more (or when the kernels are loaded already).
        """
        return b"".join(self.csv_parts(fast)).decode("utf-8")

    def csv_parts(self, fast: bool | None = None) -> list[bytes | np.ndarray]:
        """:meth:`to_csv`'s text as UTF-8 pieces (bytes-like, in order), for a binary file.

        The compiled path's pieces are the kernels' own buffers (uint8 arrays): a file writes
        them without the decoded string and the joined copy, two copies of the text (40 MB
        for a 10-minute log at 10 ms rows).
        """
        header = ",".join(["t", *self.names, *(f"{n}_std" for n in self.names), "resets"])
        values = np.column_stack([self.t, self.theta, self.std]).astype(float)
        counts = np.asarray(self.resets, dtype=np.int64)
        if not _use_fast(fast, values.size, _FAST_MIN_VALUES):
            fmt = ",".join(["%.6f"] + ["%.10g"] * (2 * len(self.names))) + ",%d"
            lines = [header] + [fmt % (*row, c) for row, c in zip(values.tolist(),
                                                                   counts.tolist(),
                                                                   strict=True)]
            return [("\n".join(lines) + "\n").encode("utf-8")]
        # pieces of rows on the worker threads (the kernel runs without the GIL)
        return [(header + "\n").encode("utf-8"),
                *_kernels().rows_pieces(values, True, False, counts, b"\n",
                                        pieces=2 * thread_count(), map_fn=ordered_map)]


def _lower_inverse(low: np.ndarray) -> np.ndarray:
    """Inverse of a stack of lower-triangular matrices by forward substitution.

    Vectorised over the stack (numpy's batched ``inv`` is an LU solve per matrix, several
    times slower for 22×22 blocks); forward substitution is backward stable.
    """
    p = low.shape[-1]
    out = np.zeros_like(low)
    for i in range(p):
        row = -np.matmul(low[:, i : i + 1, :i], out[:, :i, :])[:, 0]
        row[:, i] += 1.0
        out[:, i, :] = row / low[:, i, i : i + 1]
    return out


_SCHUR_SPLIT = 10  # the ten inertial parameters; the offsets follow them


def _diagonal_tail(a: np.ndarray, q: int) -> bool:
    """Whether ``A[q:, q:]`` is diagonal in every matrix of the stack."""
    tail = a[:, q:, q:]
    return tail.shape[1] > 0 and not np.any(tail - np.einsum("kii->ki", tail)[:, :, None]
                                            * np.eye(tail.shape[1]))


def _schur_diag_solve(a: np.ndarray, b: np.ndarray, q: int):
    """θ = A⁻¹b and diag A⁻¹ when the trailing block ``A₂₂`` is diagonal.

    Notes
    -----
    With ``A = [[A₁₁, A₁₂], [A₂₁, Δ]]`` and ``Δ`` diagonal (offset columns are the identity,
    so their information is a weighted count times the identity), block elimination of the
    offsets first gives the Schur complement ``S = A₁₁ − A₁₂ Δ⁻¹ A₂₁`` (SPD, 10×10), and::

        θ₁ = S⁻¹ (b₁ − A₁₂ Δ⁻¹ b₂),        θ₂ = Δ⁻¹ (b₂ − A₂₁ θ₁)
        diag P₁₁ = diag S⁻¹,              diag P₂₂ = Δ⁻¹ + diag(M S⁻¹ Mᵀ),  M = Δ⁻¹ A₂₁

    This is Cholesky with the offsets eliminated first, at a fifth of the cost for 22
    parameters.
    """
    delta = np.einsum("kii->ki", a[:, q:, q:])
    m = a[:, q:, :q] / delta[:, :, None]  # Δ⁻¹ A₂₁
    schur = a[:, :q, :q] - np.matmul(a[:, :q, q:], m)
    rhs = b[:, :q] - np.matmul(b[:, None, q:], m)[:, 0]
    d = 1.0 / np.sqrt(np.einsum("kii->ki", schur))
    dd = d[:, :, None] * d[:, None, :]
    linv = _lower_inverse(np.linalg.cholesky(schur * dd))
    cov1 = np.matmul(np.swapaxes(linv, -1, -2), linv) * dd
    th1 = np.matmul(cov1, rhs[:, :, None])[:, :, 0]
    th2 = b[:, q:] / delta - np.matmul(m, th1[:, :, None])[:, :, 0]
    var2 = 1.0 / delta + np.sum(np.matmul(m, cov1) * m, axis=2)
    return np.hstack([th1, th2]), np.hstack([np.einsum("kii->ki", cov1), var2])


def _jacobi_solve(a: np.ndarray, b: np.ndarray, full: bool = True):
    """θ = A⁻¹b and P = A⁻¹ for a stack of SPD matrices, with diagonal (column) scaling.

    Scaling by ``D = diag(A)^{-1/2}`` is the column scaling of the regressor: the Cholesky
    factor is taken of ``D A D = L Lᵀ``, which has a unit diagonal, and
    ``P = D L⁻ᵀ L⁻¹ D`` is symmetric positive definite by construction. With ``full=False``
    only ``diag P`` is returned (shape (k, p)); when the offsets' block is diagonal it is
    computed by :func:`_schur_diag_solve`.
    """
    if not full and a.shape[-1] > _SCHUR_SPLIT and _diagonal_tail(a, _SCHUR_SPLIT):
        try:
            with np.errstate(all="ignore"):
                th, var = _schur_diag_solve(a, b, _SCHUR_SPLIT)
            if np.all(np.isfinite(th)) and np.all(var > 0):
                return th, var
        except np.linalg.LinAlgError:
            pass  # a Schur complement that rounding made indefinite: the full path below
    d = 1.0 / np.sqrt(np.einsum("...ii->...i", a))
    dd = d[..., :, None] * d[..., None, :]
    try:
        linv = _lower_inverse(np.linalg.cholesky(a * dd))
    except np.linalg.LinAlgError:  # pragma: no cover - A holds the prior's information
        cov = np.linalg.pinv(a * dd, hermitian=True) * dd
        cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
        theta = np.einsum("...ij,...j->...i", cov, b)
        return theta, (cov if full else np.einsum("...ii->...i", cov))
    z = np.einsum("...ij,...j->...i", linv, d * b)
    theta = d * np.einsum("...ji,...j->...i", linv, z)
    if not full:
        return theta, np.einsum("...ij,...ij->...j", linv, linv) * d**2
    cov = np.matmul(np.swapaxes(linv, -1, -2), linv) * dd
    return theta, cov


class _BasisSums:
    """The block sums of regressor rows ``Φ_k[j] = [u_k C_j | s_j e_j]`` from moments of ``u``.

    ``C`` (b, r, p) and ``s`` (r,) are :meth:`~loadid_cli.models.LinearModel.
    regressor_coefficients` (rows already whitened); ``expand(u)`` gives the rows themselves
    (for the numpy path and the order of the factorisations). With the moments of a block
    (:func:`._rls_kernels.block_stats`: ``M = Σ w u uᵀ``, ``V = Σ w u yᵀ``, ``Σ w u``,
    ``Σ w y``, ``Σ w``), for the columns ``q, q' < 10`` and the offsets ``10 + j``::

        S[q, q'] = Σ_j Σ_ab C[a, j, q] C[b, j, q'] M[a, b]      b[q] = Σ_aj C[a, j, q] V[a, j]
        S[q, 10 + j] = s_j Σ_a C[a, j, q] (Σ w u)_a             b[10 + j] = s_j (Σ w y)_j
        S[10 + j, 10 + j] = s_j² Σ w                             (other offsets' pairs: 0)

    The first two are one matrix product each over a batch of blocks (BLAS), the third one
    more: the regressor rows are never formed.
    """

    def __init__(self, coef: np.ndarray, scale: np.ndarray, offsets: bool, expand) -> None:
        nb, r, _ = coef.shape
        self.expand, self.offsets, self.r, self.nb = expand, offsets, r, nb
        c = coef[:, :, :10]
        ia, ib = np.triu_indices(nb)
        self.iq, self.ir = np.triu_indices(10)
        g = np.einsum("ajq,bjr->abqr", c, c)
        pair = g + g.transpose(1, 0, 2, 3)  # M[a, b] stands for M[a, b] and M[b, a]
        gm = np.where((ia == ib)[:, None, None], g[ia, ib], pair[ia, ib])
        self.m_map = np.ascontiguousarray(gm[:, self.iq, self.ir])  # (b(b+1)/2, 55)
        self.v_map = np.ascontiguousarray(c.reshape(nb * r, 10))  # V row by row: a r + j
        self.u_map = np.ascontiguousarray(
            (c * scale[None, :, None]).transpose(0, 2, 1).reshape(nb, 10 * r))
        self.scale = scale
        self.n_stats = nb * (nb + 1) // 2 + nb * r + nb + r + 1

    def fill(self, stats: np.ndarray, s_blk: np.ndarray, b_blk: np.ndarray) -> None:
        """The upper triangle of ``S`` and ``b`` of every block from its moments ``stats``."""
        k, nb, r = stats.shape[0], self.nb, self.r
        nu = nb * (nb + 1) // 2
        m, v = stats[:, :nu], stats[:, nu : nu + nb * r]
        su, sy, sw = (stats[:, nu + nb * r : nu + nb * r + nb],
                      stats[:, nu + nb * r + nb : -1], stats[:, -1])
        s_blk[:, self.iq, self.ir] = m @ self.m_map
        b_blk[:, :10] = v @ self.v_map
        if self.offsets:
            s_blk[:, :10, 10:] = (su @ self.u_map).reshape(k, 10, r)
            s_blk[:, 10:, 10:] = 0.0
            idx = 10 + np.arange(r)
            s_blk[:, idx, idx] = sw[:, None] * self.scale[None, :] ** 2
            b_blk[:, 10:] = sy * self.scale[None, :]


class _BlockReplay:
    """The recursion of :class:`OnlineRLS` evaluated exactly at the end of blocks of samples.

    For a block of ``n`` samples with per-sample forgetting ``λ_j`` (``L_j = Σ_{i≤j} ln λ_i``,
    ``W = exp(L_n)``, ``w_j = exp(L_n − L_j)``), unrolling the recursion gives::

        A_end = W A_start + (1 − W) P₀⁻¹ + Σ_j w_j Φ_jᵀΦ_j
        b_end = W b_start + (1 − W) P₀⁻¹θ₀ + Σ_j w_j Φ_jᵀy_j

    since the prior's coefficients telescope, ``Σ_j (1 − λ_j) Π_{i>j} λ_i = 1 − W``. The
    block sums are one Gram matrix of the block's weighted rows; the block-to-block recursion
    is a first-order linear filter (a cumulative sum when λ = 1); θ and ``P`` are solved only
    where they are needed (trajectory rows, reset tests).
    """

    # noqa below: private, built only by replay_arrays; one keyword per setting of the replay
    def __init__(self, *, p, a0, theta0, log_lambda, tau, block, every_blocks,  # noqa: PLR0913
                 policy, detector, scales, t0, dt0, fast=False, basis=None):
        self.p = p
        self.basis = basis  # the chunks hold the rows' basis functions (_BasisSums)
        self.a0 = a0
        self.prior = theta0.copy()
        self.b0 = a0 @ theta0
        self.a = a0.copy()
        self.b = self.b0.copy()
        self.theta = theta0.copy()
        self.cov = np.linalg.inv(a0)
        self.log_lambda = log_lambda
        self.tau = tau
        self.block = block
        self.every = every_blocks
        self.policy = policy
        self.detector = detector
        self.det_state = detector.start(t0) if detector is not None else None
        self.inv_s2 = 1.0 / scales**2
        self.t_prev = t0 - dt0
        self.n_blocks = 0
        self.resets: list[ResetEvent] = []
        self.rows_t: list[np.ndarray] = []
        self.rows_theta: list[np.ndarray] = []
        self.rows_std: list[np.ndarray] = []
        self.rows_resets: list[np.ndarray] = []
        self.last_row_block = -1
        self.carry: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        # the compiled path (reset='none' only); θ and P are then solved at finish()
        self.fast = fast and policy.kind == "none"
        self.stale = False
        self.perm: np.ndarray | None = None

    # -- feeding ------------------------------------------------------------------------------
    def feed(self, t: np.ndarray, phi: np.ndarray, y: np.ndarray) -> None:
        n = self.block
        if self.carry is not None:
            # complete the block that the previous chunk began (copying only its samples)
            ct, cp, cy = self.carry
            need = n - ct.size
            self.carry = None
            head = (np.concatenate([ct, t[:need]]), np.concatenate([cp, phi[:need]]),
                    np.concatenate([cy, y[:need]]))
            if head[0].size < n:
                self.carry = head
                return
            self._process(*head, n)
            t, phi, y = t[need:], phi[need:], y[need:]
        if self.n_blocks == 0 and n > 1 and t.size:
            # the first sample is a block of its own: the later blocks then end on
            # t0 + k·(n samples), so the trajectory rows fall on the grid of ``every``
            # (0, 0.01, 0.02 s), not one sample before it
            self._process(t[:1], phi[:1], y[:1], 1)
            t, phi, y = t[1:], phi[1:], y[1:]
        full = (t.size // n) * n
        if full:
            self._process(t[:full], phi[:full], y[:full], n)
        if full < t.size:
            self.carry = (t[full:], phi[full:], y[full:])

    def finish(self) -> None:
        if self.carry is not None:
            ct, cp, cy = self.carry
            self.carry = None
            self._process(ct, cp, cy, ct.size)
        if self.stale:
            th, cov = _jacobi_solve(self.a[None], self.b[None])
            self.theta, self.cov = th[0], cov[0]
            self.stale = False
        if self.last_row_block != self.n_blocks - 1:
            self._record(np.array([self.t_prev]), self.theta[None], np.diag(self.cov)[None],
                         np.array([len(self.resets)]))
            self.last_row_block = self.n_blocks - 1

    def _record(self, t, theta, var, resets) -> None:
        self.rows_t.append(np.asarray(t, dtype=float))
        self.rows_theta.append(theta)
        self.rows_std.append(np.sqrt(np.maximum(var, 0.0)))
        self.rows_resets.append(np.asarray(resets, dtype=int))

    # -- one run of whole blocks ----------------------------------------------------------------
    def _process(self, t: np.ndarray, phi: np.ndarray, y: np.ndarray, n: int) -> None:
        p = self.p
        nb = t.size // n
        r = phi.shape[1]
        if self.tau is None:
            ell = np.full(t.size, self.log_lambda)
        else:
            ell = -np.diff(t, prepend=self.t_prev) / self.tau
        if self.fast and self._process_fast(t, phi, y, n, ell):
            return
        if self.basis is not None:
            phi = self.basis.expand(phi)
        self.t_prev = float(t[-1])
        cum = np.cumsum(ell.reshape(nb, n), axis=1)
        wb = np.exp(cum[:, -1])
        s_blk, b_blk = self._block_sums(phi, y, nb, n, cum, np.all(ell == 0.0))
        xy = y.reshape(nb, n * r, 1)
        t_end = t[n - 1 :: n]
        detect = self.policy.kind == "detect"
        need_all = self.policy.kind != "none"
        start = 0
        while start < nb:
            a_seq, b_seq = self._recur(wb[start:], s_blk[start:], b_blk[start:])
            k = a_seq.shape[0]
            g = self.n_blocks + start + np.arange(k)
            rows = g % self.every == 0  # block g ends at t0 + g·(block): rows at k·every
            var = None
            if need_all:
                th, cov = _jacobi_solve(a_seq, b_seq)
            else:
                # θ and diag P at the trajectory rows; the full P only at the last block
                idx = np.flatnonzero(rows[:-1])
                th = np.full((k, p), np.nan)
                var = np.full((k, p), np.nan)
                if idx.size:
                    th[idx], var[idx] = _jacobi_solve(a_seq[idx], b_seq[idx], full=False)
                th_last, cov_last = _jacobi_solve(a_seq[-1:], b_seq[-1:])
                th[-1], var[-1] = th_last[0], np.diag(cov_last[0])
                cov = None
            hit, stat = None, float("nan")
            if self.policy.kind == "trace":
                crit = np.einsum("kii,i->k", cov, self.inv_s2)
                below = np.flatnonzero(crit < self.policy.value)
                hit = int(below[0]) if below.size else None
                stat = float(crit[hit]) if hit is not None else stat
            elif self.policy.kind == "eig":
                scaled = cov * np.sqrt(self.inv_s2)[:, None] * np.sqrt(self.inv_s2)[None, :]
                crit = np.linalg.eigvalsh(scaled)[:, 0]
                below = np.flatnonzero(crit < self.policy.value)
                hit = int(below[0]) if below.size else None
                stat = float(crit[hit]) if hit is not None else stat
            elif detect:
                prev_th = np.vstack([self.theta[None], th[:-1]])
                prev_cov = np.concatenate([self.cov[None], cov[:-1]])
                e = xy[start:, :, 0] - self._predict(phi, nb, n, start, prev_th)
                q = np.einsum("bi,bi->b", e, e)
                ps = np.matmul(prev_cov, s_blk[start:])
                tr1 = np.einsum("bii->b", ps)
                tr2 = np.einsum("bij,bji->b", ps, ps)
                dof = np.full(k, float(n * r))
                hit, stat = self.detector.scan(self.det_state, t_end[start:], q, dof, tr1, tr2)
            last = k - 1 if hit is None else hit
            keep = np.flatnonzero(rows[: last + 1])
            n_res = len(self.resets)
            if hit is not None:
                self.resets.append(ResetEvent(float(t_end[start + hit]), self.policy.kind, stat))
            if keep.size:
                counts = np.full(keep.size, n_res)
                if hit is not None and keep[-1] == last:
                    counts[-1] += 1
                v = var[keep] if var is not None else np.einsum("kii->ki", cov[keep])
                self._record(t_end[start + keep], th[keep], v, counts)
                self.last_row_block = int(g[keep[-1]])
            self.a, self.b = a_seq[last].copy(), b_seq[last].copy()
            self.theta = th[last].copy()
            self.cov = cov[last].copy() if cov is not None else cov_last[0].copy()
            if hit is not None:
                # covariance resetting: forget the data, keep θ as the new prior
                self.prior = self.theta.copy()
                self.b0 = self.a0 @ self.prior
                self.a, self.b = self.a0.copy(), self.b0.copy()
                self.cov = np.linalg.inv(self.a0)
            start += last + 1
        self.n_blocks += nb

    def _process_fast(self, t, phi, y, n, ell) -> bool:
        """:meth:`_process` for ``reset='none'`` by the compiled kernel.

        θ and ``P`` are left stale (solved at :meth:`finish`). Returns False, with the state
        untouched, when an information matrix is not positive definite to rounding: the
        numpy path then takes the run.
        """
        nb = t.size // n
        g0 = self.n_blocks
        first = (-g0) % self.every  # the first block of the run that is a trajectory row
        rows = np.arange(first, nb, self.every)
        theta = np.empty((rows.size, self.p))
        var = np.empty((rows.size, self.p))
        if self.perm is None:
            # factorisations in the order sparsest column first (see _FastState)
            head = phi[:64] if self.basis is None else self.basis.expand(phi[:64])
            counts = np.count_nonzero(head, axis=(0, 1))
            self.perm = np.argsort(counts, kind="stable").astype(np.int64)
        kern = _kernels()
        phi, y, ell = (np.ascontiguousarray(v) for v in (phi, y, ell))
        p = self.p
        r = y.shape[1]
        cols, counts = np.empty((r, p), dtype=np.int64), np.empty(r, dtype=np.int64)
        if self.basis is None:
            # the support of every row from the first samples; the kernel checks the others
            kern.supports(phi[:64], cols, counts)
        free: list[tuple[np.ndarray, ...]] = []  # buffers to reuse
        sums = self._batch_sums(kern, phi, y, ell, n, min(nb, _SUM_BLOCKS), free)

        def solves(item):  # θ and diag P at a batch's rows, on a worker thread
            lo, k, buf, a_start, b_start, row = item
            s_blk, b_blk, logw, _ = buf
            got = kern.recurse_blocks(s_blk[:k], b_blk[:k], logw[:k], g0 + lo, self.every,
                                      self.perm, a_start, b_start, self.a0, self.b0,
                                      theta[row:], var[row:])
            return got, buf

        a, b = self.a.copy(), self.b.copy()
        done = 0  # trajectory rows of the batches accumulated
        todo = list(range(0, nb, _SUM_BLOCKS))  # the first block of every batch
        failed = False

        def accumulated(batches):
            # in this thread and in order, the recursion through each batch (additions
            # only); the solves, started from the state before the batch, go to the workers
            nonlocal done
            for code, lo, k, buf in batches:
                if code == -2:
                    return
                s_blk, b_blk, logw, _ = buf
                a_start, b_start = a.copy(), b.copy()
                kern.accumulate_blocks(s_blk[:k], b_blk[:k], logw[:k], a, b, self.a0,
                                       self.b0)
                row = done
                done += len(range((-(g0 + lo)) % self.every, k, self.every))
                todo.pop(0)
                yield lo, k, buf, a_start, b_start, row

        for attempt in range(2):
            # the sums in this thread, the solves on the workers: a worker that has waited
            # (the caller reading or building the next chunk) starts slow on this machine
            # class, and the sums, twice the solves' work, then set the pace (bench_rls)
            batches = (sums(item) for item in [(lo, min(nb, lo + _SUM_BLOCKS), cols, counts)
                                               for lo in todo])
            solved = ordered_map(solves, accumulated(batches))
            try:
                for got, buf in solved:
                    failed = failed or got < 0
                    free.append(buf)
            finally:
                solved.close()  # no batch is left queued
                batches.close()
            if failed:
                return False
            if not todo:
                break
            if attempt:
                return False
            # a later sample has other nonzero entries: the supports of the whole run, and
            # buffers, in new arrays (a batch still running uses the old ones)
            cols, counts = np.empty((r, p), dtype=np.int64), np.empty(r, dtype=np.int64)
            kern.supports(phi, cols, counts)
            free.clear()
        if done != rows.size:
            return False
        self.a, self.b = a, b
        self.t_prev = float(t[-1])
        if rows.size:
            self._record(t[n - 1 :: n][rows], theta, var, np.full(rows.size, len(self.resets)))
            self.last_row_block = g0 + int(rows[-1])
        self.n_blocks += nb
        self.stale = True
        return True

    def _batch_sums(self, kern, phi, y, ell, n, size, free):  # noqa: PLR0913
        """The function that sums a batch of blocks (in the calling thread, see
        :meth:`_process_fast`), into a buffer of ``free`` (one whose solves are done) or a new
        one."""
        p, basis = self.p, self.basis

        def sums(item):
            lo, hi, cols, counts = item
            try:
                buf = free.pop()  # atomic under the GIL
            except IndexError:
                buf = (np.empty((size, p, p)), np.empty((size, p)), np.empty(size),
                       np.empty((size, basis.n_stats)) if basis is not None else None)
            s_blk, b_blk, logw, stats = buf
            sl = slice(lo * n, hi * n)
            if basis is None:
                code = kern.block_sums(phi[sl], y[sl], ell[sl], n, cols, counts, s_blk, b_blk,
                                       logw)
            else:  # from the moments of the basis functions
                code = kern.block_stats(phi[sl], y[sl], ell[sl], n, stats, logw)
                basis.fill(stats[: hi - lo], s_blk[: hi - lo], b_blk[: hi - lo])
            return code, lo, hi - lo, buf

        return sums

    def _block_sums(self, phi, y, nb, n, cum, unweighted):
        """``Σ_j w_j Φ_jᵀΦ_j`` and ``Σ_j w_j Φ_jᵀy_j`` of every block (one Gram each)."""
        p, r = self.p, phi.shape[1]
        xp = phi.reshape(nb, n * r, p)
        xy = y.reshape(nb, n * r, 1)
        xt = np.swapaxes(xp, 1, 2)
        if unweighted:
            return np.matmul(xt, xp), np.matmul(xt, xy)[..., 0]
        # Φᵀ diag(w) Φ over the block's rows
        wphi = xp * np.repeat(np.exp(cum[:, -1:] - cum), r, axis=1)[:, :, None]
        return np.matmul(xt, wphi), np.matmul(np.swapaxes(wphi, 1, 2), xy)[..., 0]

    def _predict(self, phi, nb, n, start, theta):
        """``Φ_j θ_block`` for the samples of blocks ``start…``, shape (k, n r)."""
        r = phi.shape[1]
        return np.einsum("bip,bp->bi", phi.reshape(nb, n * r, self.p)[start:], theta)

    def _recur(self, wb: np.ndarray, s: np.ndarray, bvec: np.ndarray):
        """``A_k = W_k A_{k−1} + (1 − W_k) A₀ + S_k`` (and b) from the current state."""
        if np.all(wb == 1.0):
            a_out = np.cumsum(s, axis=0)
            a_out += self.a
            return a_out, self.b + np.cumsum(bvec, axis=0)
        a_x = s + (1.0 - wb)[:, None, None] * self.a0
        b_x = bvec + (1.0 - wb)[:, None] * self.b0
        if np.all(wb == wb[0]):
            w = float(wb[0])
            k = wb.size
            af = a_x.reshape(k, -1)
            from scipy.signal import lfilter  # slow to import; only this path needs it

            a_out = lfilter([1.0], [1.0, -w], af, axis=0, zi=w * self.a.reshape(1, -1))[0]
            b_out = lfilter([1.0], [1.0, -w], b_x, axis=0, zi=w * self.b[None])[0]
            return a_out.reshape(s.shape), b_out
        a_out = np.empty_like(a_x)
        b_out = np.empty_like(b_x)
        a, b = self.a, self.b
        for i in range(wb.size):
            a = wb[i] * a + a_x[i]
            b = wb[i] * b + b_x[i]
            a_out[i], b_out[i] = a, b
        return a_out, b_out

    def trajectory(self, names: tuple[str, ...]) -> Trajectory:
        p = self.p
        if not self.rows_t:
            empty = np.zeros((0, p))
            return Trajectory(names, np.zeros(0), empty, empty, np.zeros(0, dtype=int))
        return Trajectory(
            names=names,
            t=np.concatenate(self.rows_t),
            theta=np.vstack(self.rows_theta),
            std=np.vstack(self.rows_std),
            resets=np.concatenate(self.rows_resets),
        )


def replay_arrays(  # noqa: PLR0913 - keyword-only, the settings of RecursiveLeastSquares
    chunks,
    *,
    n_parameters: int,
    forgetting: float = 1.0,
    memory: float | None = None,
    theta0: np.ndarray | None = None,
    p0: np.ndarray | float = 1e6,
    block: int = 10,
    every_blocks: int = 1,
    reset: ResetPolicy | None = None,
    detector: ChiSquareDetector | None = None,
    scales: np.ndarray | None = None,
    fast: bool | None = None,
):
    """Replay ``(t, Φ, y)`` chunks through the block recursion (the kernel of the estimator).

    Parameters
    ----------
    chunks : iterable of (t (T,), phi (T, r, p), y (T, r))
        Consecutive pieces of the log, rows already whitened.
    n_parameters : int
    forgetting, memory : float
        λ per sample, or the time constant τ (s) with ``λ_k = exp(−Δt_k/τ)``.
    theta0, p0
        Prior (``p0``: variances in θ's units, a number or ``p`` of them).
    block : int
        Samples per block: θ, ``P`` and the reset tests are evaluated at the end of blocks.
    every_blocks : int
        A trajectory row every this many blocks (and the last).
    reset : ResetPolicy
    detector : ChiSquareDetector
        Needed for ``reset=detect``.
    scales : ndarray
        Physical scales for the ``trace``/``eig`` bounds (default ones).
    fast : bool, optional
        With ``reset='none'``, run the blocks compiled with numba
        (:func:`._rls_kernels.block_sums` in the calling thread,
        :func:`._rls_kernels.recurse_blocks` on the worker threads); default: when numba is
        installed. The other reset policies run the numpy reference.

    Returns
    -------
    state : _BlockReplay
        With ``theta``, ``cov`` (``P``), ``a`` (information), ``resets`` and
        ``trajectory(names)``.
    """
    return _replay_chunks(chunks, n_parameters=n_parameters, forgetting=forgetting,
                          memory=memory, theta0=theta0, p0=p0, block=block,
                          every_blocks=every_blocks, reset=reset, detector=detector,
                          scales=scales, fast=fast)


def _replay_chunks(chunks, *, n_parameters, forgetting, memory, theta0, p0, block,  # noqa: PLR0913
                   every_blocks, reset, detector, scales, fast, basis=None):
    """:func:`replay_arrays`; with ``basis`` (:class:`_BasisSums`), the chunks hold the rows'
    basis functions ``u`` (T, b) in place of Φ."""
    p = int(n_parameters)
    theta0 = np.zeros(p) if theta0 is None else np.asarray(theta0, dtype=float)
    p0 = np.broadcast_to(np.asarray(p0, dtype=float), (p,))
    a0 = np.diag(1.0 / p0)
    reset = reset or ResetPolicy()
    if reset.kind == "detect" and detector is None:
        detector = ChiSquareDetector()
    scales = np.ones(p) if scales is None else np.asarray(scales, dtype=float)
    state = None
    for t, phi, y in chunks:
        if state is None:
            dt0 = float(np.median(np.diff(t))) if t.size > 1 else 0.0
            state = _BlockReplay(
                p=p, a0=a0, theta0=theta0,
                log_lambda=float(np.log(forgetting)), tau=memory, block=int(block),
                every_blocks=int(every_blocks), policy=reset, detector=detector,
                scales=scales, t0=float(t[0]), dt0=dt0, fast=_use_fast(fast), basis=basis,
            )
        state.feed(np.asarray(t, dtype=float), np.asarray(phi, dtype=float),
                   np.asarray(y, dtype=float))
    if state is None:
        raise OptionError("replay_arrays needs at least one chunk")
    state.finish()
    return state


# =========================================================================================
# The estimator on a Problem
# =========================================================================================


def _whiten(a: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``a / sigma``, in place when ``a`` is a fresh array of its own (no 40 MB copy a chunk)."""
    if a.flags.owndata and a.flags.writeable and a.dtype == np.float64:
        return np.divide(a, sigma, out=a)
    return a / sigma


@dataclass(frozen=True)
class Replay:
    """The outcome of a replay: the final estimate, its trajectory and the resets."""

    estimate: Estimate
    trajectory: Trajectory
    resets: tuple[ResetEvent, ...]


@runtime_checkable
class RecursiveEstimator(Protocol):
    """An estimator that also replays a log sample by sample (RLS, gradient).

    ``replay`` returns the final estimate (the one ``fit`` returns), its trajectory and the
    covariance resets.
    """

    def fit(self, problem: Problem) -> Estimate: ...

    def replay(self, problem: Problem) -> Replay: ...


@dataclass(frozen=True, kw_only=True)
class RecursiveLeastSquares:
    """Recursive least squares (2.14) replayed over a log, with forgetting and resetting.

    Parameters
    ----------
    forgetting : float
        Forgetting factor per sample, ``0 < λ ≤ 1`` (2.15); 1 keeps every sample.
    memory : float, optional
        Forgetting as a time constant τ in seconds instead: ``λ_k = exp(−Δt_k/τ)``. A
        per-sample λ means a different memory at each rate: at 1 kHz λ = 0.99 remembers
        only 0.1 s, too short to identify 22 parameters in noise.
    reset : str or ResetPolicy
        ``none``, ``trace:V``, ``eig:V`` or ``detect`` (see :class:`ResetPolicy`).
    p0 : float
        Initial (and reset) covariance in units of the physical scales squared:
        ``P₀ = p0 · diag(s²)`` (default 1e6: a diffuse start).
    theta0 : dict or array, optional
        Initial estimate (parameter name → value), zeros by default.
    block : float
        Seconds per block: θ, P and the reset tests are evaluated at the end of every block
        (default 0.01 s). The estimate is exact there; it is not evaluated in between.
    every : float
        Seconds between trajectory rows (rounded to whole blocks; default 0.01 s).
    weighting : {'noise', 'none'}
        ``noise`` whitens every channel by its noise deviation (third differences over the
        segment, as the batch estimator does), so that ``P`` is the parameter covariance.
    detector : ChiSquareDetector, optional
        The change test of ``reset='detect'``.
    threshold : float
        Identifiability threshold of the final estimate (as for the batch estimator).
    chunk_size : int
        Samples per chunk of the regressor; memory does not grow with the log.
    fast : bool, optional
        Replay compiled with numba (see :func:`replay_arrays`). Default: when numba is
        installed, for logs of 50 000 samples or more (a shorter log runs the numpy path
        unless the kernels are loaded already: importing numba would cost more than it saves).

    Notes
    -----
    The recursion is that of :class:`OnlineRLS` (square-root information form per sample,
    regularised forgetting against wind-up). Over a log, it is evaluated block by block in
    information form (see :class:`_BlockReplay`): the result at every block end is that of
    the per-sample recursion to rounding, at the cost of one Gram matrix per block.
    """

    forgetting: float = 1.0
    memory: float | None = None
    reset: str | ResetPolicy | None = None
    p0: float = 1e6
    theta0: dict | np.ndarray | None = None
    block: float = 0.01
    every: float = 0.01
    weighting: str = "noise"
    detector: ChiSquareDetector | None = None
    threshold: float = DEFAULT_THRESHOLD
    chunk_size: int = 20000
    fast: bool | None = None

    def __post_init__(self) -> None:
        if not (0.0 < float(self.forgetting) <= 1.0):
            raise OptionError(f"forgetting must satisfy 0 < λ ≤ 1, not {self.forgetting!r}")
        if self.memory is not None:
            if not (np.isfinite(self.memory) and self.memory > 0):
                raise OptionError("memory must be a positive number of seconds")
            if self.forgetting != 1.0:
                raise OptionError("give either forgetting or memory, not both")
        policy = self.reset if isinstance(self.reset, ResetPolicy) else ResetPolicy.parse(
            self.reset)
        object.__setattr__(self, "reset", policy)
        if not (np.isfinite(self.p0) and self.p0 > 0):
            raise OptionError("p0 must be a positive number")
        for name in ("block", "every"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise OptionError(f"{name} must be a positive number of seconds")
        check_common_options(self.threshold, self.chunk_size, self.weighting)

    method = "rls"

    def fit(self, problem: Problem) -> Estimate:
        """The final estimate of :meth:`replay`."""
        return self.replay(problem).estimate

    def replay(self, problem: Problem) -> Replay:
        """Replay ``problem`` sample by sample.

        Raises
        ------
        EstimationError
            With fewer measurements than parameters, or a bad initial estimate.
        """
        check_enough_data(problem)
        model = problem.model
        p = model.n_parameters
        names = model.parameter_names
        dt = sample_period(problem)
        n_block = max(1, int(round(self.block / dt)))
        every_blocks = max(1, int(round(self.every / (n_block * dt))))
        theta0 = theta0_vector(self.theta0, names)
        policy = self.reset
        if policy.kind in ("trace", "eig"):
            at_reset = self.p0 * (p if policy.kind == "trace" else 1.0)
            if policy.value >= at_reset:
                raise EstimationError(
                    f"reset bound {policy} is not below its value right after a reset "
                    f"({at_reset:g} for p0={self.p0:g}); it would reset at every block"
                )
        # the measurements once: the noise weights, the replay, the residual pass and the
        # internal-wrench check (a stacked model's measurements are the sensors' wrenches) read
        # them
        y_all = model.measurements(problem.recording, index_as_slice(problem.index),
                                   channel_major=True)
        # the options are good: the internal-wrench check of the final estimate, which depends
        # on the log alone, runs on a worker thread while this one prepares the replay (numpy
        # releases the GIL in its loops, so the two share the cores)
        internal = (background(internal_wrench_check, problem, y_all)
                    if model.kind == "stacked" else None)
        sigma = noise_weights(y_all, self.weighting)
        mean_force = mean_net_force(problem)  # once: the scales now and at the end
        scales = model_load_scales(model, mean_force, problem.recording.gravity)
        p0 = self.p0 * scales**2

        fast = _use_fast(self.fast, problem.n_samples, _FAST_MIN_SAMPLES)
        basis = None
        if fast and policy.kind == "none":
            # the compiled replay sums the blocks from the rows' basis functions: the rows
            # (Φ, 2112 bytes a sample for two arms) are never formed
            coef, scale = model.regressor_coefficients(sigma)
            basis = _BasisSums(coef, scale, model.offsets,
                               partial(model.rows_from_basis, sigma=sigma))

        def rows(item: tuple[np.ndarray, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            chunk, at = item  # at: where the chunk starts in y_all
            sl = index_as_slice(chunk)
            phi = (model.regressor_rows(problem.kinematics, sl, sigma=sigma)
                   if basis is None else model.basis_functions(problem.kinematics, sl))
            # a row per sample, as the replay reads it (a copy a chunk of the channel-major y)
            y = np.ascontiguousarray(y_all[at : at + chunk.size])
            return problem.recording.t[sl], phi, _whiten(y, sigma[None, :])

        # the worker threads build the next chunks' rows while the recursion (the compiled
        # kernel runs without the GIL) takes this one; at most two chunks a thread ahead
        chunks = ordered_map(rows, with_offsets(problem.chunks(self.chunk_size)))

        try:
            state = _replay_chunks(
                chunks, n_parameters=p, forgetting=self.forgetting, memory=self.memory,
                theta0=theta0, p0=p0, block=n_block, every_blocks=every_blocks, reset=policy,
                detector=self.detector, scales=scales, fast=fast, basis=basis,
            )
        finally:
            chunks.close()  # a replay that fails leaves no chunk queued
        resets = tuple(state.resets)
        details = RecursiveDetails(
            forgetting=self.forgetting,
            memory=self.memory,
            effective_memory_s=(self.memory if self.memory is not None else
                                (dt / -np.log(self.forgetting) if self.forgetting < 1
                                 else None)),
            p0=self.p0,
            reset=str(policy),
            resets=resets,
            n_resets=len(resets),
            block_samples=n_block,
            weighting=self.weighting,
            covariance="s² · A⁻¹ of the whitened, exponentially weighted rows",
            rank=0, residual_level=float("nan"),  # set by estimate_from_recursion
        )
        est = estimate_from_recursion(
            "rls", problem, RecursionState(state.theta, state.a, state.cov, state.a0), sigma,
            details, threshold=self.threshold, chunk_size=self.chunk_size, measurements=y_all,
            internal_wrench=None if internal is None else internal.result(),
            mean_force=mean_force)
        return Replay(est, state.trajectory(names), resets)
