"""Detection of a change of the payload from the residuals of recursive least squares.

The test is run on blocks of samples (the replay's blocks, 10 ms by default). For a block of
``n`` samples with whitened rows ``Ψ`` (``n r × p``) and whitened measurements ``ψ``, the
a-priori residual ``e = ψ − Ψ θ̂`` of the estimate from before the block has, if the payload
did not change, the covariance ``C = s² (I + Ψ P Ψᵀ)``: the measurement noise plus the
uncertainty ``P`` of θ̂ (``s²`` is the residual level, 1 when the noise deviations used for
the whitening are right). The statistic ``q = ‖e‖²`` is then a weighted sum of χ²(1)
variables, approximated by Satterthwaite's scaled ``g χ²(h)`` with the same mean and
variance::

    tr C = s² (n r + tr(P S)),   tr C² = s⁴ (n r + 2 tr(P S) + tr((P S)²)),   S = ΨᵀΨ
    g = tr C² / tr C,   h = (tr C)² / tr C²

A change is declared when ``q > s² g · χ²_{1−α}(h)``, with ``α`` the false-alarm probability
of one test (``false_alarm``). The approximation matches two moments; its tail is accurate
when the noise dominates, so a block is tested only once the estimate has converged,
``tr(P S) ≤ gate · n r`` (default 0.1: the estimate's uncertainty is at most a tenth of the
block's noise). Right after the start or a reset, ``P`` is large and no test is made.

The level ``s²`` absorbs a mis-estimated noise deviation or a small model error: it is the
running mean of ``q / (tr C / s²)`` during the hold-off (the first ``holdoff`` seconds and
the ``holdoff`` seconds after each reset, during which no test is made), then an
exponentially weighted mean with time constant ``level_memory`` over the blocks that passed.

False-alarm rate: one test per block, so at most ``false_alarm / block`` per second
(1e-6 per 10 ms block: one false alarm in 2.8 hours of monitoring), exact for Gaussian white
noise and an exact model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import OptionError

__all__ = ["ChiSquareDetector", "DetectorState"]

_BATCH = 256  # blocks whose thresholds are computed at once


@dataclass(frozen=True, kw_only=True)
class ChiSquareDetector:
    """The χ² test on a-priori residuals described in the module notes.

    Parameters
    ----------
    false_alarm : float
        Probability that one block test fires without a change (default 1e-6).
    holdoff : float
        Seconds without tests after the start and after each reset (default 1).
    level_memory : float
        Time constant (s) of the residual level ``s²`` (default 5).
    gate : float
        A block is tested only when ``tr(P S) ≤ gate · n r`` (default 0.1): the estimate's
        own uncertainty is then a small part of the residuals, and the approximation of the
        threshold is accurate.
    """

    false_alarm: float = 1e-6
    holdoff: float = 1.0
    level_memory: float = 5.0
    gate: float = 0.1

    def __post_init__(self) -> None:
        if not (0.0 < self.false_alarm < 0.5):
            raise OptionError("false_alarm must be a probability in (0, 0.5)")
        if not (np.isfinite(self.holdoff) and self.holdoff >= 0):
            raise OptionError("holdoff must be a non-negative number of seconds")
        if not (np.isfinite(self.level_memory) and self.level_memory > 0):
            raise OptionError("level_memory must be a positive number of seconds")
        if not (np.isfinite(self.gate) and self.gate > 0):
            raise OptionError("gate must be a positive number")

    def start(self, t0: float) -> DetectorState:
        """A fresh state whose hold-off starts at ``t0``."""
        return DetectorState(level=1.0, quiet_since=t0, n_level=0, t_last=t0)

    def thresholds(self, dof: np.ndarray, trace_ps: np.ndarray, trace_ps2: np.ndarray):
        """Satterthwaite's scale ``g`` and the χ² threshold for level 1, per block."""
        tr_c = dof + trace_ps
        tr_c2 = dof + 2.0 * trace_ps + trace_ps2
        g = tr_c2 / tr_c
        h = tr_c**2 / tr_c2
        from scipy.stats import chi2  # scipy.stats takes ~0.7 s to import: only when used

        return tr_c, g * chi2.isf(self.false_alarm, h)

    def scan(
        self,
        state: DetectorState,
        t_end: np.ndarray,
        q: np.ndarray,
        dof: np.ndarray,
        trace_ps: np.ndarray,
        trace_ps2: np.ndarray,
    ) -> tuple[int | None, float]:
        """Test consecutive blocks; stop at the first alarm.

        Parameters
        ----------
        state : DetectorState
            Updated in place up to and including the returned block.
        t_end : ndarray, shape (k,)
            End time of every block.
        q : ndarray, shape (k,)
            ``‖e‖²`` of the whitened a-priori residuals of every block.
        dof : ndarray, shape (k,)
            Number of residuals ``n r`` of every block.
        trace_ps, trace_ps2 : ndarray, shape (k,)
            ``tr(P S)`` and ``tr((P S)²)`` of every block.

        Returns
        -------
        index : int or None
            The first block that fired.
        ratio : float
            Its statistic over its threshold (NaN when none fired).
        """
        for lo in range(0, q.size, _BATCH):
            hi = min(lo + _BATCH, q.size)
            tr_c, thr = self.thresholds(dof[lo:hi], trace_ps[lo:hi], trace_ps2[lo:hi])
            converged = trace_ps[lo:hi] <= self.gate * dof[lo:hi]
            norm = q[lo:hi] / tr_c
            for j in range(hi - lo):
                i = lo + j
                t = float(t_end[i])
                monitoring = (t - state.quiet_since >= self.holdoff and state.n_level > 0
                              and converged[j])
                if monitoring and q[i] > state.level * thr[j]:
                    state.quiet_since = t
                    state.t_last = t
                    return i, float(q[i] / (state.level * thr[j]))
                value = float(norm[j])
                if state.n_level:
                    value = min(value, 10.0 * state.level)
                if t - state.quiet_since < self.holdoff or state.n_level == 0:
                    state.n_level += 1
                    state.level += (value - state.level) / state.n_level
                else:
                    a = 1.0 - np.exp(-(t - state.t_last) / self.level_memory)
                    state.level += a * (value - state.level)
                state.t_last = t
        return None, float("nan")


@dataclass
class DetectorState:
    """Mutable state of :class:`ChiSquareDetector`: residual level and hold-off clock."""

    level: float
    quiet_since: float
    n_level: int
    t_last: float
