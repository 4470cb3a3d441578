"""Putting streams recorded at different rates onto one time base.

Vectors are interpolated linearly and orientations by spherical linear interpolation (slerp,
the same rotations as scipy's :class:`~scipy.spatial.transform.Slerp`, see :func:`slerp`).
Nothing is ever extrapolated: a base sample outside the time span of any stream is dropped.
A *gap* is an interval between two consecutive samples of a stream that is longer than
``max_gap`` (default: 5 median sample periods of that stream); base samples that fall
strictly inside a gap of another stream are dropped too, since interpolating across a gap
would invent data. Every drop is reported in the warnings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # imported where used: io.csv loads scipy beside the parse
    from scipy.spatial.transform import Rotation

__all__ = [
    "DEFAULT_GAP_PERIODS",
    "Series",
    "Aligned",
    "find_gaps",
    "support_mask",
    "interpolate",
    "slerp",
    "align_series",
    "AlignedTimes",
    "align_times",
    "resample",
    "timing_summary",
]

#: Without ``max_gap``, an interval longer than this many median periods is a gap.
DEFAULT_GAP_PERIODS = 5.0


@dataclass(frozen=True)
class Series:
    """One stream: strictly increasing times and the values sampled at them.

    Attributes
    ----------
    name : str
        For messages (``arm1.pose``).
    t : ndarray, shape (N,)
        Seconds, strictly increasing.
    vectors : dict of str to ndarray
        Arrays of shape (N,) or (N, k), interpolated linearly.
    rotations : dict of str to Rotation
        ``N`` rotations each, interpolated by slerp.
    """

    name: str
    t: np.ndarray
    vectors: dict[str, np.ndarray] = field(default_factory=dict)
    rotations: dict[str, Rotation] = field(default_factory=dict)


@dataclass(frozen=True)
class Aligned:
    """Streams resampled on a common time base.

    Attributes
    ----------
    t : ndarray, shape (T,)
        The base times that every stream covers.
    keep : ndarray of bool
        Which of the given base times were kept.
    values, rotations : dict
        ``series name -> field -> array or Rotation`` on ``t``.
    gaps : tuple of dict
        ``{"stream", "start", "end"}`` (seconds) for every gap found.
    warnings : tuple of str
    """

    t: np.ndarray
    keep: np.ndarray
    values: dict[str, dict[str, np.ndarray]]
    rotations: dict[str, dict[str, Rotation]]
    gaps: tuple[dict, ...]
    warnings: tuple[str, ...]


def find_gaps(t: np.ndarray, max_gap: float | None = None) -> np.ndarray:
    """Intervals between consecutive samples longer than ``max_gap``.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Increasing times (s).
    max_gap : float, optional
        Seconds; default :data:`DEFAULT_GAP_PERIODS` median periods.

    Returns
    -------
    ndarray, shape (G, 2)
        ``[start, end]`` of each gap (the two samples around it).
    """
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        return np.zeros((0, 2))
    d = np.diff(t)
    limit = DEFAULT_GAP_PERIODS * float(np.median(d)) if max_gap is None else float(max_gap)
    i = np.flatnonzero(d > limit)
    return np.column_stack([t[i], t[i + 1]])


def support_mask(t_src: np.ndarray, t_query: np.ndarray, max_gap: float | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Which query times a stream supports: inside its span and not inside one of its gaps.

    Returns
    -------
    mask : ndarray of bool, shape (Q,)
    gaps : ndarray, shape (G, 2)
        The gaps of ``t_src`` (see :func:`find_gaps`).
    """
    t_src = np.asarray(t_src, dtype=float)
    t_query = np.asarray(t_query, dtype=float)
    mask = (t_query >= t_src[0]) & (t_query <= t_src[-1])
    gaps = find_gaps(t_src, max_gap)
    if gaps.size:
        # the gap k is (t[i], t[i+1]); a query strictly inside one is unsupported
        j = np.searchsorted(t_src, t_query, side="right") - 1
        j = np.clip(j, 0, t_src.size - 2)
        inside = (t_query > t_src[j]) & (t_query < t_src[j + 1])
        wide = np.zeros(t_src.size - 1, dtype=bool)
        starts = np.searchsorted(t_src, gaps[:, 0])
        wide[starts] = True
        mask &= ~(inside & wide[j])
    return mask, gaps


def interpolate(t_src: np.ndarray, x: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``x`` (N,) or (N, k) at ``t_query``, which must lie in the span.

    Raises
    ------
    ValueError
        A query time is outside ``[t_src[0], t_src[-1]]`` (no extrapolation).
    """
    t_src = np.asarray(t_src, dtype=float)
    t_query = np.asarray(t_query, dtype=float)
    x = np.asarray(x, dtype=float)
    if t_query.size and (t_query[0] < t_src[0] or t_query[-1] > t_src[-1]
                         or np.any(t_query < t_src[0]) or np.any(t_query > t_src[-1])):
        raise ValueError("query times outside the stream's span; alignment never extrapolates")
    if x.ndim == 1:
        return np.interp(t_query, t_src, x)
    return np.column_stack([np.interp(t_query, t_src, x[:, j]) for j in range(x.shape[1])])


def slerp(t_src: np.ndarray, rotation: Rotation, t_query: np.ndarray) -> Rotation:
    """Spherical linear interpolation of ``rotation`` at ``t_query`` (inside the span only).

    Notes
    -----
    Between the samples ``q_k`` and ``q_{k+1}`` (unit quaternions, the second one's sign
    chosen so that ``q_k · q_{k+1} >= 0``, the shorter arc), with ``cos Ω = q_k · q_{k+1}``
    and ``s`` the fraction of the interval,

    .. math:: q(s) = \\frac{\\sin((1-s)Ω)}{\\sin Ω} q_k + \\frac{\\sin(sΩ)}{\\sin Ω} q_{k+1},

    which equals ``R_k exp(s log(R_kᵀ R_{k+1}))``, the rotation at constant angular velocity
    between the two samples: the same as :class:`scipy.spatial.transform.Slerp` (the tests
    check it to 1e-12), written on the quaternion arrays because composing scipy
    ``Rotation`` objects costs microseconds per element, which is most of the reading time of
    a long log. Query times equal to a sample time return that sample (to the rounding of scipy's
    normalisation in ``from_quat``).

    References
    ----------
    .. [1] K. Shoemake, "Animating rotation with quaternion curves", SIGGRAPH 1985.
    """
    from scipy.spatial.transform import Rotation

    t_src = np.asarray(t_src, dtype=float)
    t_query = np.asarray(t_query, dtype=float)
    if t_query.size and (np.any(t_query < t_src[0]) or np.any(t_query > t_src[-1])):
        raise ValueError("query times outside the stream's span; alignment never extrapolates")
    q = rotation.as_quat()
    if q.ndim == 1:
        q = q[None, :]
    if t_src.size == 1:
        return Rotation.from_quat(np.repeat(q, t_query.size, axis=0))
    k = np.searchsorted(t_src, t_query, side="right") - 1
    np.clip(k, 0, t_src.size - 2, out=k)
    t0 = np.take(t_src, k)
    s = (t_query - t0) / (np.take(t_src, k + 1) - t0)
    # np.take, not q[k]: several times faster for the rows of a long log
    q0, q1 = np.take(q, k, axis=0), np.take(q, k + 1, axis=0)
    dot = np.einsum("ij,ij->i", q0, q1)
    neg = dot < 0.0
    if neg.any():
        q1[neg] *= -1.0
        np.abs(dot, out=dot)
    omega = np.arccos(np.minimum(dot, 1.0))
    sin = np.sin(omega)
    small = sin < 1e-9  # (nearly) equal samples: the linear blend is exact to rounding
    with np.errstate(divide="ignore", invalid="ignore"):
        w0 = np.sin((1.0 - s) * omega) / sin
        w1 = np.sin(s * omega) / sin
    if small.any():
        w0[small] = 1.0 - s[small]
        w1[small] = s[small]
    out = q0 * w0[:, None]
    out += q1 * w1[:, None]
    at = s == 0.0  # a query at a sample takes it: s = 0, or s = 1 at the end of the span
    out[at] = q0[at]
    at = s == 1.0
    out[at] = np.take(q, k[at] + 1, axis=0)
    return Rotation.from_quat(out)


def align_series(
    t_base: np.ndarray,
    series: list[Series],
    max_gap: float | None = None,
    source: str = "<memory>",
    drop_outside: bool = True,
) -> Aligned:
    """Resample every series on the base times that all of them cover.

    Parameters
    ----------
    t_base : ndarray, shape (T,)
        The time base (for a log: the reference arm's wrench stamps).
    series : list of Series
    max_gap : float, optional
        Longest interval (s) between two samples of a stream that is still interpolated
        across; default :data:`DEFAULT_GAP_PERIODS` median periods of each stream.
    source : str
        For messages.
    drop_outside : bool
        If False, base times that a series does not cover are kept and that series is NaN
        there (used for extras, which must not shorten the recording).

    Returns
    -------
    Aligned

    Notes
    -----
    A series sampled exactly at the base times is copied, not interpolated, so that a log
    written at one rate reads back bit for bit. The work is :func:`align_times` (which base
    times are kept, from the times alone) followed by :func:`resample` of each series.
    """
    times = align_times(t_base, series, max_gap, source, drop_outside)
    values: dict[str, dict[str, np.ndarray]] = {}
    rotations: dict[str, dict[str, Rotation]] = {}
    for s in series:
        support = None if drop_outside else times.support[s.name]
        values[s.name], rotations[s.name] = resample(s, times.t, support)
    return Aligned(t=times.t, keep=times.keep, values=values, rotations=rotations,
                   gaps=times.gaps, warnings=times.warnings)


@dataclass(frozen=True)
class AlignedTimes:
    """The time base that :func:`align_times` keeps, before any value is resampled.

    Attributes
    ----------
    t, keep, gaps, warnings
        As in :class:`Aligned`.
    support : dict of str to ndarray of bool
        Per series, which of ``t`` it covers (all of them unless ``drop_outside`` is False).
    """

    t: np.ndarray
    keep: np.ndarray
    gaps: tuple[dict, ...]
    warnings: tuple[str, ...]
    support: dict[str, np.ndarray]


def align_times(
    t_base: np.ndarray,
    series: list[Series],
    max_gap: float | None = None,
    source: str = "<memory>",
    drop_outside: bool = True,
) -> AlignedTimes:
    """The base times that every series covers, with the gaps and the warnings.

    Parameters are those of :func:`align_series`; only the times ``Series.t`` are used, so a
    streaming reader decides the time base of a whole log before it reads any value.
    """
    t_base = np.asarray(t_base, dtype=float)
    keep = np.ones(t_base.size, dtype=bool)
    warnings: list[str] = []
    gaps: list[dict] = []
    masks = {}
    for s in series:
        mask, g = support_mask(s.t, t_base, max_gap)
        masks[s.name] = mask
        for a, b in g:
            gaps.append({"stream": s.name, "start": float(a), "end": float(b)})
        if g.size:
            shown = ", ".join(f"{a:.3f}–{b:.3f} s" for a, b in g[:3])
            more = f" and {len(g) - 3} more" if len(g) > 3 else ""
            warnings.append(f"{source}: {s.name} has {len(g)} gap(s) longer than "
                            f"{_limit_text(s.t, max_gap)}: {shown}{more}")
        if drop_outside:
            outside = ~((t_base >= s.t[0]) & (t_base <= s.t[-1]))
            n_out = int(np.count_nonzero(outside & keep))
            n_gap = int(np.count_nonzero(~mask & ~outside & keep))
            if n_out:
                warnings.append(f"{source}: dropped {n_out} base sample(s) outside the time span "
                                f"of {s.name} ({s.t[0]:.3f}–{s.t[-1]:.3f} s); no extrapolation")
            if n_gap:
                warnings.append(f"{source}: dropped {n_gap} base sample(s) inside gaps of "
                                f"{s.name}")
            keep &= mask
    t = t_base[keep]
    support = {name: m[keep] for name, m in masks.items()}
    return AlignedTimes(t=t, keep=keep, gaps=tuple(gaps), warnings=tuple(warnings),
                        support=support)


def resample(s: Series, t: np.ndarray, support: np.ndarray | None = None
             ) -> tuple[dict[str, np.ndarray], dict[str, Rotation]]:
    """The vectors and rotations of ``s`` at the times ``t``.

    Parameters
    ----------
    s : Series
        It must cover every ``t`` (where ``support`` is True, when given).
    t : ndarray, shape (T,)
    support : ndarray of bool, optional
        Where ``s`` has data; the vectors are NaN elsewhere and no rotation is returned
        (extras).

    Returns
    -------
    vectors, rotations : dict

    Notes
    -----
    Linear interpolation and slerp at ``t`` use only the two samples around each time, so
    resampling any run of samples that brackets a part of ``t`` gives that part exactly: a
    streaming reader resamples a log window by window.
    """
    t = np.asarray(t, dtype=float)
    if s.t.shape == t.shape and np.array_equal(s.t, t):
        return ({k: np.asarray(v, dtype=float) for k, v in s.vectors.items()},
                dict(s.rotations))
    if support is None:
        return ({k: interpolate(s.t, v, t) for k, v in s.vectors.items()},
                {k: slerp(s.t, r, t) for k, r in s.rotations.items()})
    vals = {}
    for k, v in s.vectors.items():
        v = np.asarray(v, dtype=float)
        out = np.full((t.size,) + v.shape[1:], np.nan)
        out[support] = interpolate(s.t, v, t[support])
        vals[k] = out
    return vals, {}


def _limit_text(t: np.ndarray, max_gap: float | None) -> str:
    if max_gap is not None:
        return f"{max_gap:g} s"
    med = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    return f"{DEFAULT_GAP_PERIODS:g} periods ({DEFAULT_GAP_PERIODS * med:.3g} s)"


def timing_summary(t: np.ndarray, max_gap: float | None = None) -> dict:
    """``count``, ``rate_hz``, ``jitter_s``, time span and ``gaps`` of the times ``t`` (s).

    Notes
    -----
    The rate is the inverse of the median period, which one missing sample does not move;
    the jitter is the standard deviation of the periods once the gaps are removed.
    """
    t = np.asarray(t, dtype=float)
    out: dict = {"count": int(t.size)}
    if t.size == 0:
        return out
    out.update(t_start=float(t[0]), t_end=float(t[-1]), duration_s=float(t[-1] - t[0]))
    if t.size < 2:
        out.update(rate_hz=None, jitter_s=None, gaps=[], n_gaps=0)
        return out
    d = np.diff(t)
    med = float(np.median(d))
    gaps = find_gaps(t, max_gap)
    limit = DEFAULT_GAP_PERIODS * med if max_gap is None else max_gap
    inner = d[d <= limit]
    out.update(
        rate_hz=(1.0 / med) if med > 0 else None,
        jitter_s=float(np.std(inner)) if inner.size else None,
        gaps=[[float(a), float(b)] for a, b in gaps],
        n_gaps=int(gaps.shape[0]),
    )
    return out
