"""The estimation core that batch, RLS, gradient, sequences and observability share.

One place for the plumbing of a weighted least-squares identification:

* noise weights and whitening (:func:`channel_noise`, :func:`noise_weights`);
* the physical scales of the parameters (:func:`load_scales`);
* the accumulation of the whitened, scaled information (:func:`accumulate_gram`,
  :func:`accumulate_qr`, :func:`gram_factor`);
* the solve on the observable subspace (:func:`observable_pinv_apply`,
  :func:`solve_observable`) and the information that matches a covariance
  (:func:`observable_information`);
* the correlation of the residuals and the variance inflation
  (:func:`residual_correlation_length`, :func:`long_run_variance_factor`);
* the checks every estimator makes (:func:`check_enough_data`,
  :func:`internal_wrench_check`).

The identifiability judgement itself is :func:`loadid_cli.identifiability.judge_directions`.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace
from math import comb

import numpy as np

from .._parallel import ordered_map
from ..errors import EstimationError
from ..identifiability import (
    GRAVITY_NORM,
    Identifiability,
    evaluate_combinations,
    judge_directions,
    physical_scales,
)
from ..models import LinearModel
from .base import Estimate, FitDetails, Problem

__all__ = [
    "MIN_MASS_SCALE",
    "MIN_LENGTH_SCALE",
    "MAX_LENGTH_SCALE",
    "channel_noise",
    "noise_weights",
    "residual_correlation_length",
    "WEIGHT_RATIO_LIMIT",
    "MAX_REWEIGHTS",
    "MISFIT_FACTOR",
    "residual_weights",
    "misfit_warning",
    "long_run_variance_factor",
    "newey_west_meat",
    "newey_west_fit_correction",
    "kernel_truncation_factor",
    "load_scales",
    "mean_net_force",
    "model_load_scales",
    "parameter_scales",
    "model_parameter_scales",
    "NormalEquations",
    "accumulate_gram",
    "accumulate_qr",
    "gram_factor",
    "rough_solution",
    "observable_pinv_apply",
    "solve_observable",
    "observable_information",
    "check_enough_data",
    "with_offsets",
    "sample_period",
    "theta0_vector",
    "InternalWrench",
    "internal_wrench_check",
    "index_as_slice",
    "internal_wrench_summary",
    "RecursionState",
    "estimate_from_recursion",
]

#: Smallest mass scale (kg): a load lighter than this is below what an F/T sensor resolves.
MIN_MASS_SCALE = 0.05
#: Smallest length scale (m): the size of a hand-held payload or a sensor flange.
MIN_LENGTH_SCALE = 0.1
#: Largest length scale taken from a rough centre of mass (m): a c further out than this is a
#: failed rough solve, not a payload.
MAX_LENGTH_SCALE = 5.0
#: Below this |m| (kg) the rough solution does not define a centre of mass (c = mc/m).
_ROUGH_MASS = 1e-3
#: Relative floor of a noise deviation: a channel that is noise-free to rounding (a simulator
#: without noise) must not get an infinite weight.
_NOISE_FLOOR = 1e-9
#: Largest lag searched by :func:`residual_correlation_length`; correlation over more than
#: a few thousand samples is drift, not noise, and the inflation saturates long before.
_MAX_CORRELATION_LAG = 2000
#: Lags searched are at most this fraction of the log (the autocorrelation of a short log at
#: long lags is all estimation error).
_CORRELATION_FRACTION = 20
#: Lags summed directly by :func:`residual_correlation_length` before it takes every lag at
#: once from the spectra (a few direct sums are cheaper than the transforms of the log).
_DIRECT_LAGS = 4
#: Autocorrelation below which the residuals are taken as uncorrelated.
_CORRELATION_LEVEL = 0.05
#: 1.4826 × MAD is the standard deviation of a normal distribution.
_MAD_TO_STD = 1.4826


def channel_noise(y: np.ndarray, order: int = 3) -> np.ndarray:
    """Noise deviation of every column of ``y`` from its ``order``-th differences.

    Notes
    -----
    For white noise of deviation σ the ``k``-th difference has variance ``C(2k, k) σ²``
    (20 σ² for k = 3), while a signal that is smooth at the sample rate is all but removed.
    The deviation is taken robustly as 1.4826 × the median absolute deviation.
    """
    if y.shape[0] - order < 3:
        return np.std(y, axis=0)
    # one channel at a time, on the worker threads: the differences' temporaries stay a
    # channel long, where those of the whole log (and a transposed copy of it) cost twice the
    # time in page faults on a long log; the medians (selections) run on contiguous memory,
    # and the order of d's elements does not matter to either of them (selected in place)
    y = np.asarray(y, dtype=float)

    def mad(j: int) -> float:
        d = _differences(y[:, j], order)[None, :]
        d -= _row_medians(d)[:, None]
        np.abs(d, out=d)
        return float(_row_medians(d)[0])

    mads = np.array(list(ordered_map(mad, range(y.shape[1]))))
    return _MAD_TO_STD * mads / np.sqrt(comb(2 * order, order))


def _differences(x: np.ndarray, order: int) -> np.ndarray:
    """``np.diff(x, n=order)`` of a series, in one array instead of one per order.

    The same subtractions in the same order (bit for bit; the tests compare them): each
    order is taken in place, ``d[i] = d[i + 1] − d[i]`` from the front, which numpy's overlap
    handling does right. Two temporaries of the log's length fewer: on a long log their pages
    cost more than the subtractions.
    """
    if order < 1 or x.size <= order:
        return np.diff(x, n=order)
    d = np.subtract(x[1:], x[:-1])
    for k in range(1, order):
        m = d.size - k + 1  # the length of the (k)-th differences
        np.subtract(d[1:m], d[: m - 1], out=d[: m - 1])
    return d[: x.size - order]


def _row_medians(x: np.ndarray) -> np.ndarray:
    """``np.median(x, axis=1)`` of a C-contiguous (k, n) array, reordering ``x`` in place.

    One selection per row (the upper middle element; the lower one of an even count is the
    largest element before it), where ``np.median`` selects three (both middles and the last
    element, its NaN check): four times faster on a long log, the same numbers. With a NaN in
    ``x`` it is ``np.median``'s NaN.
    """
    n = x.shape[1]
    if n == 0 or np.isnan(x).any():
        return np.median(x, axis=1)
    m = n // 2
    x.partition(m, axis=1)
    if n % 2:
        return x[:, m].copy()
    return 0.5 * (x[:, m] + x[:, :m].max(axis=1))


def noise_weights(y: np.ndarray, weighting: str) -> np.ndarray:
    """The deviation that divides every measured channel (ones for ``weighting='none'``).

    Parameters
    ----------
    y : ndarray, shape (n, r)
        The measurements of the segment.
    weighting : {'noise', 'none'}

    Notes
    -----
    ``noise``: :func:`channel_noise`, floored at ``1e-9 · max(RMS, 1)`` of the channel so
    that a noise-free channel keeps a finite weight.
    """
    r = y.shape[1]
    if weighting == "none":
        return np.ones(r)
    sig = channel_noise(y)
    return np.maximum(sig, _NOISE_FLOOR * np.maximum(_column_rms(y), 1.0))


def _column_rms(y: np.ndarray) -> np.ndarray:
    """RMS of every column of ``y`` (n, r), without a squared copy of it."""
    return np.sqrt(np.einsum("ij,ij->j", y, y) / max(y.shape[0], 1))


#: The noise weights are replaced by the fit's residual RMS when the per-channel ratios of
#: residual RMS to weight disagree by more than this factor: a common factor is absorbed by
#: the residual variance s², but a channel whose weight is off by 2 against another costs a
#: visible share of the information (and third differences on a pose-by-pose log measure the
#: jumps between poses, not the noise: factors of 30 to 150 between axes on real data).
WEIGHT_RATIO_LIMIT = 2.0
#: Below this many residual degrees of freedom per channel, a weight per channel is itself too
#: uncertain (its relative error is 1/√(2ν)): the force and the torque triples share one each.
MIN_CHANNEL_DOF = 30
#: At most this many refits with residual weights (one is nearly always enough: the second
#: finds the ratios equal).
MAX_REWEIGHTS = 3
#: Residuals larger than this many times the noise that the data show (third differences) on
#: a channel are a misfit: white noise would give a factor of 1, correlated noise a few.
MISFIT_FACTOR = 3.0


def residual_weights(residual_rms: np.ndarray, sigma: np.ndarray, y: np.ndarray,
                     n_rows: int, rank: int) -> np.ndarray | None:
    """New per-channel weights from a fit's residuals, or None when the weights were right.

    Parameters
    ----------
    residual_rms : ndarray, shape (r,)
        RMS residual of every channel (physical units).
    sigma : ndarray, shape (r,)
        The weights (noise deviations) the fit used.
    y : ndarray, shape (n, r)
        The measurements (for the floor of a noise-free channel).
    n_rows, rank : int
        Equations and kept directions of the fit (degrees of freedom ``n_rows − rank``).

    Returns
    -------
    ndarray or None
        ``residual_rms · √(n_rows / (n_rows − rank))`` (the unbiased residual deviation), floored
        as in :func:`noise_weights`, when the ratios ``residual_rms / sigma`` of the channels
        disagree by more than :data:`WEIGHT_RATIO_LIMIT`; None otherwise. With fewer than
        :data:`MIN_CHANNEL_DOF` degrees of freedom per channel, the RMS is pooled over each
        force and each torque triple.

    Notes
    -----
    This is the second pass of a feasible generalised least squares (or one step of
    iteratively reweighted least squares) per axis: the weights come from the residuals of
    the fit, not from differences of the raw signal. It is taken only when the first weights
    are visibly wrong, so that on a log whose third differences do measure the noise the
    estimate is that of the first pass exactly.
    """
    floor = _NOISE_FLOOR * np.maximum(_column_rms(y), 1.0)
    res = np.maximum(residual_rms, floor)
    ratio = res / np.maximum(sigma, floor)
    if ratio.max() <= WEIGHT_RATIO_LIMIT * ratio.min():
        return None
    dof = max(n_rows - rank, 1)
    if dof / res.size < MIN_CHANNEL_DOF and res.size % 3 == 0:
        # too few residuals per channel for a weight each (a pose set of a few poses): one
        # weight per force and per torque triple
        res = np.repeat(np.sqrt(np.mean(res.reshape(-1, 3) ** 2, axis=1)), 3)
    return np.maximum(res * np.sqrt(n_rows / dof), floor)


def misfit_warning(residual_rms: np.ndarray, noise: np.ndarray,
                   names: tuple[str, ...] | list[str]) -> str | None:
    """A warning naming the channels whose residuals exceed the noise that the data show.

    Parameters
    ----------
    residual_rms : ndarray, shape (r,)
    noise : ndarray, shape (r,)
        The noise the data show on each channel (:func:`noise_weights` with ``noise``).
    names : sequence of str
        Channel names (``arm1/fx`` …).

    Returns
    -------
    str or None
        When some ``residual_rms / noise`` exceeds :data:`MISFIT_FACTOR`.
    """
    factor = residual_rms / np.maximum(noise, 1e-300)
    bad = np.flatnonzero(factor > MISFIT_FACTOR)
    if not bad.size:
        return None
    worst = bad[np.argsort(-factor[bad])]
    listed = ", ".join(f"{names[i]} ×{factor[i]:.3g}" for i in worst[:6])
    more = f" and {bad.size - 6} more" if bad.size > 6 else ""
    return (f"the residuals exceed the noise that the data show on {listed}{more}: the model "
            "does not explain the measurements (wrong model or mapping, a payload change, "
            "unmodelled forces) or the noise is correlated in time; the standard errors include "
            "the residuals' level and correlation")


def residual_correlation_length(e: np.ndarray, level: float = _CORRELATION_LEVEL, *,
                                channels_first: bool = False,
                                overwrite: bool = False) -> tuple[int, np.ndarray]:
    """First lag at which the mean autocorrelation of the residual columns falls below ``level``.

    Parameters
    ----------
    e : ndarray, shape (n, r), or (r, n) with ``channels_first``
        Residuals of ``r`` channels at ``n`` samples (not modified).
    level : float
    channels_first : bool
        ``e`` holds one channel per row (the layout the sums run on; no transposed copy).
    overwrite : bool
        With ``channels_first`` and a C-ordered float64 ``e``: centre and scale its rows in
        place (the same numbers, without a copy of the residuals; ``e`` is then spent).

    Returns
    -------
    lag : int
    rho : ndarray
        The mean autocorrelation function up to ``lag``.

    Notes
    -----
    The first :data:`_DIRECT_LAGS` lags are summed directly and the search stops at the first
    one below ``level`` (residuals are rarely correlated over more than a few samples); beyond
    them every lag up to the largest searched is taken at once from the mean spectrum of the
    columns, by ``numpy.fft`` (importing ``scipy.fft`` costs more than it saves): from the
    spectra of short segments of each column (:func:`_segment_spectra`), which give the same
    autocorrelation as the transform of the whole log at those lags, with transforms short
    enough to run in cache.
    """
    e = np.asarray(e, dtype=float)
    n = e.shape[1] if channels_first else e.shape[0]
    max_lag = max(1, min(_MAX_CORRELATION_LAG, n // _CORRELATION_FRACTION))
    rows = e if channels_first else e.T
    direct = min(max_lag, _DIRECT_LAGS)

    in_place = (overwrite and channels_first and e.dtype == np.float64
                and e.flags.c_contiguous and e.flags.writeable)

    def normalised(j: int) -> tuple[np.ndarray | None, list[float]]:
        # a channel per worker thread: centred and scaled to unit norm in a contiguous copy,
        # or in its own row (the (1, n) views keep every sum that of the whole (r, n) array,
        # row by row)
        x = rows[j : j + 1] if in_place else np.array(rows[j], dtype=float)[None, :]
        x -= x.mean(axis=1)[:, None]
        denom = np.einsum("ij,ij->i", x, x)
        if not denom[0] > 0:
            return None, []
        x /= np.sqrt(denom)[:, None]
        return x, [float(np.einsum("ij,ij->i", x[:, :-lag], x[:, lag:])[0])
                   for lag in range(1, direct + 1)]

    kept = [(x, sums) for x, sums in ordered_map(normalised, range(rows.shape[0]))
            if x is not None]
    if not kept:
        return 0, np.ones(1)
    rho = [1.0]
    for lag in range(1, direct + 1):
        r = float(np.mean(np.array([sums[lag - 1] for _, sums in kept])))
        rho.append(r)
        if r < level:
            return lag, np.array(rho)
    if max_lag <= _DIRECT_LAGS:
        return max_lag, np.array(rho)
    # longer correlation: every lag up to max_lag at once from spectra (Wiener–Khinchin), of
    # segments of the log rather than of the whole of it (exact at these lags; see
    # _segment_spectra)
    m = _segment_length(max_lag)
    total_s, total_c = None, None
    for sj, cj in ordered_map(lambda x: _segment_spectra(x[0], m),  # a channel per worker
                              [x for x, _ in kept]):  # summed in the channels' order
        total_s = sj if total_s is None else total_s + sj
        total_c = cj if total_c is None else total_c + cj
    # Σ|U_s|² (from the interleaved re, im) + (−1)^k Σ conj(U_s) U_{s+1}
    power = (total_s[0::2] + total_s[1::2]) + np.where(np.arange(m + 1) % 2, -1.0, 1.0) * total_c
    acf = np.fft.irfft(power / len(kept), 2 * m)[: max_lag + 1]
    for lag in range(_DIRECT_LAGS + 1, max_lag + 1):
        r = float(acf[lag])
        rho.append(r)
        if r < level:
            return lag, np.array(rho)
    return max_lag, np.array(rho)


#: Segments transformed per call by :func:`_segment_spectra` (their spectra stay in cache).
_SEGMENT_BATCH = 32


def _segment_length(max_lag: int) -> int:
    """The segment length of :func:`_segment_spectra` for lags up to ``max_lag``: the
    smallest power of two above it."""
    return 1 << int(max_lag).bit_length()


def _segment_spectra(x: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The sums over segments of ``x`` that give its autocorrelation at lags below ``m``.

    Parameters
    ----------
    x : ndarray, shape (n,)
        A contiguous series (not modified).
    m : int
        The segment length.

    Returns
    -------
    s : ndarray, shape (2 (m + 1),)
        ``Σ_s`` of the squared real and imaginary parts of ``U_s`` (interleaved): their pairs
        add to ``Σ_s |U_s|²``.
    c : ndarray of complex, shape (m + 1,)
        ``Σ_s conj(U_s) U_{s+1}``.

    Notes
    -----
    With ``x_s`` the ``s``-th run of ``m`` samples (the last one zero padded) and ``U_s`` the
    transform of length ``2m`` of ``x_s`` followed by ``m`` zeros, the series
    ``y_s = [x_s, x_{s+1}]`` has the transform ``U_s + (−1)^k U_{s+1}`` (the second half is
    ``x_{s+1}``'s padded series delayed by ``m``), and the circular correlation of the padded
    ``x_s`` with ``y_s`` is ``Σ_{t ∈ s} x_t x_{t+l}`` for ``0 ≤ l < m``: no wrap-around,
    since the padded series is zero where ``t + l`` would pass ``2m``. Summed over the
    segments, ``irfft(Σ_s |U_s|² + (−1)^k Σ_s conj(U_s) U_{s+1})`` is the autocorrelation
    ``Σ_t x_t x_{t+l}`` at those lags, exactly (to rounding), as that of the whole padded log
    is. The transforms, ``2n`` points in all instead of about ``n``, are short enough to run
    in cache, where those of a long log's length run from memory.
    """
    n = x.size
    full = n // m
    rest = n - full * m
    segs = x[: full * m].reshape(full, m)
    # the padded segments of a batch in one buffer that every batch uses: the rows' second
    # halves stay zero (the padding that ``rfft(rows, 2 m)`` would copy for each call)
    padded = np.zeros((_SEGMENT_BATCH + 1, 2 * m))
    s = np.zeros(2 * (m + 1))
    c = np.zeros(m + 1, dtype=complex)
    for i in range(0, full, _SEGMENT_BATCH):
        j = min(i + _SEGMENT_BATCH, full)
        # the segments i … j−1, and the next one for their last pair (the padded rest of the
        # log, or zeros, after the last whole segment)
        k = j - i + 1
        if j < full:
            padded[:k, :m] = segs[i : j + 1]
        else:
            padded[: k - 1, :m] = segs[i:j]
            padded[k - 1, :m] = 0.0
            padded[k - 1, :rest] = x[full * m :]
        u = np.fft.rfft(padded[:k], axis=1)
        parts = u[:-1].view(float)
        s += np.einsum("ij,ij->j", parts, parts)
        c += np.einsum("ij,ij->j", u[:-1].conj(), u[1:])
    if rest:  # the padded last segment, followed by nothing
        tail = np.zeros(2 * m)
        tail[:rest] = x[full * m :]
        u = np.fft.rfft(tail).view(float)
        s += u * u
    return s, c


def long_run_variance_factor(rho: np.ndarray) -> float:
    """The Bartlett long-run variance factor ``1 + 2 Σ_l ρ_l (1 − l/(L+1))``, at least 1.

    Parameters
    ----------
    rho : ndarray, shape (L + 1,)
        Autocorrelation at lags ``0 … L`` (from :func:`residual_correlation_length`).

    Notes
    -----
    The variance of a mean of ``n`` correlated residuals is this factor times that of white
    ones (Newey and West 1987, Bartlett weights): the classical covariance ``s²(AᵀA)⁻¹`` is
    multiplied by it. It is never taken below 1 (negative correlations are estimation noise
    at these lags).
    """
    rho = np.asarray(rho, dtype=float)
    if rho.size < 2:
        return 1.0
    ll = np.arange(1, rho.size)
    return max(1.0, 1.0 + 2.0 * float(np.sum(rho[1:] * (1 - ll / (ll[-1] + 1)))))


def newey_west_meat(scores: np.ndarray, bandwidth: int) -> np.ndarray:
    """``Σ_b g_b g_bᵀ + Σ_{l=1}^{L} (1 − l/(L+1)) Σ_b (g_b g_{b+l}ᵀ + g_{b+l} g_bᵀ)``.

    Parameters
    ----------
    scores : ndarray, shape (B, k)
        Score sums ``g_b`` of consecutive stretches of samples.
    bandwidth : int
        ``L``, in stretches.

    Notes
    -----
    The Newey–West (Bartlett-kernel) estimate of the long-run covariance of the scores,
    positive semidefinite by construction (Newey and West 1987). Unlike the batch-means
    sandwich it needs no minimum number of blocks, and unlike a variance factor taken from the
    residuals' own autocorrelation it counts only the correlation that reaches the scores: a
    disturbance that the regressor does not follow costs nothing.
    """
    meat = scores.T @ scores
    for lag in range(1, min(bandwidth, scores.shape[0] - 1) + 1):
        g = scores[:-lag].T @ scores[lag:]
        meat += (1.0 - lag / (bandwidth + 1.0)) * (g + g.T)
    return meat


def _bartlett_smooth(x: np.ndarray, bandwidth: int) -> np.ndarray:
    """``Σ_{|l|≤L} (1 − |l|/(L+1)) x_{b+l}`` along axis 0 (zero outside), by two box sums.

    The Bartlett weights are a box of ``L + 1`` ones convolved with itself, over ``L + 1``.
    """
    m = bandwidth + 1
    n = x.shape[0]
    zeros = np.zeros((m,) + x.shape[1:])
    c = np.cumsum(np.concatenate([zeros, x, zeros]), axis=0)
    box = c[m:] - c[:-m]  # box[i] = Σ_{j=i−m+1}^{i} x_j (i over the padded span)
    c2 = np.cumsum(np.concatenate([zeros, box]), axis=0)
    tri = c2[m:] - c2[:-m]  # Σ_j (m − |i − j|)₊ x_j, shifted by m − 1
    return tri[m - 1 : m - 1 + n] / m


#: Fixed-point steps of :func:`newey_west_fit_correction` (it converges in 3 to 10).
_FIT_CORRECTION_ITERATIONS = 20
#: :func:`newey_west_fit_correction` adds at most this many times the Newey–West variance of
#: a direction. The fixed point ``d² = 1 + a d²`` of a first-step loss ``a`` exists only for
#: ``a < 1``; this bound is its value at ``a = 1/2``: when the fit takes half of what the
#: scores show, the residual correlation spans so much of the log (a bandwidth of a sixth of
#: it on the bundled experiment, stacked) that the sandwich is a rough guess either way, and
#: the correction must not feed on itself.
_MAX_FIT_CORRECTION = 1.0


def newey_west_fit_correction(scores: np.ndarray, grams: np.ndarray, gram_diag: np.ndarray,
                              meat: np.ndarray, bandwidth: int) -> np.ndarray:
    """What fitted residuals take from the Newey–West meat, to be added back to it.

    Parameters
    ----------
    scores : ndarray, shape (B, k)
        Residual score sums ``ĝ_b`` of consecutive stretches, in coordinates where the
        whole Gram matrix is ``G = diag(gram_diag)``.
    grams : ndarray, shape (B, k, k)
        The Gram matrices ``G_b`` of the same stretches (``Σ_b G_b = G``).
    gram_diag : ndarray, shape (k,)
    meat : ndarray, shape (k, k)
        :func:`newey_west_meat` of ``scores`` with ``bandwidth``.
    bandwidth : int

    Returns
    -------
    ndarray, shape (k, k)
        ``T₂ + T₂ᵀ − T₄``, projected onto the positive semidefinite matrices, with
        ``T₂ = Σ_c M_c G⁻¹ ḡ_c ĝ_cᵀ`` and ``T₄ = Σ_b G_b G⁻¹ Q G⁻¹ M_b``.

    Notes
    -----
    A residual score is the error's score minus the block's share of the total,
    ``ĝ_b = g_b − G_b G⁻¹ Σ_c g_c`` (the normal equations make ``Σ_b ĝ_b = 0``). So the
    Bartlett estimate ``Q = Σ_{b,c} K_{bc} ĝ_b ĝ_cᵀ`` has the expectation
    ``Σ K_{bc} Γ_{bc} − T₂ − T₂ᵀ + T₄`` with ``Γ_{bc} = E[g_b g_cᵀ]``,
    ``T₂ = Σ_{b,c} K_{bc} G_b G⁻¹ Ω_c``, ``Ω_c = Σ_d Γ_{dc}`` and
    ``T₄ = Σ_{b,c} K_{bc} G_b G⁻¹ Ω G⁻¹ G_c``. The local long-run covariance ``Ω_c`` is
    estimated by the block's share of ``Q``, ``ḡ_c ĝ_cᵀ`` with ``ḡ = K ĝ`` (the kernel-smoothed
    scores), and ``Ω`` by ``Q``; ``M_b = Σ_c K_{bc} G_c``. Since these shares are themselves
    short by the loss, both are scaled by ``D = diag(1 + diag(C)/diag(Q))^½`` of the
    correction ``C`` found, to a fixed point; ``C`` is bounded by :data:`_MAX_FIT_CORRECTION`
    times ``Q`` along every direction. The loss is of order
    ``(L + 1)/B`` relative when the information is spread evenly over the ``B`` stretches, and
    larger when some directions are seen only in part of the log (a swing, a few poses; see
    the Monte-Carlo classes of tests/estimators/test_honest.py). For white residuals and
    ``L = 0`` it is the leverage correction of the heteroskedasticity-consistent covariance
    (MacKinnon and White 1985).

    References
    ----------
    .. [1] W. K. Newey, K. D. West, "A simple, positive semi-definite, heteroskedasticity and
       autocorrelation consistent covariance matrix", Econometrica 55(3), 1987.
    .. [2] J. G. MacKinnon, H. White, "Some heteroskedasticity-consistent covariance matrix
       estimators with improved finite sample properties", J. Econometrics 29(3), 1985.
    """
    inv = 1.0 / gram_diag
    nb, k = scores.shape
    m = _bartlett_smooth(grams, bandwidth)
    gbar = _bartlett_smooth(scores, bandwidth)
    # the sums over the blocks, once: R[k,l,m] = Σ_b M_b[k,l] ḡ_b[l] ĝ_b[m] and
    # P[k,l,m,n] = Σ_b G_b[k,l] M_b[m,n]; each step below is then of size k⁴
    r3 = ((m * gbar[:, None, :]).reshape(nb, k * k).T @ scores).reshape(k, k, k)
    p4 = (grams.reshape(nb, k * k).T @ m.reshape(nb, k * k)).reshape(k, k, k, k)
    q_diag = np.maximum(np.diag(meat), 1e-300)
    d = np.ones(k)
    corr = np.zeros_like(meat)
    for _ in range(_FIT_CORRECTION_ITERATIONS):
        # Ω_c and Ω from Q are themselves short by the loss: scaled per direction by the
        # corrected-to-raw ratio, to a fixed point (a few steps: the loss is a fraction)
        w_d = inv * d
        t2 = np.einsum("klm,l->km", r3, w_d) * d[None, :]
        t4 = np.einsum("klmn,lm->kn", p4, w_d[:, None] * meat * w_d[None, :])
        corr = t2 + t2.T - t4
        w, v = np.linalg.eigh(0.5 * (corr + corr.T))
        corr = (v * np.maximum(w, 0.0)[None, :]) @ v.T
        d_new = np.sqrt(1.0 + np.minimum(np.diag(corr) / q_diag, _MAX_FIT_CORRECTION))
        if np.max(np.abs(d_new - d)) < 1e-4:
            break
        d = d_new
    # at most _MAX_FIT_CORRECTION times Q's own variance along any direction
    ratio = np.diag(corr) / q_diag
    shrink = np.sqrt(np.minimum(1.0, _MAX_FIT_CORRECTION / np.maximum(ratio, 1e-300)))
    return shrink[:, None] * corr * shrink[None, :]


def kernel_truncation_factor(rho: np.ndarray, bandwidth_samples: float) -> float:
    """``(1 + 2 Σ_l ρ_l) / (1 + 2 Σ_l ρ_l (1 − l/(L_s+1))₊)``, at least 1.

    Parameters
    ----------
    rho : ndarray, shape (ℓ + 1,)
        Autocorrelation of the residuals at lags ``0 … ℓ``
        (:func:`residual_correlation_length`).
    bandwidth_samples : float
        ``L_s + 1``: the Bartlett kernel's reach in samples (bandwidth ``L`` in stretches of
        ``s`` samples reaches ``s (L + 1)`` samples).

    Notes
    -----
    The Bartlett kernel weighs the correlation at lag ``l`` by ``1 − l/(L_s + 1)``, so its
    long-run variance falls short of the full one, ``1 + 2 Σ ρ_l``, by a share that the
    residuals' own autocorrelation gives.

    References
    ----------
    .. [1] D. W. K. Andrews, "Heteroskedasticity and autocorrelation consistent covariance
       matrix estimation", Econometrica 59(3), 1991 (the bias of a kernel estimate).
    """
    rho = np.asarray(rho, dtype=float)
    if rho.size < 2:
        return 1.0
    ll = np.arange(1, rho.size)
    full = 1.0 + 2.0 * float(np.sum(rho[1:]))
    kept = 1.0 + 2.0 * float(np.sum(rho[1:] * np.maximum(0.0, 1.0 - ll / bandwidth_samples)))
    return max(1.0, full / kept) if kept > 0 else 1.0


def load_scales(problem: Problem, theta: np.ndarray | None = None) -> np.ndarray:
    """Physical scale of every parameter of ``problem``, from the load and the grasp.

    Parameters
    ----------
    problem : Problem
    theta : ndarray, shape (p,), optional
        A rough estimate (a first solve, or the final state of a recursion). Without it the
        scales are those known before any solve.

    Returns
    -------
    ndarray, shape (p,)
        :func:`~loadid_cli.identifiability.physical_scales` of the mass and length below.

    Notes
    -----
    The identifiability judgement compares each parameter's standard error with a plausible
    magnitude of that parameter, so the scales must come from the physics of the load, not
    from the estimate's own noise (a noisy estimate must not enlarge its own yardstick):

    * mass ``M = max(|F̄| / g, |m̂|, 0.05 kg)``: the mean net force over g is the weight the
      sensors see, whatever the estimate says; ``|m̂|`` only raises it;
    * length ``L = max(0.1 m, grasp span, min(|ĉ|, 5 m))``: the largest distance of a
      grasp point from the reference (multi-arm), or the distance to the rough centre of mass
      ``ĉ = (mc)/m`` when ``|m̂| > 1 g``; a ``ĉ`` beyond 5 m is a failed rough solve.

    The scales are then ``M`` (mass), ``M L`` (first moments), ``M L²`` (inertia), ``M g``
    (force offsets) and ``M g L`` (torque offsets). The floors keep a near-zero load from
    calling every direction observable.
    """
    return model_load_scales(problem.model, mean_net_force(problem), problem.recording.gravity,
                             theta)


def mean_net_force(problem: Problem, sensors: tuple[str, ...] | None = None) -> np.ndarray:
    """The mean over the problem's samples of the sum of the forces of ``sensors`` (default:
    its model's), (3,): what :func:`load_scales` takes the weight from."""
    rec = problem.recording
    sl = index_as_slice(problem.index)
    forces = [rec.sensor(n).force[sl] for n in (sensors or problem.model.sensors)]
    return np.mean(sum(forces), axis=0)


def model_load_scales(model: LinearModel, mean_force: np.ndarray, gravity: np.ndarray,
                      theta: np.ndarray | None = None) -> np.ndarray:
    """:func:`load_scales` from the mean net force of the model's sensors (streamed logs).

    Parameters
    ----------
    model : LinearModel
    mean_force : ndarray, shape (3,)
        Mean over the samples of the sum of the model's sensors' forces.
    gravity : ndarray, shape (3,)
    theta : ndarray, shape (p,), optional
    """
    f_mean = float(np.linalg.norm(mean_force))
    g = float(np.linalg.norm(gravity)) or GRAVITY_NORM
    mass = max(f_mean / g, MIN_MASS_SCALE)
    length = MIN_LENGTH_SCALE
    if model.kind != "single":
        length = max(length, float(np.max(np.linalg.norm(model.grasp.positions, axis=1))))
    if theta is not None and np.isfinite(theta[0]) and abs(theta[0]) > _ROUGH_MASS:
        mass = max(abs(float(theta[0])), mass)
        length = max(length, min(float(np.linalg.norm(theta[1:4] / theta[0])),
                                 MAX_LENGTH_SCALE))
    return physical_scales(model.parameter_names, mass, length, g)


def parameter_scales(problem: Problem, theta: np.ndarray | None = None) -> np.ndarray:
    """The scales against which each parameter's marginal standard error is judged.

    Those of :func:`load_scales`, except for the inertia about the reference origin:
    ``M · max(|ĉ|² + D²/12, 0.1²)`` with ``ĉ`` the rough centre of mass and ``D`` the grasp
    span.

    Notes
    -----
    ``I_o = I_c + m(|c|² I − c cᵀ)``: the origin's share is of order ``m|c|²``, and a load held
    at points ``D`` apart has ``I_c`` of order ``m D²/12`` (a bar of length ``D``). The length
    scale of :func:`load_scales` (the grasp span itself) would give ``M D²``, twelve times
    more: a standard error twice the inertia would then look determined. A compact payload
    (one sensor, centre of mass near the flange) gets the floor of a 0.1 m body. A payload much
    larger than its grasp (a long bar held at its middle) has an inertia above this scale; its
    inertia is then reported only when the data determine it to a fraction of this smaller
    scale, never the other way round.
    """
    return model_parameter_scales(problem.model, load_scales(problem, theta), theta)


def model_parameter_scales(model: LinearModel, scales: np.ndarray,
                           theta: np.ndarray | None = None) -> np.ndarray:
    """:func:`parameter_scales` from the model and its :func:`load_scales` ``scales``."""
    s = scales.copy()
    mass = s[0]
    span = 0.0
    if model.kind != "single":
        span = float(np.max(np.linalg.norm(model.grasp.positions, axis=1)))
    c2 = 0.0
    if theta is not None and np.isfinite(theta[0]) and abs(theta[0]) > _ROUGH_MASS:
        c2 = min(float(np.linalg.norm(theta[1:4] / theta[0])), MAX_LENGTH_SCALE) ** 2
    r2 = max(c2 + span**2 / 12.0, MIN_LENGTH_SCALE**2)
    inertia = np.array([n.startswith("I_") for n in model.parameter_names])
    s[inertia] = mass * r2
    return s


@dataclass(frozen=True)
class NormalEquations:
    """Accumulated whitened normal equations and a factor of their Gram matrix.

    Attributes
    ----------
    gram : ndarray, shape (p, p)
        ``AᵀA`` of the whitened rows ``A = W Φ``.
    rhs : ndarray, shape (p,)
        ``Aᵀb``.
    factor : ndarray, shape (k, p)
        Any ``F`` with ``FᵀF = gram`` (``R`` of a QR, or ``Λ^½ Vᵀ D`` of the Gram).
    qty : ndarray or None
        ``Qᵀb`` when the factor comes from a QR (then the normal equations are never used
        for the solve).
    rss : float
        ``bᵀb`` (Gram) or the QR's residual sum of squares.
    """

    gram: np.ndarray
    rhs: np.ndarray
    factor: np.ndarray
    qty: np.ndarray | None
    rss: float

    @property
    def solver(self) -> str:
        return "qr" if self.qty is not None else "gram"


def gram_factor(gram: np.ndarray, diagonal: np.ndarray | None = None) -> np.ndarray:
    """A factor ``F`` with ``FᵀF = gram``, from the eigendecomposition in equilibrated columns.

    Parameters
    ----------
    gram : ndarray, shape (p, p)
        Symmetric positive semidefinite.
    diagonal : ndarray, shape (p,), optional
        The equilibration ``D`` (default: ``√diag(gram)``, 1 for a zero column).

    Notes
    -----
    ``D⁻¹ G D⁻¹ = V Λ Vᵀ`` and ``F = Λ^½ Vᵀ D``. Equilibrating first makes the
    eigendecomposition accurate for every column, whatever its units.
    """
    gram = 0.5 * (gram + gram.T)
    if diagonal is None:
        d = np.sqrt(np.diag(gram))
        d[d == 0] = 1.0
    else:
        d = diagonal
    w, v = np.linalg.eigh(gram / d[:, None] / d[None, :])
    return (np.sqrt(np.maximum(w, 0.0))[:, None] * v.T) * d[None, :]


def accumulate_gram(rows: Iterable[tuple[np.ndarray, np.ndarray]], p: int) -> NormalEquations:
    """Sum ``AᵀA``, ``Aᵀb`` and ``bᵀb`` over chunks of whitened rows ``(A, b)``."""
    gram, rhs, bb = np.zeros((p, p)), np.zeros(p), 0.0
    for a, b in rows:
        gram += a.T @ a
        rhs += a.T @ b
        bb += float(b @ b)
    gram = 0.5 * (gram + gram.T)
    return NormalEquations(gram, rhs, gram_factor(gram), None, bb)


def accumulate_qr(rows: Iterable[tuple[np.ndarray, np.ndarray]], p: int) -> NormalEquations:
    """Tall-skinny QR of ``[A | b]`` over chunks of whitened rows: ``R``, ``Qᵀb`` and the RSS.

    Notes
    -----
    Each chunk is stacked under the current ``[R | Qᵀb]`` and re-triangularised, so the
    normal equations are never formed and the condition number is not squared.
    """
    raug = np.zeros((0, p + 1))
    for a, b in rows:
        raug = np.linalg.qr(np.vstack([raug, np.column_stack([a, b])]), mode="r")
    if raug.shape[0] < p + 1:
        raug = np.vstack([raug, np.zeros((p + 1 - raug.shape[0], p + 1))])
    r, qty = raug[:p, :p], raug[:p, p]
    return NormalEquations(r.T @ r, r.T @ qty, r, qty, float(raug[p, p] ** 2))


#: ``rcond`` of the rough solve that sets the scales: only the numerically null directions of
#: the equilibrated Gram matrix are dropped.
_ROUGH_RCOND = 1e-10


def rough_solution(normal: NormalEquations) -> np.ndarray:
    """A least-squares solution in equilibrated columns (for the scales only)."""
    d = np.sqrt(np.diag(normal.gram))
    d[d == 0] = 1.0
    z = np.linalg.lstsq(normal.gram / d[:, None] / d[None, :], normal.rhs / d,
                        rcond=_ROUGH_RCOND)[0]
    return z / d


def observable_pinv_apply(ident: Identifiability, vec: np.ndarray) -> np.ndarray:
    """``(AᵀA)⁺ vec`` restricted to the observable subspace, in physical coordinates.

    Notes
    -----
    With ``A S = U Σ Vᵀ`` and ``V_k`` the observable right singular vectors,
    ``(AᵀA)⁺ = S V_k Σ_k⁻² V_kᵀ S``.
    """
    k = ident.rank
    v = ident.right_vectors[:, :k]
    s = ident.scales
    return s * (v @ ((v.T @ (s * vec)) / ident.singular_values[:k] ** 2))


def solve_observable(normal: NormalEquations, ident: Identifiability) -> np.ndarray:
    """The minimum-norm (scaled coordinates) least-squares solution on the observable subspace.

    From ``R`` and ``Qᵀb`` when the normal equations came from a QR (no squaring of the
    condition number), else from the normal equations (:func:`observable_pinv_apply`).
    """
    if normal.qty is not None:
        rs = normal.factor * ident.scales[None, :]
        u, sv, vt = np.linalg.svd(rs)
        k = ident.rank
        return ident.scales * (vt[:k].T @ ((u[:, :k].T @ normal.qty) / sv[:k]))
    return observable_pinv_apply(ident, normal.rhs)


def observable_information(scales: np.ndarray, vk: np.ndarray, cov_z: np.ndarray
                           ) -> np.ndarray:
    """The information ``S⁻¹ V_k C_z⁻¹ V_kᵀ S⁻¹`` that matches the covariance ``S V_k C_z V_kᵀ S``.

    Parameters
    ----------
    scales : ndarray, shape (p,)
    vk : ndarray, shape (p, k)
        Observable right singular vectors (scaled coordinates).
    cov_z : ndarray, shape (k, k)
        Covariance in those coordinates (SPD).

    Returns
    -------
    ndarray, shape (p, p)
        Zero along the dropped directions; its pseudo-inverse is the physical covariance.
    """
    if vk.shape[1] == 0:
        return np.zeros((scales.size, scales.size))
    w, q = np.linalg.eigh(0.5 * (cov_z + cov_z.T))
    inv_w = np.where(w > 0, 1.0 / np.where(w > 0, w, 1.0), 0.0)
    m = vk @ q
    info_z = (m * inv_w[None, :]) @ m.T
    return info_z / scales[:, None] / scales[None, :]


def check_enough_data(problem: Problem) -> None:
    """Raise unless the problem has at least as many equations as parameters (and 2 samples).

    Raises
    ------
    EstimationError
    """
    n, p, nout = problem.n_samples, problem.model.n_parameters, problem.model.n_outputs
    if n * nout < p or n < 2:
        need = max(int(np.ceil(p / nout)), 2)
        if problem.poses is not None:
            # a pose set's samples are its held poses: say so, or the count looks absurd
            raise EstimationError(
                f"{problem.recording.source}: {n} held pose(s) give {n * nout} equations for "
                f"{p} parameters; expected at least {need} poses (each held pose is averaged "
                "into one sample; for a log in motion, fit every sample with --no-poses)")
        raise EstimationError(
            f"{problem.recording.source}: {n} sample(s) give {n * nout} equations for "
            f"{p} parameters; expected at least {need} samples"
        )


def sample_period(problem: Problem) -> float:
    """Median sample period of the problem's samples (1 s for a single sample)."""
    t = problem.t
    return float(np.median(np.diff(t))) if t.size > 1 else 1.0


def theta0_vector(theta0: dict | np.ndarray | None, names: tuple[str, ...]) -> np.ndarray:
    """An initial estimate as a vector, from ``None`` (zeros), a name → value map or values.

    Raises
    ------
    EstimationError
        Unknown names, or the wrong number of values.
    """
    p = len(names)
    if theta0 is None:
        return np.zeros(p)
    if isinstance(theta0, dict):
        unknown = sorted(set(theta0) - set(names))
        if unknown:
            raise EstimationError(
                f"initial estimate names unknown parameter(s) {', '.join(unknown)}; "
                f"expected some of {', '.join(names)}"
            )
        return np.array([float(theta0.get(n, 0.0)) for n in names])
    arr = np.asarray(theta0, dtype=float)
    if arr.shape != (p,):
        raise EstimationError(f"initial estimate must have {p} values, not {arr.size}")
    return arr


@dataclass(frozen=True)
class InternalWrench:
    """The internal-wrench check of a stacked model (2.11).

    Attributes
    ----------
    rms : float
        RMS of the varying internal wrench above the noise.
    noise : float
        RMS noise level of the internal wrench.
    warnings : tuple of str
    """

    rms: float
    noise: float
    warnings: tuple[str, ...] = ()


#: The internal wrench is flagged when it varies by more than this many noise deviations.
_INTERNAL_WRENCH_FACTOR = 2.0


def internal_wrench_check(problem: Problem, wrenches: np.ndarray | None = None
                          ) -> InternalWrench:
    """Warn when the stacked model's assumption of no internal wrench fails (2.11).

    ``wrenches``, when given, are the stacked sensor wrenches of the problem's samples (the
    measurements of its stacked model, (T, 6N)), which the caller has already; else they are
    read from the recording.
    """
    model = problem.model
    if wrenches is None:
        return internal_wrench_summary(model.internal_wrench(problem.recording,
                                                             index_as_slice(problem.index)))
    # a channel per row, so that the per-channel noise and RMS read contiguous memory
    return internal_wrench_summary((model.internal_projection() @ wrenches.T).T)


def index_as_slice(index: np.ndarray) -> slice | np.ndarray:
    """A problem's sample index (sorted, no repeats: :attr:`~.base.Problem.index` or a chunk
    of it) as a slice when it is a run of consecutive samples, so that reading the
    recording's arrays gives views instead of gathered copies; else the index itself."""
    if index.size and int(index[-1]) - int(index[0]) + 1 == index.size:
        return slice(int(index[0]), int(index[-1]) + 1)
    return index


def internal_wrench_summary(hint: np.ndarray) -> InternalWrench:
    """:func:`internal_wrench_check` of the internal wrench series ``hint`` (T, 6N)."""
    noise = channel_noise(hint)

    def rms_of(j: int) -> float:  # one channel per worker thread
        varying = hint[:, j] - hint[:, j].mean()
        return float(np.sqrt(np.vdot(varying, varying) / varying.size))

    rms = np.array(list(ordered_map(rms_of, range(hint.shape[1]))))
    excess = np.sqrt(np.maximum(rms**2 - noise**2, 0.0))
    out_rms = float(np.sqrt(np.mean(excess**2)))
    out_noise = float(np.sqrt(np.mean(noise**2)))
    if (np.any(excess > _INTERNAL_WRENCH_FACTOR * np.maximum(noise, 1e-12))
            and np.max(excess) > 1e-9):
        worst = float(np.max(excess))
        return InternalWrench(out_rms, out_noise, (
            "internal (squeezing) wrench between the sensors varies by up to "
            f"{worst:.3g} (N or N·m RMS) above the noise; the stacked model (2.11) assumes "
            "none and is biased: use --model net",
        ))
    return InternalWrench(out_rms, out_noise)


#: The residuals' correlation is measured on the last this many samples of a replay (memory
#: stays bounded on long logs; 65536 samples estimate a correlation of a few lags to ±0.004).
_CORRELATION_SAMPLES = 65536
#: Below this many samples the residual correlation is not estimated (too few lags).
_MIN_CORRELATION_SAMPLES = 10


@dataclass(frozen=True)
class RecursionState:
    """The final state of a recursive estimator, for :func:`estimate_from_recursion`.

    Attributes
    ----------
    theta : ndarray, shape (p,)
        Final estimate.
    information : ndarray, shape (p, p)
        Final whitened information ``A`` (the prior's share included).
    covariance : ndarray, shape (p, p)
        ``A⁻¹`` (NaN for an estimator without a covariance).
    prior_information : ndarray, shape (p, p), optional
        The prior's share of ``A`` (removed before the identifiability judgement).
    """

    theta: np.ndarray
    information: np.ndarray
    covariance: np.ndarray
    prior_information: np.ndarray | None = None


def with_offsets(chunks: Iterable[np.ndarray]) -> Iterator[tuple[np.ndarray, int]]:
    """Each chunk (a block of samples or their index) with the index of its first sample."""
    at = 0
    for chunk in chunks:
        yield chunk, at
        at += len(chunk)


def _replay_residuals(problem: Problem, theta: np.ndarray, sigma: np.ndarray,
                      chunk_size: int, measurements: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel sum of squared residuals, and the last whitened residuals (bounded)."""
    model = problem.model

    def residuals(item: tuple[np.ndarray, int]) -> tuple[np.ndarray, np.ndarray]:
        chunk, at = item  # at: the chunk's first row in measurements
        sl = index_as_slice(chunk)
        # a row per sample (the sums of squares below run down the rows, in any layout of
        # the measurements given)
        y = (model.measurements(problem.recording, sl) if measurements is None
             else np.ascontiguousarray(measurements[at : at + chunk.size]))
        e = y - model.predict(problem.kinematics, theta, sl)
        return np.sum(e**2, axis=0), e

    ss = np.zeros(model.n_outputs)
    tail: list[np.ndarray] = []
    kept = 0
    # the chunks' residuals on the worker threads, summed here in the chunks' order
    for ss_chunk, e in ordered_map(residuals, with_offsets(problem.chunks(chunk_size))):
        ss += ss_chunk
        tail.append(e)
        kept += e.shape[0]
        while tail and kept - tail[0].shape[0] >= _CORRELATION_SAMPLES:
            kept -= tail.pop(0).shape[0]
    # whitened once they are known to be kept (the same numbers as chunk by chunk)
    return ss, np.vstack([e / sigma[None, :] for e in tail])[-_CORRELATION_SAMPLES:]


def estimate_from_recursion(method: str, problem: Problem, state: RecursionState,  # noqa: PLR0913
                            sigma: np.ndarray, details: FitDetails, *, threshold: float,
                            chunk_size: int, measurements: np.ndarray | None = None,
                            internal_wrench: InternalWrench | None = None,
                            mean_force: np.ndarray | None = None) -> Estimate:
    """An :class:`Estimate` from the final θ and information of a recursive estimator.

    ``measurements`` (T, n_outputs), when given, are ``model.measurements`` of the problem's
    samples, computed once by the caller; else they are read chunk by chunk.
    ``internal_wrench``, when given, is :func:`internal_wrench_check` of the problem (a
    stacked model's), computed by the caller (it depends on the log alone).
    ``mean_force``, when given, is :func:`mean_net_force` of the problem (the caller's).

    Notes
    -----
    The residuals of the final θ are computed in a second pass over the chunks. Residuals
    correlated in time (derived accelerations, model error) carry less information than
    white ones: the covariance ``s² A⁻¹`` is inflated by :func:`long_run_variance_factor`,
    as the batch estimator's classical covariance is. The unobservable directions are judged
    by :func:`~loadid_cli.identifiability.judge_directions` on the information of the data
    alone (the prior's share removed), against the inflated residual level, with the scales
    of :func:`load_scales` at the final θ.
    """
    model = problem.model
    n, p, nout = problem.n_samples, model.n_parameters, model.n_outputs
    theta, info = state.theta, state.information
    prior_info = np.zeros((p, p)) if state.prior_information is None \
        else state.prior_information
    ss, tail = _replay_residuals(problem, theta, sigma, chunk_size, measurements)
    residual_rms = np.sqrt(ss / n)
    s2 = float(np.sum(ss / sigma**2)) / max(n * nout - p, 1)
    inflation, lag = 1.0, None
    if n > _MIN_CORRELATION_SAMPLES:
        lag, rho = residual_correlation_length(tail)
        if lag > 1:
            inflation = long_run_variance_factor(rho)
    s2 *= inflation
    s_w = float(np.sqrt(s2))
    data_info = info - prior_info
    d = np.sqrt(np.maximum(np.diag(info), 1e-300))
    r_factor = gram_factor(data_info, d)  # Gram = data_info
    if mean_force is None:
        mean_force = mean_net_force(problem)
    load = model_load_scales(model, mean_force, problem.recording.gravity, theta)
    ident = judge_directions(r_factor, load, model.parameter_names,
                             noise=max(s_w, 1e-12), threshold=threshold,
                             parameter_scales=model_parameter_scales(model, load, theta))
    obs = ident.observable
    covariance = s2 * state.covariance
    combos = evaluate_combinations(ident.combinations, model.parameter_names, theta, covariance)
    theta_out = np.where(obs, theta, np.nan)
    cov_out = covariance.copy()
    cov_out[~obs, :] = np.nan
    cov_out[:, ~obs] = np.nan
    warnings = list(problem.warnings)
    if method == "rls" and details.weighting == "noise":
        # the gradient estimator's residuals measure its convergence, not the model
        misfit = misfit_warning(residual_rms, sigma, model.output_names)
        if misfit:
            warnings.append(misfit)
    iw = None
    if model.kind == "stacked":
        iw = internal_wrench if internal_wrench is not None else internal_wrench_check(problem)
        warnings.extend(iw.warnings)
    details = replace(
        details, residual_correlation_lag=lag, variance_inflation=inflation,
        residual_level=s_w, rank=ident.rank,
        accelerations=("derived from the twist (Savitzky-Golay)"
                       if problem.kinematics.derived else None),
        internal_wrench_rms=None if iw is None else iw.rms,
        internal_wrench_noise=None if iw is None else iw.noise,
    )
    t = problem.t
    return Estimate(
        method=method,
        model=model,
        theta=theta_out,
        covariance=cov_out,
        observable=obs,
        combinations=tuple(combos),
        n_samples=n,
        t_span=(float(t[0]), float(t[-1])),
        residual_rms=residual_rms,
        noise_std=sigma,
        singular_values=ident.singular_values,
        warnings=tuple(warnings),
        details=details,
        theta_free=theta.copy(),
        information=info / s2,
    )
