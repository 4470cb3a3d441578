"""The gradient estimator, the alternative to RLS that the report names (2.1.3), as a baseline."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .._parallel import background
from ..errors import OptionError
from ..identifiability import DEFAULT_THRESHOLD
from .base import Estimate, GradientDetails, Problem, check_common_options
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
)
from .recursive import Replay, Trajectory

__all__ = ["GradientEstimator", "CONVERGENCE_RATIO"]

#: the replay has not converged when its final residual exceeds the least-squares residual of
#: the same samples by this factor (RMS): a converged estimate is within the noise of the best
#: fit, a few per cent above it
CONVERGENCE_RATIO = 1.1


@dataclass(frozen=True, kw_only=True)
class GradientEstimator:
    """Normalised gradient descent on the instantaneous squared residual.

    Parameters
    ----------
    gain : float
        Step ``0 < μ < 2`` of the normalised update (default 0.5).
    theta0 : dict or array, optional
        Initial estimate (zeros by default).
    every : float
        Seconds between trajectory rows (default 0.01).
    weighting : {'noise', 'none'}
        Whitening of the channels, as for :class:`~.recursive.RecursiveLeastSquares`.
    threshold : float
        Identifiability threshold of the final estimate (as for the batch estimator).
    chunk_size : int

    Notes
    -----
    With whitened rows ``Φ_k``, measurements ``y_k`` and the physical scales
    ``Γ = diag(s²)`` as the metric of the parameter space::

        θ_k = θ_{k−1} + μ Γ Φ_kᵀ (y_k − Φ_k θ_{k−1}) / (1 + tr(Φ_k Γ Φ_kᵀ))

    the discrete form of ``θ̇ = −Γ Φᵀ(Φθ − y)`` [1]_. Each step costs ``O(r p)`` instead of
    RLS's ``O(p²)``, but the convergence rate of every direction is proportional to its
    excitation, so weakly excited parameters (inertia, offsets) converge much more slowly
    than with RLS. The gradient estimator has no covariance: its standard deviations are
    reported as unknown (null), while the observability of the final estimate is judged on
    the information of the whole segment.

    References
    ----------
    .. [1] J.-J. E. Slotine, W. Li, *Applied Nonlinear Control*, Prentice Hall, 1991, §8.7.
    """

    gain: float = 0.5
    theta0: dict | np.ndarray | None = None
    every: float = 0.01
    weighting: str = "noise"
    threshold: float = DEFAULT_THRESHOLD
    chunk_size: int = 20000

    method = "gradient"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gain) and 0.0 < self.gain < 2.0):
            raise OptionError("gain must satisfy 0 < μ < 2")
        if not (np.isfinite(self.every) and self.every > 0):
            raise OptionError("every must be a positive number of seconds")
        check_common_options(self.threshold, self.chunk_size, self.weighting)

    def fit(self, problem: Problem) -> Estimate:
        """The final estimate of :meth:`replay`."""
        return self.replay(problem).estimate

    def replay(self, problem: Problem) -> Replay:
        """Run the gradient estimator sample by sample over ``problem``."""
        check_enough_data(problem)
        model = problem.model
        p = model.n_parameters
        names = model.parameter_names
        dt = sample_period(problem)
        every = max(1, int(round(self.every / dt)))
        theta = theta0_vector(self.theta0, names).copy()
        y_all = model.measurements(problem.recording, index_as_slice(problem.index))
        # the options are good: the internal-wrench check depends on the log alone (a stacked
        # model's measurements are the sensors' wrenches), a worker thread computes it meanwhile
        internal = (background(internal_wrench_check, problem, y_all)
                    if model.kind == "stacked" else None)
        sigma = noise_weights(y_all, self.weighting)
        mean_force = mean_net_force(problem)  # once: the gains now and the scales at the end
        gamma = model_load_scales(model, mean_force, problem.recording.gravity) ** 2
        info = np.zeros((p, p))
        info_y = np.zeros(p)
        yy = 0.0
        rows_t, rows_th = [], []
        count = 0
        mu = self.gain
        for chunk in problem.chunks(self.chunk_size):
            phi, y = model.system(problem.recording, problem.kinematics, chunk)
            phi = phi / sigma[None, :, None]
            y = y / sigma[None, :]
            flat = phi.reshape(-1, p)
            info += flat.T @ flat
            info_y += flat.T @ y.reshape(-1)
            yy += float(y.reshape(-1) @ y.reshape(-1))
            # tr(Φ Γ Φᵀ) of every sample, once per chunk
            norm = 1.0 + np.einsum("trp,p->t", phi**2, gamma)
            tt = problem.recording.t[chunk]
            for k in range(phi.shape[0]):
                ph = phi[k]
                e = y[k] - ph @ theta
                theta = theta + (mu / norm[k]) * gamma * (ph.T @ e)
                # rows after samples 0, every, 2·every, …: on the grid of ``every``
                if count % every == 0:
                    rows_t.append(tt[k])
                    rows_th.append(theta.copy())
                count += 1
        if not rows_t or rows_t[-1] != problem.t[-1]:
            rows_t.append(float(problem.t[-1]))
            rows_th.append(theta.copy())
        th = np.array(rows_th)
        traj = Trajectory(names=names, t=np.array(rows_t, dtype=float), theta=th,
                          std=np.full_like(th, np.nan), resets=np.zeros(th.shape[0], dtype=int))
        details = GradientDetails(
            gain=mu, weighting=self.weighting,
            covariance="none (the gradient estimator has no covariance)",
            rank=0, residual_level=float("nan"),  # set by estimate_from_recursion
        )
        est = estimate_from_recursion(
            "gradient", problem, RecursionState(theta, info, np.full((p, p), np.nan)), sigma,
            details, threshold=self.threshold, chunk_size=self.chunk_size,
            internal_wrench=None if internal is None else internal.result(),
            mean_force=mean_force)
        ratio = _residual_ratio(info, info_y, yy, theta)
        if ratio > CONVERGENCE_RATIO:
            est = replace(est, warnings=(*est.warnings, (
                f"the gradient estimator did not converge: its final residual is {ratio:.3g} "
                f"times that of the least-squares fit of the same samples (converged: below "
                f"{CONVERGENCE_RATIO:g}); its values and unobservable parameters are not "
                "reliable. Use --method batch or rls, a larger --gain, or a longer log")))
        return Replay(est, traj, ())


def _residual_ratio(info: np.ndarray, info_y: np.ndarray, yy: float, theta: np.ndarray) -> float:
    """RMS residual of ``theta`` over that of the least-squares solution, whitened rows.

    With ``A = ΦᵀΦ``, ``b = Φᵀy``: ``‖y − Φθ‖² = yᵀy − 2θᵀb + θᵀAθ``, and the least-squares
    minimum is ``yᵀy − bᵀθ*`` with ``Aθ* = b`` (``lstsq``, as ``A`` may be singular).
    """
    best, *_ = np.linalg.lstsq(info, info_y, rcond=None)
    ss_best = max(yy - float(info_y @ best), 0.0)
    ss = max(yy - 2.0 * float(theta @ info_y) + float(theta @ info @ theta), 0.0)
    if not (np.isfinite(ss) and np.isfinite(ss_best)):
        return float("inf")
    if ss_best <= 1e-12 * max(yy, 1e-300):  # noise-free data: compare with the data's energy
        return 1.0 if ss <= 1e-12 * max(yy, 1e-300) else float("inf")
    return float(np.sqrt(ss / ss_best))
