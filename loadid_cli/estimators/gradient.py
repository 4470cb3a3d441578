"""The gradient estimator, the alternative to RLS that the report names (2.1.3), as a baseline."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Estimate, Problem, check_common_options
from .recursive import (
    Replay,
    Trajectory,
    _check_problem,
    _final_estimate,
    _noise_weights,
    _sample_period,
    _theta0_vector,
    prior_scales,
)

__all__ = ["GradientEstimator"]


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
        Observability threshold of the final estimate.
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
    threshold: float = 1.0
    chunk_size: int = 20000

    method = "gradient"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gain) and 0.0 < self.gain < 2.0):
            raise ValueError("gain must satisfy 0 < μ < 2")
        if not (np.isfinite(self.every) and self.every > 0):
            raise ValueError("every must be a positive number of seconds")
        check_common_options(self.threshold, self.chunk_size, self.weighting)

    def fit(self, problem: Problem) -> Estimate:
        """The final estimate of :meth:`replay`."""
        return self.replay(problem).estimate

    def replay(self, problem: Problem) -> Replay:
        """Run the gradient estimator sample by sample over ``problem``."""
        _check_problem(problem)
        model = problem.model
        p = model.n_parameters
        names = model.parameter_names
        dt = _sample_period(problem)
        every = max(1, int(round(self.every / dt)))
        sigma = _noise_weights(problem, self.weighting)
        gamma = prior_scales(problem) ** 2
        theta = _theta0_vector(self.theta0, names).copy()
        info = np.zeros((p, p))
        rows_t, rows_th = [], []
        count = 0
        mu = self.gain
        for chunk in problem.chunks(self.chunk_size):
            phi, y = model.system(problem.recording, problem.kinematics, chunk)
            phi = phi / sigma[None, :, None]
            y = y / sigma[None, :]
            flat = phi.reshape(-1, p)
            info += flat.T @ flat
            # tr(Φ Γ Φᵀ) of every sample, once per chunk
            norm = 1.0 + np.einsum("trp,p->t", phi**2, gamma)
            tt = problem.recording.t[chunk]
            for k in range(phi.shape[0]):
                ph = phi[k]
                e = y[k] - ph @ theta
                theta = theta + (mu / norm[k]) * gamma * (ph.T @ e)
                count += 1
                if count % every == 0:
                    rows_t.append(tt[k])
                    rows_th.append(theta.copy())
        if not rows_t or rows_t[-1] != problem.t[-1]:
            rows_t.append(float(problem.t[-1]))
            rows_th.append(theta.copy())
        th = np.array(rows_th)
        traj = Trajectory(names=names, t=np.array(rows_t, dtype=float), theta=th,
                          std=np.full_like(th, np.nan), resets=np.zeros(th.shape[0], dtype=int))
        details = {"gain": mu, "weighting": self.weighting,
                   "covariance": "none (the gradient estimator has no covariance)"}
        est = _final_estimate("gradient", problem, theta, info, np.full((p, p), np.nan), sigma,
                              self.threshold, self.chunk_size, details)
        return Replay(est, traj, ())
