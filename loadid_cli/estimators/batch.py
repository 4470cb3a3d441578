"""Batch (offline) weighted least squares with honest standard errors."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import OptionError
from ..identifiability import (
    DEFAULT_THRESHOLD,
    Identifiability,
    evaluate_combinations,
    judge_directions,
    judge_parameters,
)
from ..models import build_model
from .base import BatchDetails, Estimate, Problem, check_common_options
from .core import (
    MAX_REWEIGHTS,
    NormalEquations,
    accumulate_gram,
    accumulate_qr,
    channel_noise,
    check_enough_data,
    internal_wrench_check,
    load_scales,
    misfit_warning,
    newey_west_meat,
    noise_weights,
    observable_information,
    observable_pinv_apply,
    parameter_scales,
    residual_correlation_length,
    residual_weights,
    rough_solution,
    solve_observable,
)

__all__ = ["BatchLeastSquares", "QR_FALLBACK_CONDITION", "MIN_SANDWICH_BLOCKS",
           "SANDWICH_BLOCKS_PER_DIRECTION", "STACKED_NET_Z"]

_MICRO = 8  # samples per stored score block (memory: n/8 × p floats)

#: ``solver='auto'`` re-solves by QR when the observable part of the scaled regressor has a
#: larger condition number κ: the Gram path's error after one refinement step is of order
#: ``(κ² ε)²``, below 1e-12 up to κ = 1e5 and growing fast beyond (Björck 1996, §2.9).
QR_FALLBACK_CONDITION = 1e5
#: The batch-means sandwich estimates a k×k "meat" from the block scores: it needs at least
#: this many blocks for a stable estimate at all ...
MIN_SANDWICH_BLOCKS = 30
#: ... and this many per observable direction (a k×k covariance from K samples has relative
#: error of order √(k/K)); with fewer, the classical covariance with the long-run variance
#: factor is used.
SANDWICH_BLOCKS_PER_DIRECTION = 5
#: Bandwidth of the Newey–West sandwich in units of the residuals' correlation length (the
#: first lag at which their autocorrelation falls below 0.05): the Bartlett kernel's weights
#: fall linearly, so it must reach well past the correlation for the long-run variance to be
#: counted (Monte-Carlo in tests/estimators/test_honest.py).
_NW_BANDWIDTH = 3.0
#: Observability is re-judged with the inflated noise only when the inflation exceeds
#: rounding (1e-4 relative): a factor of 1.00001 cannot move a direction across the threshold
#: in any meaningful way and would only cost an SVD.
_REJUDGE_TOLERANCE = 1e-4
#: The stacked and net estimates of an inertial parameter disagree when they differ by more
#: than this many combined standard errors (a 4σ event has probability 6e-5 under the
#: hypothesis of no internal wrench, even over ten parameters).
STACKED_NET_Z = 4.0


@dataclass(frozen=True)
class _Scales:
    """Column scales of the solve, and the scales the marginal errors are judged against."""

    solve: np.ndarray
    judge: np.ndarray


@dataclass(frozen=True)
class _Solution:
    """The normal equations, the judgement of their directions and the solution."""

    normal: NormalEquations
    ident: Identifiability
    theta: np.ndarray
    noise: float  # whitened residual level of the white-noise assumption


@dataclass(frozen=True)
class _Residuals:
    """The residual pass: whitened residuals, block scores, and ``Aᵀe`` for the refinement."""

    whitened: np.ndarray  # (n, r), float64
    scores: np.ndarray  # (n / _MICRO, k) score sums in observable scaled coordinates
    atr: np.ndarray  # (p,)


@dataclass(frozen=True)
class _Covariance:
    """Covariance in the observable scaled coordinates, and how it was computed."""

    cov_z: np.ndarray  # (k, k)
    kind: str
    variance_inflation: float | None = None
    blocks: int | None = None
    block_samples: int | None = None


@dataclass(frozen=True)
class BatchLeastSquares:
    """Weighted least squares over a whole segment, accumulated in chunks.

    Parameters
    ----------
    threshold : float
        Largest marginal standard error, as a fraction of a parameter's scale, of a
        parameter reported as a number (see :mod:`loadid_cli.identifiability`; default
        :data:`~loadid_cli.identifiability.DEFAULT_THRESHOLD`).
    chunk_size : int
        Samples per chunk; memory does not grow with the log beyond the residuals.
    weighting : {'noise', 'none'}
        ``noise`` divides every measured channel by its noise deviation (estimated from
        third differences, then from the fit's residuals when those disagree, see
        :func:`~.core.residual_weights`), so that a noisy F_z does not drown an accurate
        torque; ``none`` gives ordinary least squares.
    robust_covariance : bool
        Correct the covariance for residuals correlated in time (a sandwich of the scores).
    solver : {'auto', 'qr', 'gram'}
        ``qr`` accumulates a tall-skinny QR, ``gram`` the equilibrated Gram matrix with one
        step of iterative refinement; ``auto`` uses the Gram path and falls back to QR when
        the observable part of the scaled regressor has a condition number above
        :data:`QR_FALLBACK_CONDITION`.

    Notes
    -----
    Rows are whitened, ``A = W Φ``. The columns are scaled by the physical parameter
    scales ``S`` before the decomposition ``A S = U Σ Vᵀ``; the directions that the data
    leave undetermined are dropped (minimum-norm solution on the kept subspace), and each
    parameter is judged by its marginal standard error
    (:func:`~loadid_cli.identifiability.judge_directions`).

    The ``qr`` path stacks ``[R | Qᵀb]`` with each new chunk and re-triangularises, so the
    normal equations are never formed. The ``gram`` path forms ``AᵀA`` (10× faster here
    for long logs), takes its SVD in equilibrated columns, and refines the solution once
    with the exact residuals of the second pass, ``δ = (AᵀA)⁺ Aᵀ(b − Aθ)``; the error
    after one step is of order ``(κ² ε)²`` relative, below 1e-12 for κ ≤ 1e5 [3].

    The covariance is the sandwich ``(AᵀA)⁺ (Σ_b g_b g_bᵀ) (AᵀA)⁺`` with the score sums
    ``g_b = Σ_{k∈b} A_kᵀ e_k`` over blocks longer than the residual correlation (batch
    means), scaled by ``K/(K-1) · n/(n-rank)``; with too few blocks, the Newey–West
    estimate of the scores' long-run covariance [1] (8-sample score sums, Bartlett kernel).
    For white residuals (correlation length 1) it is the classical ``s² (AᵀA)⁻¹``.

    References
    ----------
    .. [1] W. K. Newey, K. D. West, "A simple, positive semi-definite, heteroskedasticity and
       autocorrelation consistent covariance matrix", Econometrica 55(3), 1987.
    .. [2] C.-H. Menq, J.-H. Borm, "Estimation and observability measure of parameter errors
       in a robot kinematic model", 1991 (observability, (2.20)–(2.23)).
    .. [3] Å. Björck, Numerical Methods for Least Squares Problems, SIAM, 1996, §2.9
       (iterative refinement of least-squares solutions).
    """

    threshold: float = DEFAULT_THRESHOLD
    chunk_size: int = 20000
    weighting: str = "noise"
    robust_covariance: bool = True
    solver: str = "auto"

    def __post_init__(self) -> None:
        check_common_options(self.threshold, self.chunk_size, self.weighting)
        if self.solver not in ("auto", "qr", "gram"):
            raise OptionError("solver must be 'auto', 'qr' or 'gram'")

    # -- passes over the data ----------------------------------------------------------------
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

    def _accumulate(self, problem: Problem, y: np.ndarray, sigma: np.ndarray, solver: str
                    ) -> NormalEquations:
        acc = accumulate_qr if solver == "qr" else accumulate_gram
        return acc(self._rows(problem, y, sigma), problem.model.n_parameters)

    def _judge(self, problem: Problem, normal: NormalEquations, scales: _Scales,
               noise: float) -> Identifiability:
        return judge_directions(normal.factor, scales.solve, problem.model.parameter_names,
                                noise=noise, threshold=self.threshold,
                                parameter_scales=scales.judge)

    # -- the steps of the fit ------------------------------------------------------------------
    def _solve(self, problem: Problem, y: np.ndarray, sigma: np.ndarray,
               normal: NormalEquations, scales: _Scales, rough: np.ndarray) -> _Solution:
        """Judge the directions against the white-noise residual level and solve.

        The residual level needs a solution: the Gram path takes the residual of the rough
        solution (every direction above round-off, :func:`~.core.rough_solution`); the QR
        path has its residual sum of squares from the factorisation. With
        ``solver='auto'`` an ill-conditioned kept part is re-solved by QR.
        """
        model = problem.model
        dof = max(problem.n_samples * model.n_outputs - model.n_parameters, 1)
        if normal.qty is not None:
            rss0 = normal.rss
        else:
            th_tmp = rough
            rss0 = max(normal.rss - 2 * th_tmp @ normal.rhs + th_tmp @ normal.gram @ th_tmp,
                       0.0)
        s_iid = float(np.sqrt(rss0 / dof)) or 1e-300
        ident = self._judge(problem, normal, scales, s_iid)
        k, sv = ident.rank, ident.singular_values
        if self.solver == "auto" and k and sv[0] / sv[k - 1] > QR_FALLBACK_CONDITION:
            normal = self._accumulate(problem, y, sigma, "qr")
            ident = self._judge(problem, normal, scales, s_iid)
        return _Solution(normal, ident, solve_observable(normal, ident), s_iid)

    def _residual_pass(self, problem: Problem, y_all: np.ndarray, sigma: np.ndarray,
                       sol: _Solution) -> _Residuals:
        """Whitened residuals, per-sample scores summed over micro blocks, and ``Aᵀe``."""
        model = problem.model
        n, p, nout = problem.n_samples, model.n_parameters, model.n_outputs
        ident, theta = sol.ident, sol.theta
        k = ident.rank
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
            g = (g * ident.scales[None, :]) @ vk  # in observable scaled coordinates
            nb = int(np.ceil(g.shape[0] / _MICRO))
            pad = nb * _MICRO - g.shape[0]
            if pad:
                g = np.vstack([g, np.zeros((pad, k))])
            micro.append(g.reshape(nb, _MICRO, k).sum(axis=1))
            pos += y.shape[0]
        scores = np.vstack(micro) if micro else np.zeros((0, k))
        return _Residuals(resid.astype(float), scores, atr)

    def _covariance(self, problem: Problem, ident: Identifiability, res: _Residuals,
                    lag: int, rho: np.ndarray) -> _Covariance:
        """The covariance in kept scaled coordinates.

        White residuals (correlation length 1): the classical ``s² Σ⁻²``. Correlated ones:
        the batch-means sandwich when there are enough blocks (:data:`MIN_SANDWICH_BLOCKS`,
        :data:`SANDWICH_BLOCKS_PER_DIRECTION`), else the Newey–West sandwich of the
        micro-block scores (:func:`~.core.newey_west_meat`).
        """
        n, nout = problem.n_samples, problem.model.n_outputs
        k = ident.rank
        rank_dof = max(n * nout - k, 1)
        inv_s = 1.0 / ident.singular_values[:k]
        scores = res.scores
        block = max(1, int(np.ceil(2 * lag / _MICRO)))  # in micro blocks
        n_blocks = scores.shape[0] // block
        enough = n_blocks >= max(MIN_SANDWICH_BLOCKS, SANDWICH_BLOCKS_PER_DIRECTION * k)
        if self.robust_covariance and enough and lag > 1:
            gb = scores[: n_blocks * block].reshape(n_blocks, block, k).sum(axis=1)
            if scores.shape[0] > n_blocks * block:
                gb = np.vstack([gb, scores[n_blocks * block :].sum(axis=0, keepdims=True)])
            meat = gb.T @ gb * (gb.shape[0] / max(gb.shape[0] - 1, 1)) * (n * nout / rank_dof)
            # (AᵀA)⁺ = V Σ⁻² Vᵀ in scaled coordinates; the scores are already in V coordinates
            cz_k = (inv_s[:, None] ** 2) * meat * (inv_s[None, :] ** 2)
            return _Covariance(0.5 * (cz_k + cz_k.T), "batch-means sandwich",
                               blocks=int(gb.shape[0]), block_samples=int(block * _MICRO))
        s2 = float(np.sum(res.whitened**2)) / rank_dof
        if self.robust_covariance and lag > 1 and scores.shape[0] > 1:
            # too few blocks for batch means: the Newey–West sandwich of the micro-block
            # scores, bandwidth _NW_BANDWIDTH times the residuals' correlation length
            band = max(1, int(np.ceil(_NW_BANDWIDTH * lag / _MICRO)))
            nb = scores.shape[0]
            # the Bartlett estimate is biased low by about L/B in short logs
            meat = newey_west_meat(scores, band) * (n * nout / rank_dof) * (
                nb / max(nb - band, 1))
            cz_k = (inv_s[:, None] ** 2) * meat * (inv_s[None, :] ** 2)
            # its variance inflation against the classical covariance, for the details
            factor = float(np.mean(np.diag(cz_k) / (s2 * inv_s**2))) if k else 1.0
            return _Covariance(0.5 * (cz_k + cz_k.T), "Newey-West sandwich",
                               variance_inflation=factor, block_samples=int(band * _MICRO))
        cz_k = s2 * np.diag(inv_s**2)
        return _Covariance(0.5 * (cz_k + cz_k.T), "classical", variance_inflation=1.0)

    def _rejudge(self, problem: Problem, sol: _Solution, cov: _Covariance, atr: np.ndarray,
                 scales: _Scales) -> tuple[_Solution, _Covariance, float]:
        """Re-judge observability with the measured (possibly inflated) noise.

        A direction that the white-noise level called observable may be lost in the
        inflated noise; it is then dropped, and the solution and covariance restricted.
        """
        ident = sol.ident
        k, sv = ident.rank, ident.singular_values
        eff_noise = (float(np.sqrt(np.max(np.diag(cov.cov_z) * sv[:k] ** 2))) if k
                     else sol.noise)
        if eff_noise > sol.noise * (1.0 + _REJUDGE_TOLERANCE):
            ident2 = self._judge(problem, sol.normal, scales, eff_noise)
            if ident2.rank < k:
                keep = ident2.rank
                theta = solve_observable(sol.normal, ident2)
                if sol.normal.qty is None:
                    theta = theta + observable_pinv_apply(ident2, atr)
                sol = replace(sol, ident=ident2, theta=theta)
                cov = replace(cov, cov_z=cov.cov_z[:keep, :keep])
        return sol, cov, eff_noise

    # -- the fit -------------------------------------------------------------------------
    def fit(self, problem: Problem) -> Estimate:
        """Estimate the parameters of ``problem``.

        The steps: noise weights, the weighted fit (:meth:`_fit_weighted`), the weights again
        from the fit's own residuals when the first ones were wrong
        (:func:`~.core.residual_weights`), and the misfit check
        (:func:`~.core.misfit_warning`).

        Raises
        ------
        EstimationError
            With fewer measurements than parameters.
        """
        check_enough_data(problem)
        model = problem.model
        y_all = model.measurements(problem.recording, problem.index)
        data_noise = noise_weights(y_all, "noise")
        sigma = data_noise if self.weighting == "noise" else noise_weights(y_all, "none")
        est = self._fit_weighted(problem, y_all, sigma)
        passes = 0
        while self.weighting == "noise" and passes < MAX_REWEIGHTS:
            new = residual_weights(est.residual_rms, sigma, y_all,
                                   problem.n_samples * model.n_outputs, est.details.rank)
            if new is None:
                break
            sigma = new
            est = self._fit_weighted(problem, y_all, sigma)
            passes += 1
        if passes:
            est = replace(est, details=replace(est.details, weighting="noise, from residuals",
                                               reweighted=passes))
        misfit = misfit_warning(est.residual_rms, data_noise, model.output_names)
        if misfit:
            est = replace(est, warnings=(*est.warnings, misfit))
        if model.kind == "stacked":
            est = self._stacked_checks(problem, est)
        return est

    def _fit_weighted(self, problem: Problem, y_all: np.ndarray, sigma: np.ndarray
                      ) -> Estimate:
        """The weighted fit: accumulation of the whitened normal equations, physical scales,
        judgement and solve (:meth:`_solve`), the residual pass with one step of iterative
        refinement, the covariance (:meth:`_covariance`), and the re-judgement against the
        inflated noise (:meth:`_rejudge`)."""
        model = problem.model
        normal = self._accumulate(problem, y_all, sigma, self.solver)
        rough = rough_solution(normal)
        both = _Scales(load_scales(problem, rough), parameter_scales(problem, rough))
        scales = both.solve
        sol = self._solve(problem, y_all, sigma, normal, both, rough)
        res = self._residual_pass(problem, y_all, sigma, sol)
        refinement = None
        if sol.normal.qty is None:
            delta = observable_pinv_apply(sol.ident, res.atr)
            sol = replace(sol, theta=sol.theta + delta)
            refinement = float(np.max(np.abs(delta / scales)))
        lag, rho = residual_correlation_length(res.whitened)
        cov = self._covariance(problem, sol.ident, res, lag, rho)
        sol, cov, eff_noise = self._rejudge(problem, sol, cov, res.atr, both)
        # the parameters and combinations are judged on the covariance actually reported
        ident = judge_parameters(sol.ident, cov.cov_z, model.parameter_names)
        k = ident.rank
        vk = ident.right_vectors[:, :k]
        full_cov = scales[:, None] * (vk @ cov.cov_z @ vk.T) * scales[None, :]
        sv_all = ident.singular_values
        details = BatchDetails(
            weighting=self.weighting, rank=k, threshold=self.threshold,
            solver=sol.normal.solver, refinement_step=refinement,
            residual_correlation_lag=lag, covariance=cov.kind,
            variance_inflation=cov.variance_inflation, blocks=cov.blocks,
            block_samples=cov.block_samples, effective_noise=eff_noise,
            condition_number=float(sv_all[0] / sv_all[k - 1]) if k else float("inf"),
            accelerations=("derived from the twist (Savitzky-Golay)"
                           if problem.kinematics.derived else None),
        )
        est = _masked_estimate(problem, sol.theta, full_cov, ident, details,
                               residual_rms=np.sqrt(np.mean(res.whitened**2, axis=0)) * sigma,
                               noise_std=(sigma if self.weighting == "noise"
                                          else channel_noise(y_all)))
        return replace(est, information=observable_information(scales, vk, cov.cov_z))

    def _stacked_checks(self, problem: Problem, est: Estimate) -> Estimate:
        """The internal-wrench check and the comparison with the net model (2.11)."""
        iw = internal_wrench_check(problem)
        warnings = list(est.warnings) + list(iw.warnings)
        z, against = self._against_net(problem, est)
        details = replace(est.details, internal_wrench_rms=iw.rms,
                          internal_wrench_noise=iw.noise, stacked_vs_net_max_z=z)
        return replace(est, warnings=tuple(warnings + against), details=details)

    def _against_net(self, problem: Problem, est: Estimate) -> tuple[float, list[str]]:
        """Compare a stacked estimate with the net model's on the same samples.

        Notes
        -----
        Both models are consistent when there is no varying internal wrench; the net model is
        consistent in any case. A difference of the ten inertial parameters larger than
        :data:`STACKED_NET_Z` combined standard errors,
        ``|θ_s − θ_n| / √(σ_s² + σ_n²)``, is a bias of the stacked model (2.11), even when
        the internal wrench is too small to see sample by sample.

        The net model's information cannot be had from the stacked model's accumulated
        information: its rows are the sum of the sensors' rows moved to the reference
        frame sample by sample, and its measurements are whitened by the net wrench's own
        noise. So the net model is fitted on its own; it is a net fit, so it runs no
        further comparison.
        """
        net_model = build_model(problem.recording, "net", offsets=problem.model.offsets,
                                grasp=problem.model.grasp)
        net = self.fit(replace(problem, model=net_model))
        theta, cov = est.theta, est.covariance
        diff = np.abs(theta[:10] - net.theta[:10])
        spread = np.sqrt(np.diag(cov)[:10] + np.diag(net.covariance)[:10])
        with np.errstate(invalid="ignore", divide="ignore"):
            z = diff / spread
        z = np.where(np.isfinite(z), z, 0.0)
        worst = int(np.argmax(z))
        if z[worst] > STACKED_NET_Z:
            name = problem.model.parameter_names[worst]
            return float(z[worst]), [
                f"the stacked and net estimates of {name} differ by {z[worst]:.1f} standard "
                "errors: an internal (squeezing) wrench biases the stacked model (2.11); use "
                "--model net"
            ]
        return float(z[worst]), []


def _masked_estimate(problem: Problem, th_full: np.ndarray, full_cov: np.ndarray,
                     ident: Identifiability, details: BatchDetails, *, residual_rms: np.ndarray,
                     noise_std: np.ndarray) -> Estimate:
    """The :class:`Estimate`: NaN for the unobservable parameters, combinations evaluated."""
    model = problem.model
    obs = ident.observable
    theta = np.where(obs, th_full, np.nan)
    cov = full_cov.copy()
    cov[~obs, :] = np.nan
    cov[:, ~obs] = np.nan
    combos = evaluate_combinations(ident.combinations, model.parameter_names, th_full,
                                   full_cov)
    t = problem.t
    return Estimate(
        method="batch",
        model=model,
        theta=theta,
        covariance=cov,
        observable=obs,
        combinations=tuple(combos),
        n_samples=problem.n_samples,
        t_span=(float(t[0]), float(t[-1])),
        residual_rms=residual_rms,
        noise_std=noise_std,
        singular_values=ident.singular_values,
        warnings=tuple(problem.warnings),
        details=details,
        theta_free=th_full.copy(),
    )
