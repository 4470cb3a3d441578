"""Batch (offline) weighted least squares with honest standard errors."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import EstimationError
from ..identifiability import (
    GRAVITY_NORM,
    Identifiability,
    analyze,
    evaluate_combinations,
    physical_scales,
)
from ..models import build_model
from .base import Estimate, Problem, check_common_options

__all__ = ["BatchLeastSquares", "channel_noise", "residual_correlation_length"]

_MICRO = 8  # samples per stored score block (memory: n/8 × p floats)


def channel_noise(y: np.ndarray, order: int = 3) -> np.ndarray:
    """Noise deviation of every column of ``y`` from its ``order``-th differences.

    Notes
    -----
    For white noise of deviation σ the ``k``-th difference has variance ``C(2k, k) σ²``
    (20 σ² for k = 3), while a signal that is smooth at the sample rate is all but removed.
    The deviation is taken robustly as 1.4826 × the median absolute deviation.
    """
    d = np.diff(y, n=order, axis=0)
    if d.shape[0] < 3:
        return np.std(y, axis=0)
    from math import comb

    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return 1.4826 * mad / np.sqrt(comb(2 * order, order))


def residual_correlation_length(e: np.ndarray, level: float = 0.05) -> tuple[int, np.ndarray]:
    """First lag at which the mean autocorrelation of the residual columns falls below ``level``.

    Returns the lag and the mean autocorrelation function up to it. The lags are summed
    directly and the search stops at the first one below ``level`` (residuals are rarely
    correlated over more than a few samples, so this is cheaper than an FFT of the log).
    """
    n = e.shape[0]
    max_lag = max(1, min(2000, n // 20))
    x = e - e.mean(axis=0)
    denom = np.einsum("ij,ij->j", x, x)
    good = denom > 0
    if not np.any(good):
        return 0, np.ones(1)
    x = x[:, good] / np.sqrt(denom[good])
    rho = [1.0]
    for lag in range(1, max_lag + 1):
        r = float(np.mean(np.einsum("ij,ij->j", x[:-lag], x[lag:])))
        rho.append(r)
        if r < level:
            return lag, np.array(rho)
    return max_lag, np.array(rho)


@dataclass(frozen=True)
class _Normal:
    """Accumulated whitened normal equations and the factor used for the SVD."""

    gram: np.ndarray
    rhs: np.ndarray
    factor: np.ndarray  # any F with FᵀF = gram (R of a QR, or Λ^½ Vᵀ of the Gram)
    qty: np.ndarray | None  # Qᵀb when the factor comes from a QR
    rss: float


@dataclass(frozen=True)
class BatchLeastSquares:
    """Weighted least squares over a whole segment, accumulated in chunks.

    Parameters
    ----------
    threshold : float
        Largest standard error, in units of a parameter's physical scale, of a direction
        still called observable (see :mod:`loadid_cli.identifiability`). Default 1.
    chunk_size : int
        Samples per chunk; memory does not grow with the log beyond the residuals.
    weighting : {'noise', 'none'}
        ``noise`` divides every measured channel by its noise deviation (estimated from
        third differences), so that a noisy F_z does not drown an accurate torque;
        ``none`` gives ordinary least squares.
    robust_covariance : bool
        Correct the covariance for residuals correlated in time (batch-means sandwich).
    solver : {'auto', 'qr', 'gram'}
        ``qr`` accumulates a tall-skinny QR, ``gram`` the equilibrated Gram matrix with one
        step of iterative refinement; ``auto`` uses the Gram path and falls back to QR when
        the observable part of the scaled regressor has a condition number above 1e5.

    Notes
    -----
    Rows are whitened, ``A = W Φ``. The columns are scaled by the physical parameter
    scales ``S`` before the decomposition ``A S = U Σ Vᵀ``; the directions that the noise
    cannot determine are dropped (minimum-norm solution on the observable subspace) and
    reported.

    The ``qr`` path stacks ``[R | Qᵀb]`` with each new chunk and re-triangularises, so the
    normal equations are never formed. The ``gram`` path forms ``AᵀA`` (10× faster here
    for long logs), takes its SVD in equilibrated columns, and refines the solution once
    with the exact residuals of the second pass, ``δ = (AᵀA)⁺ Aᵀ(b − Aθ)``; the error
    after one step is of order ``(κ² ε)²`` relative, below 1e-12 for κ ≤ 1e5 [3].

    The covariance is the sandwich ``(AᵀA)⁺ (Σ_b g_b g_bᵀ) (AᵀA)⁺`` with the score sums
    ``g_b = Σ_{k∈b} A_kᵀ e_k`` over blocks longer than the residual correlation (batch
    means), scaled by ``K/(K-1) · n/(n-rank)``; with too few blocks, the classical
    ``s² (AᵀA)⁺`` times the long-run variance factor ``1 + 2 Σ ρ_l (1 - l/(L+1))``. Both
    reduce to ``s² (AᵀA)⁻¹`` for white residuals.

    References
    ----------
    .. [1] W. K. Newey, K. D. West, "A simple, positive semi-definite, heteroskedasticity and
       autocorrelation consistent covariance matrix", Econometrica 55(3), 1987.
    .. [2] C.-H. Menq, J.-H. Borm, "Estimation and observability measure of parameter errors
       in a robot kinematic model", 1991 (observability, (2.20)–(2.23)).
    .. [3] Å. Björck, Numerical Methods for Least Squares Problems, SIAM, 1996, §2.9
       (iterative refinement of least-squares solutions).
    """

    threshold: float = 1.0
    chunk_size: int = 20000
    weighting: str = "noise"
    robust_covariance: bool = True
    solver: str = "auto"

    def __post_init__(self) -> None:
        check_common_options(self.threshold, self.chunk_size, self.weighting)
        if self.solver not in ("auto", "qr", "gram"):
            raise ValueError("solver must be 'auto', 'qr' or 'gram'")

    # -- helpers -------------------------------------------------------------------------
    def _weights(self, y: np.ndarray) -> np.ndarray:
        r = y.shape[1]
        if self.weighting == "none":
            return np.ones(r)
        sig = channel_noise(y)
        scale = np.sqrt(np.mean(y**2, axis=0))
        floor = 1e-9 * np.maximum(scale, 1.0)
        return np.maximum(sig, floor)

    def _chunks(self, problem: Problem, y: np.ndarray):
        """``(Φ, y)`` chunk after chunk; ``y`` is computed once for the whole segment."""
        pos = 0
        for chunk in problem.chunks(self.chunk_size):
            yield problem.model.regressor_rows(problem.kinematics, chunk), \
                y[pos : pos + chunk.size]
            pos += chunk.size

    def _rows(self, problem: Problem, y: np.ndarray, sigma: np.ndarray):
        p = problem.model.n_parameters
        for phi, yc in self._chunks(problem, y):
            yield (phi / sigma[None, :, None]).reshape(-1, p), (yc / sigma[None, :]).reshape(-1)

    def _accumulate_qr(self, problem: Problem, y: np.ndarray, sigma: np.ndarray) -> _Normal:
        p = problem.model.n_parameters
        raug = np.zeros((0, p + 1))
        for a, b in self._rows(problem, y, sigma):
            raug = np.linalg.qr(np.vstack([raug, np.column_stack([a, b])]), mode="r")
        if raug.shape[0] < p + 1:
            raug = np.vstack([raug, np.zeros((p + 1 - raug.shape[0], p + 1))])
        r, qty = raug[:p, :p], raug[:p, p]
        return _Normal(r.T @ r, r.T @ qty, r, qty, float(raug[p, p] ** 2))

    def _accumulate_gram(self, problem: Problem, y: np.ndarray, sigma: np.ndarray) -> _Normal:
        p = problem.model.n_parameters
        gram, rhs, bb = np.zeros((p, p)), np.zeros(p), 0.0
        for a, b in self._rows(problem, y, sigma):
            gram += a.T @ a
            rhs += a.T @ b
            bb += float(b @ b)
        gram = 0.5 * (gram + gram.T)
        d = np.sqrt(np.diag(gram))
        d[d == 0] = 1.0
        w, v = np.linalg.eigh(gram / d[:, None] / d[None, :])
        factor = (np.sqrt(np.maximum(w, 0.0))[:, None] * v.T) * d[None, :]
        return _Normal(gram, rhs, factor, None, bb)

    def _scales(self, problem: Problem, normal: _Normal) -> np.ndarray:
        model = problem.model
        gram, rhs = normal.gram, normal.rhs
        d = np.sqrt(np.diag(gram))
        d[d == 0] = 1.0
        z = np.linalg.lstsq(gram / d[:, None] / d[None, :], rhs / d, rcond=1e-10)[0]
        th0 = z / d
        forces = [problem.recording.sensor(n).force[problem.index] for n in model.sensors]
        f_mean = float(np.linalg.norm(np.mean(sum(forces), axis=0)))
        g = float(np.linalg.norm(problem.recording.gravity)) or GRAVITY_NORM
        mass = max(abs(th0[0]), f_mean / g, 0.05)
        length = 0.1
        if model.kind != "single":
            length = max(length, float(np.max(np.linalg.norm(model.grasp.positions, axis=1))))
        if abs(th0[0]) > 1e-3:
            length = max(length, min(float(np.linalg.norm(th0[1:4] / th0[0])), 5.0))
        return physical_scales(model.parameter_names, mass, length, g)

    @staticmethod
    def _pinv_apply(ident: Identifiability, vec: np.ndarray) -> np.ndarray:
        """``(AᵀA)⁺ vec`` restricted to the observable subspace, in physical coordinates."""
        k = ident.rank
        v = ident.right_vectors[:, :k]
        s = ident.scales
        return s * (v @ ((v.T @ (s * vec)) / ident.singular_values[:k] ** 2))

    def _solve(self, normal: _Normal, ident: Identifiability) -> np.ndarray:
        if normal.qty is not None:
            rs = normal.factor * ident.scales[None, :]
            u, sv, vt = np.linalg.svd(rs)
            k = ident.rank
            return ident.scales * (vt[:k].T @ ((u[:, :k].T @ normal.qty) / sv[:k]))
        return self._pinv_apply(ident, normal.rhs)

    def _against_net(self, problem: Problem, theta: np.ndarray, cov: np.ndarray,
                     details: dict) -> list[str]:
        """Compare a stacked estimate with the net model's on the same samples.

        Notes
        -----
        Both models are consistent when there is no varying internal wrench; the net model is
        consistent in any case. A difference of the ten inertial parameters larger than four
        combined standard errors, ``|θ_s − θ_n| / √(σ_s² + σ_n²)``, is a bias of the stacked
        model (2.11), even when the internal wrench is too small to see sample by sample.
        """
        net_model = build_model(problem.recording, "net", offsets=problem.model.offsets,
                                grasp=problem.model.grasp)
        net = self.fit(replace(problem, model=net_model))
        diff = np.abs(theta[:10] - net.theta[:10])
        spread = np.sqrt(np.diag(cov)[:10] + np.diag(net.covariance)[:10])
        with np.errstate(invalid="ignore", divide="ignore"):
            z = diff / spread
        z = np.where(np.isfinite(z), z, 0.0)
        worst = int(np.argmax(z))
        details["stacked_vs_net_max_z"] = float(z[worst])
        if z[worst] > 4.0:
            name = problem.model.parameter_names[worst]
            return [
                f"the stacked and net estimates of {name} differ by {z[worst]:.1f} standard "
                "errors: an internal (squeezing) wrench biases the stacked model (2.11); use "
                "--model net"
            ]
        return []

    # -- the fit -------------------------------------------------------------------------
    def fit(self, problem: Problem) -> Estimate:
        """Estimate the parameters of ``problem``.

        Raises
        ------
        EstimationError
            With fewer measurements than parameters.
        """
        model = problem.model
        n, p, nout = problem.n_samples, model.n_parameters, model.n_outputs
        if n * nout < p or n < 2:
            raise EstimationError(
                f"{problem.recording.source}: {n} sample(s) give {n * nout} equations for "
                f"{p} parameters; expected at least {int(np.ceil(p / nout))} samples"
            )
        y_all = model.measurements(problem.recording, problem.index)
        sigma = self._weights(y_all)
        dof = max(n * nout - p, 1)
        normal = (self._accumulate_qr if self.solver == "qr" else self._accumulate_gram)(
            problem, y_all, sigma)
        scales = self._scales(problem, normal)

        def judge(nrm: _Normal, noise: float) -> Identifiability:
            return analyze(nrm.factor, scales, model.parameter_names, noise=noise,
                           threshold=self.threshold)

        if normal.qty is not None:
            rss0 = normal.rss
        else:
            th_tmp = self._pinv_apply(judge(normal, 1.0), normal.rhs)
            rss0 = max(normal.rss - 2 * th_tmp @ normal.rhs + th_tmp @ normal.gram @ th_tmp,
                       0.0)
        s_iid = float(np.sqrt(rss0 / dof)) or 1e-300
        ident = judge(normal, s_iid)
        k = ident.rank
        sv = ident.singular_values
        if (self.solver == "auto" and k and sv[0] / sv[k - 1] > 1e5):
            normal = self._accumulate_qr(problem, y_all, sigma)
            ident = judge(normal, s_iid)
            k = ident.rank
            sv = ident.singular_values
        theta = self._solve(normal, ident)

        # residual pass: per-channel RMS, correlation length, block scores, refinement
        resid = np.empty((n, nout), dtype=np.float32)
        micro = []
        vk = ident.right_vectors[:, :k]
        atr = np.zeros(p)
        pos = 0
        for phi, y in self._chunks(problem, y_all):
            ew = (y - phi @ theta) / sigma[None, :]
            resid[pos : pos + y.shape[0]] = ew
            a = phi / sigma[None, :, None]
            g = np.matmul(ew[:, None, :], a)[:, 0, :]  # per-sample scores Aₖᵀ eₖ
            atr += g.sum(axis=0)
            g = (g * scales[None, :]) @ vk  # in observable scaled coordinates
            nb = int(np.ceil(g.shape[0] / _MICRO))
            pad = nb * _MICRO - g.shape[0]
            if pad:
                g = np.vstack([g, np.zeros((pad, k))])
            micro.append(g.reshape(nb, _MICRO, k).sum(axis=1))
            pos += y.shape[0]
        details: dict = {"weighting": self.weighting, "rank": k, "threshold": self.threshold,
                         "solver": "qr" if normal.qty is not None else "gram"}
        if normal.qty is None:
            delta = self._pinv_apply(ident, atr)
            theta = theta + delta
            details["refinement_step"] = float(np.max(np.abs(delta / scales)))
        resid64 = resid.astype(float)
        residual_rms = np.sqrt(np.mean(resid64**2, axis=0)) * sigma
        rank_dof = max(n * nout - k, 1)
        s2 = float(np.sum(resid64**2)) / rank_dof
        lag, rho = residual_correlation_length(resid64)
        details["residual_correlation_lag"] = lag
        inv_s = 1.0 / sv[:k]
        scores = np.vstack(micro) if micro else np.zeros((0, k))
        block = max(1, int(np.ceil(2 * lag / _MICRO)))  # in micro blocks
        n_blocks = scores.shape[0] // block
        if self.robust_covariance and n_blocks >= max(30, 5 * k) and lag > 1:
            gb = scores[: n_blocks * block].reshape(n_blocks, block, k).sum(axis=1)
            if scores.shape[0] > n_blocks * block:
                gb = np.vstack([gb, scores[n_blocks * block :].sum(axis=0, keepdims=True)])
            meat = gb.T @ gb * (gb.shape[0] / max(gb.shape[0] - 1, 1)) * (n * nout / rank_dof)
            # (AᵀA)⁺ = V Σ⁻² Vᵀ in scaled coordinates; the scores are already in V coordinates
            cz_k = (inv_s[:, None] ** 2) * meat * (inv_s[None, :] ** 2)
            details.update(covariance="batch-means sandwich", blocks=int(gb.shape[0]),
                           block_samples=int(block * _MICRO))
        else:
            factor = 1.0
            if self.robust_covariance and lag > 1:
                ll = np.arange(1, rho.size)
                factor = max(1.0, 1.0 + 2.0 * float(np.sum(rho[1:] * (1 - ll / (ll[-1] + 1)))))
            cz_k = s2 * factor * np.diag(inv_s**2)
            details.update(covariance="classical", variance_inflation=factor)
        cz_k = 0.5 * (cz_k + cz_k.T)
        # Re-judge observability with the measured (possibly inflated) noise.
        eff_noise = float(np.sqrt(np.max(np.diag(cz_k) * sv[:k] ** 2))) if k else s_iid
        details["effective_noise"] = eff_noise
        if eff_noise > s_iid * 1.0001:
            ident2 = judge(normal, eff_noise)
            if ident2.rank < k:
                keep = ident2.rank
                cz_k = cz_k[:keep, :keep]
                ident, k = ident2, keep
                theta = self._solve(normal, ident)
                if normal.qty is None:
                    theta = theta + self._pinv_apply(ident, atr)
        vk = ident.right_vectors[:, :k]
        cov_z = vk @ cz_k @ vk.T
        full_cov = scales[:, None] * cov_z * scales[None, :]
        obs = ident.observable
        th_full = theta.copy()
        theta = np.where(obs, theta, np.nan)
        cov = full_cov.copy()
        cov[~obs, :] = np.nan
        cov[:, ~obs] = np.nan
        combos = evaluate_combinations(ident.combinations, model.parameter_names, th_full,
                                       full_cov)
        sv_all = ident.singular_values
        details["condition_number"] = float(sv_all[0] / sv_all[k - 1]) if k else float("inf")
        warnings = list(problem.warnings)
        if problem.kinematics.derived:
            details["accelerations"] = "derived from the twist (Savitzky-Golay)"
        if model.kind == "stacked":
            warnings.extend(_internal_wrench_check(problem, details))
            warnings.extend(self._against_net(problem, theta, cov, details))
        t = problem.t
        return Estimate(
            method="batch",
            model=model,
            theta=theta,
            covariance=cov,
            observable=obs,
            combinations=tuple(combos),
            n_samples=n,
            t_span=(float(t[0]), float(t[-1])),
            residual_rms=residual_rms,
            noise_std=sigma if self.weighting == "noise" else channel_noise(y_all),
            singular_values=sv_all,
            warnings=tuple(warnings),
            details=details,
        )


def _internal_wrench_check(problem: Problem, details: dict) -> list[str]:
    """Warn when the stacked model's assumption of no internal wrench fails (2.11)."""
    hint = problem.model.internal_wrench(problem.recording, problem.index)
    varying = hint - hint.mean(axis=0)
    noise = channel_noise(hint)
    rms = np.sqrt(np.mean(varying**2, axis=0))
    excess = np.sqrt(np.maximum(rms**2 - noise**2, 0.0))
    details["internal_wrench_rms"] = float(np.sqrt(np.mean(excess**2)))
    details["internal_wrench_noise"] = float(np.sqrt(np.mean(noise**2)))
    if np.any(excess > 2.0 * np.maximum(noise, 1e-12)) and np.max(excess) > 1e-9:
        worst = float(np.max(excess))
        return [
            "internal (squeezing) wrench between the sensors varies by up to "
            f"{worst:.3g} (N or N·m RMS) above the noise; the stacked model (2.11) assumes "
            "none and is biased: use --model net"
        ]
    return []
