"""One figure style for every plot of a report, drawn off-screen with matplotlib's Agg canvas.

No ``pyplot``: figures are :class:`matplotlib.figure.Figure` objects attached to a
:class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`, so nothing touches a display or
the global pyplot state, and a report can be built in a thread or a headless CI job.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from contextlib import contextmanager

import matplotlib as mpl
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

__all__ = [
    "AXIS_COLORS",
    "TRUE_STYLE",
    "BAND_ALPHA",
    "PNG_DPI",
    "FIG_WIDTH",
    "new_figure",
    "style",
    "figure_bytes",
    "encode_figure",
    "SECOND_COLORS",
]

#: x, y, z (and the three torque axes) share these colours in every figure.
AXIS_COLORS = ("#1f77b4", "#d62728", "#2ca02c")
#: Colours of a second series (RLS against batch, baseline log).
SECOND_COLORS = ("#7f7f7f", "#9467bd", "#8c564b")
TRUE_STYLE = {"linestyle": (0, (5, 3)), "linewidth": 1.3}
BAND_ALPHA = 0.18
#: PNG resolution: sharp at print size (a 6.5 in wide figure is 780 px) and small on disk.
PNG_DPI = 120
#: Width of a full-width figure in inches (the text width of an A4/letter page).
FIG_WIDTH = 6.5

_RC = {
    "font.size": 9.0,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "legend.fontsize": 7.5,
    "legend.framealpha": 0.85,
    "axes.grid": True,
    "axes.formatter.useoffset": False,  # 2.9995, not "+2.999" and 0.0005
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.2,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "svg.fonttype": "none",  # text stays text in the SVG: smaller and searchable
    "svg.hashsalt": "loadid",  # deterministic ids, so regenerated SVGs diff cleanly
    "path.simplify": True,
    "path.simplify_threshold": 0.3,  # pixels: invisible, and it keeps the SVGs small
}


@contextmanager
def style() -> Iterator[None]:
    """The report's rcParams, restored on exit."""
    with mpl.rc_context(_RC):
        yield


def new_figure(nrows: int = 1, ncols: int = 1, *, height: float = 3.0,
               width: float = FIG_WIDTH, sharex: bool | str = True, **kw):
    """A figure on an Agg canvas with a grid of axes.

    Returns
    -------
    fig : Figure
    axes : ndarray of Axes, shape (nrows, ncols)
    """
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False, **kw)
    return fig, axes


def figure_bytes(fig: Figure, fmt: str) -> bytes:
    """The figure encoded as ``png`` or ``svg``.

    PNGs are reduced to a 256-colour palette (Pillow, matplotlib's own image library): line
    plots on white use few colours, so the file is about three times smaller and looks the
    same.
    """
    buf = io.BytesIO()
    with style():  # some settings (simplification, SVG text and ids) act when drawing
        if fmt == "svg":
            fig.savefig(buf, format="svg", metadata={"Date": None})
            return buf.getvalue()
        fig.savefig(buf, format="png", dpi=PNG_DPI, metadata={"Software": None},
                    facecolor="white")
    img = Image.open(io.BytesIO(buf.getvalue())).convert("RGB")
    pal = img.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    out = io.BytesIO()
    pal.save(out, format="PNG", optimize=True)
    return out.getvalue()


def encode_figure(fig: Figure, stem: str) -> dict[str, bytes]:
    """``{stem.png: bytes, stem.svg: bytes}``; the caller writes them (atomically)."""
    return {f"{stem}.png": figure_bytes(fig, "png"), f"{stem}.svg": figure_bytes(fig, "svg")}
