"""The figure of ``loadid excite``: the planned motion and its predicted standard errors."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from ..identifiability import DEFAULT_THRESHOLD
from ._style import AXIS_COLORS, SECOND_COLORS, new_figure, style

__all__ = ["excite_figure"]


def excite_figure(
    t: np.ndarray,
    angle: np.ndarray,
    displacement: np.ndarray,
    names: Sequence[str],
    relative_std: np.ndarray,
    reference_std: np.ndarray | None = None,
    reference_label: str = "reference motion",
    threshold: float = DEFAULT_THRESHOLD,
) -> Figure:
    """Three panels: angles, displacements, relative standard errors (log scale).

    Parameters
    ----------
    t : ndarray, shape (T,)
    angle : ndarray, shape (T, 3)
        Angle swept about each world axis (rad; drawn in degrees).
    displacement : ndarray, shape (T, 3)
        Displacement of the origin of {1} per world axis (m; drawn in mm).
    names : sequence of str
        Parameter names.
    relative_std : ndarray, shape (p,)
        The plan's predicted standard errors over the scales the estimator judges them
        against.
    reference_std : ndarray, shape (p,), optional
        The same for the reference motion; inf (unexcited) is drawn at the top of the axis.
    reference_label : str
    threshold : float
        The estimator's threshold, drawn dashed: above it a parameter is unobservable.
    """
    with style():
        fig, axes = new_figure(3, 1, height=7.0, sharex=False)
        ax_a, ax_d, ax_s = axes[:, 0]
        for j, axis in enumerate("xyz"):
            ax_a.plot(t, np.rad2deg(angle[:, j]), color=AXIS_COLORS[j], label=f"about {axis}")
            ax_d.plot(t, 1e3 * displacement[:, j], color=AXIS_COLORS[j], label=axis)
        ax_a.set(xlabel="t (s)", ylabel="angle (deg)", title="planned motion of {1}")
        ax_d.set(xlabel="t (s)", ylabel="displacement (mm)")
        ax_a.legend(loc="upper right", ncol=3)
        ax_d.legend(loc="upper right", ncol=3)
        x = np.arange(len(names))
        width = 0.4
        plan = np.asarray(relative_std, dtype=float)
        values = [plan] if reference_std is None else [plan, np.asarray(reference_std, float)]
        finite = np.concatenate([v[np.isfinite(v)] for v in values])
        top = float(np.max(finite)) * 3 if finite.size else 10.0
        ax_s.bar(x - (width / 2 if reference_std is not None else 0), np.minimum(plan, top),
                 width, color=AXIS_COLORS[0], label="plan")
        if reference_std is not None:
            ref = np.asarray(reference_std, dtype=float)
            ax_s.bar(x + width / 2, np.where(np.isfinite(ref), ref, top), width,
                     color=SECOND_COLORS[0], label=reference_label)
        ax_s.axhline(threshold, color="black", linewidth=0.8, linestyle=(0, (5, 3)))
        ax_s.set_yscale("log")
        ax_s.set_xticks(x, list(names), rotation=60, ha="right", fontsize=7)
        ax_s.set(ylabel="std / judging scale",
                 title=f"predicted standard errors (above {threshold:g}: unobservable)")
        ax_s.legend(loc="upper left")
    return fig
