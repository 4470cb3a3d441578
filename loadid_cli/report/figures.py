"""The figures of a report, as in chapter 2.3 of the report (figures 2.4–2.6, 2.8–2.12).

Every function takes plain arrays and returns a :class:`matplotlib.figure.Figure` drawn in the
style of :mod:`loadid_cli.report._style`: axis labels with units, a legend, true values dashed,
the ±2σ band shaded, and the boundaries of the sequences marked.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ._style import AXIS_COLORS, BAND_ALPHA, TRUE_STYLE, new_figure, style

__all__ = [
    "Line",
    "Panel",
    "Boundary",
    "time_series_figure",
    "excitation_figure",
    "pe_figure",
    "tracking_figure",
    "legend_above",
    "LOG_AXIS_MIN_RATIO",
]


_BAND_POINTS = 300


@dataclass(frozen=True)
class Line:
    """One estimated quantity over time.

    Attributes
    ----------
    label : str
        Legend label (mathtext allowed).
    t, value : ndarray, shape (T,)
    std : ndarray, shape (T,), optional
        Standard deviation; the band ``value ± 2 std`` is shaded.
    truth : float, optional
        The true value, drawn dashed in the same colour.
    color : str
    """

    label: str
    t: np.ndarray
    value: np.ndarray
    std: np.ndarray | None = None
    truth: float | None = None
    color: str = AXIS_COLORS[0]
    linestyle: str = "-"


@dataclass(frozen=True)
class Panel:
    """One axes: its y label (with units) and its lines."""

    ylabel: str
    lines: tuple[Line, ...]
    title: str | None = None
    log: bool = False


@dataclass(frozen=True)
class Boundary:
    """A sequence: its name and its span (s)."""

    name: str
    start: float
    end: float
    extra: dict = field(default_factory=dict)


def _robust_limits(panel: Panel, boundaries: Sequence[Boundary]) -> tuple[float, float] | None:
    """y limits that show the converged estimates, not the first samples' transient.

    The first 10 % of each sequence (and of the whole series without sequences) is left out
    of the range, as are the ±2σ bands; the true values are always inside.
    """
    vals: list[np.ndarray] = []
    for ln in panel.lines:
        t, v = np.asarray(ln.t, float), np.asarray(ln.value, float)
        if not t.size:
            continue
        spans = [(b.start, b.end) for b in boundaries] or [(t[0], t[-1])]
        keep = np.zeros(t.shape, bool)
        tail = np.zeros(t.shape, bool)
        for a, b in spans:
            a, b = max(a, t[0]), min(b, t[-1])
            if b > a:
                keep |= (t >= a + 0.1 * (b - a)) & (t <= b)
                tail |= (t >= a + 0.5 * (b - a)) & (t <= b)
        sel = v[keep & np.isfinite(v)]
        if sel.size:
            vals.append(np.percentile(sel, [0.5, 99.5]))
        if ln.std is not None:
            # the converged ±2σ band stays visible: the line is read against it
            s = np.asarray(ln.std, float)
            ok = tail & np.isfinite(s) & np.isfinite(v)
            if np.any(ok):
                half = 2.0 * float(np.median(s[ok]))
                mid = float(np.median(v[ok]))
                if np.isfinite(half) and half < 10 * (np.ptp(sel) if sel.size else 1.0) + 1e-12:
                    vals.append(np.array([mid - half, mid + half]))
        if ln.truth is not None and np.isfinite(ln.truth):
            vals.append(np.array([ln.truth, ln.truth]))
    if not vals:
        return None
    lo = min(float(v[0]) for v in vals)
    hi = max(float(v[1]) for v in vals)
    span = hi - lo
    pad = 0.12 * span if span > 0 else max(0.05 * abs(hi), 1e-3)
    return lo - pad, hi + pad


def _mark_boundaries(axes, boundaries: Sequence[Boundary], resets: Sequence[float]) -> None:
    for k, b in enumerate(boundaries):
        for ax in axes:
            if k > 0 or len(boundaries) > 1:
                ax.axvline(b.start, color="0.45", linestyle="-", linewidth=0.9, zorder=1)
        top = axes[0]
        top.annotate(b.name, xy=(b.start, 1.0), xycoords=("data", "axes fraction"),
                     xytext=(3, -2), textcoords="offset points", va="top", ha="left",
                     fontsize=7.5, color="0.25", style="italic")
    for r in resets:
        for ax in axes:
            ax.axvline(r, color="#ff7f0e", linestyle="-.", linewidth=0.9, zorder=1)


def legend_above(ax, handles=None, ncol: int = 3) -> None:
    """The legend in one row above the axes, right-aligned: never on the data."""
    kw = {} if handles is None else {"handles": handles}
    ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=ncol, frameon=False,
              borderaxespad=0.1, handlelength=1.6, columnspacing=1.0, **kw)


def _draw_line(ax, ln: Line) -> tuple[bool, bool, bool]:
    """One estimate with its ±2σ band and its true value; (truth, band, dotted) drawn."""
    t = np.asarray(ln.t, float)
    v = np.asarray(ln.value, float)
    ax.plot(t, v, color=ln.color, linestyle=ln.linestyle, label=ln.label, zorder=3)
    band = False
    if ln.std is not None:
        s = np.asarray(ln.std, float)
        ok = np.isfinite(s) & np.isfinite(v)
        if np.any(ok):
            # bands are polygons, which matplotlib does not simplify: thin them
            k = max(1, int(np.ceil(t.size / _BAND_POINTS)))
            ax.fill_between(t[::k], (v - 2 * s)[::k], (v + 2 * s)[::k], where=ok[::k],
                            color=ln.color, alpha=BAND_ALPHA, linewidth=0, zorder=2)
            band = True
    truth = ln.truth is not None and bool(np.isfinite(ln.truth))
    if truth:
        ax.axhline(ln.truth, color=ln.color, zorder=2.5, **TRUE_STYLE)
    return truth, band, ln.linestyle == ":"


def _notes(has: dict[str, bool], boundaries: Sequence[Boundary], resets) -> list[str]:
    notes = []
    if has["truth"]:
        notes.append("dashed: true value")
    if has["band"]:
        notes.append("shaded: ±2σ")
    if has["dotted"]:
        notes.append("dotted line: unobservable on that run (no band)")
    if boundaries and len(boundaries) > 1:
        notes.append("grey line: start of a sequence")
    if resets:
        notes.append("dash-dot: covariance reset")
    return notes


def time_series_figure(
    panels: Sequence[Panel],
    *,
    boundaries: Sequence[Boundary] = (),
    resets: Sequence[float] = (),
    xlabel: str = "time $t$ (s)",
    height_per_panel: float = 2.1,
) -> Figure:
    """Estimates against time, one panel per group of quantities (figures 2.4, 2.5, 2.8–2.12).

    Parameters
    ----------
    panels : sequence of Panel
    boundaries : sequence of Boundary
        Sequences identified separately; each start is marked by a grey line and its name.
    resets : sequence of float
        Times of covariance resets (dash-dotted orange lines).

    Notes
    -----
    The legend of each panel sits above it, off the data; the figure's footnote says which
    line styles mean what (true value dashed, ±2σ shaded, unobservable dotted).
    """
    has = {"truth": False, "band": False, "dotted": False}
    with style():
        fig, axes = new_figure(len(panels), 1, height=0.4 + height_per_panel * len(panels))
        axes = axes[:, 0]
        for ax, panel in zip(axes, panels, strict=True):
            for ln in panel.lines:
                for key, drawn in zip(("truth", "band", "dotted"), _draw_line(ax, ln),
                                      strict=True):
                    has[key] |= drawn
            if panel.log:
                ax.set_yscale("log")
            else:
                lim = _robust_limits(panel, boundaries)
                if lim is not None:
                    ax.set_ylim(*lim)
            ax.set_ylabel(panel.ylabel)
            if panel.title:
                ax.set_title(panel.title, loc="left")
            # solid proxies: a line dotted on one run keeps its plain legend entry
            handles = [Line2D([], [], color=ln.color, label=ln.label) for ln in panel.lines
                       if not ln.label.startswith("_")]
            if handles:
                legend_above(ax, handles, ncol=min(len(handles), 3))
        _mark_boundaries(axes, boundaries, resets)
        axes[-1].set_xlabel(xlabel)
        notes = _notes(has, boundaries, resets)
        if notes:
            fig.supxlabel(" · ".join(notes), fontsize=7.5, color="0.3")
    return fig


def excitation_figure(t: np.ndarray, angular_velocity: np.ndarray, force: np.ndarray,
                      reference: str, boundaries: Sequence[Boundary] = ()) -> Figure:
    """The reference sensor's angular velocity (world axes) and force (its axes) over time."""
    with style():
        fig, axes = new_figure(2, 1, height=3.8)
        ax0, ax1 = axes[:, 0]
        for k, axis in enumerate("xyz"):
            ax0.plot(t, angular_velocity[:, k], color=AXIS_COLORS[k], label=rf"$\omega_{axis}$")
            ax1.plot(t, force[:, k], color=AXIS_COLORS[k], label=rf"$f_{axis}$")
        ax0.set_ylabel(r"$\omega$ (rad/s)")
        ax0.set_title(f"angular velocity of {reference} (world axes)", loc="left")
        ax1.set_ylabel("force (N)")
        ax1.set_title(f"force of {reference} on the load ({reference} axes)", loc="left")
        ax1.set_xlabel("time $t$ (s)")
        for ax in (ax0, ax1):
            legend_above(ax)
        _mark_boundaries([ax0, ax1], boundaries, ())
    return fig


#: A positive series spanning less than this ratio is drawn on a linear axis.
LOG_AXIS_MIN_RATIO = 10.0


def _log_axis(*series: np.ndarray) -> bool:
    """Whether positive values span a decade or more (and so need a log axis)."""
    vals = np.concatenate([np.ravel(np.asarray(y, float)) for y in series])
    vals = vals[np.isfinite(vals)]
    if not vals.size or np.any(vals <= 0):
        # a zero (a rank-deficient window) has no place on a log axis, but the others span
        # many decades: keep the log axis and leave the zeros to the grey shading
        return bool(vals.size and np.any(vals > 0))
    return float(vals.max() / vals.min()) >= LOG_AXIS_MIN_RATIO


def pe_figure(t: np.ndarray, min_eig: np.ndarray, index_o: np.ndarray | None,
              unexciting: Sequence[tuple[float, float]], *, threshold: float | None = None,
              window: float | None = None, boundaries: Sequence[Boundary] = ()) -> Figure:
    """Persistent excitation over time (2.17): λ_min of the windowed information, and O.

    Parameters
    ----------
    t : ndarray
        Start (or centre) time of every window.
    min_eig : ndarray
        Smallest eigenvalue of ``Σ φᵀφ`` over the window divided by its number of samples
        (column-equilibrated, unit-free).
    index_o : ndarray, optional
        The observability index O of every window (2.23).
    unexciting : sequence of (start, end)
        Stretches judged not exciting, shaded.
    threshold : float, optional
        Level below which a window is not exciting, drawn dashed.

    Notes
    -----
    Each panel is on a log axis only when its values (with the threshold) span a decade or
    more (:data:`LOG_AXIS_MIN_RATIO`); over a narrower range a log axis shows no more than a
    linear one and its ticks are harder to read.
    """
    n = 2 if index_o is not None else 1
    with style():
        fig, axes = new_figure(n, 1, height=0.6 + 1.95 * n)
        axes = axes[:, 0]
        wtxt = f", {window:g} s windows" if window else ""
        series = [(min_eig, r"$\lambda_{\min}(\sum \phi^T\phi)\,/\,M$", "C0",
                   r"$\lambda_{\min}/M$ (unit-free)", threshold)]
        if index_o is not None:
            series.append((index_o, "$O$", "C4", "$O$ (raw SI units)", None))
        for ax, (y, lab, col, ylab, level) in zip(axes, series, strict=True):
            y = np.asarray(y, float)
            extra = [np.array([level])] if level is not None and level > 0 else []
            log = _log_axis(y, *extra)
            ax.plot(t, np.where(y > 0, y, np.nan) if log else y, color=col, label=lab + wtxt,
                    marker=".", markersize=2.5)
            if log:
                ax.set_yscale("log")
            if level is not None and level > 0:
                ax.axhline(level, color="0.2", linestyle="--", linewidth=1.0, label="threshold")
            ax.set_ylabel(ylab)
            for a, b in unexciting:
                ax.axvspan(a, b, color="0.5", alpha=0.22, linewidth=0)
            legend_above(ax, ncol=2)
        notes = []
        if unexciting:
            notes.append("grey band: not persistently exciting")
        if boundaries and len(boundaries) > 1:
            notes.append("grey line: start of a sequence")
        if notes:
            fig.supxlabel(" · ".join(notes), fontsize=7.5, color="0.3")
        axes[-1].set_xlabel("time $t$ (s)")
        _mark_boundaries(list(axes), boundaries, ())
    return fig


def tracking_figure(runs: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray]]) -> Figure:
    """Desired against actual angular velocity of the object (figure 2.6).

    Parameters
    ----------
    runs : sequence of (title, t, omega_desired (T, 3), omega (T, 3))
        One column per run (with the estimator, with the nominal parameters, …).
    """
    with style():
        fig, axes = new_figure(3, len(runs), height=5.0, sharex="col", sharey="row")
        for col, (title, t, wd, w) in enumerate(runs):
            for k, axis in enumerate("xyz"):
                ax = axes[k, col]
                # the desired line on top: dashed, it stays visible where the two agree
                ax.plot(t, w[:, k], color=AXIS_COLORS[k], label="actual", zorder=2)
                ax.plot(t, wd[:, k], color="0.15", label="desired", zorder=3, **TRUE_STYLE)
                if col == 0:
                    ax.set_ylabel(rf"$\omega_{axis}$ (rad/s)")
            axes[0, col].set_title(title, loc="left")
            axes[-1, col].set_xlabel("time $t$ (s)")
        fig.legend(handles=[Line2D([], [], color="0.15", label="desired", **TRUE_STYLE),
                            *(Line2D([], [], color=c, label=f"actual $\\omega_{a}$")
                              for c, a in zip(AXIS_COLORS, "xyz", strict=True))],
                   loc="outside upper center", ncol=4)
    return fig
