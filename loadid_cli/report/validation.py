"""The report's validation section: measured against predicted wrench on held-out samples.

Self-contained: :func:`validation_section` takes a :class:`~loadid_cli.validate.Validation`
(from ``loadid validate`` or ``estimate --holdout``) and returns the numbers for
``results.json``, two figures (measured and predicted wrench per axis; the residual with the
noise band) and an HTML fragment that embeds them.
"""

from __future__ import annotations

import base64
import html
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..validate import Validation
from ._style import AXIS_COLORS, BAND_ALPHA, SECOND_COLORS, encode_figure, new_figure, style

__all__ = ["CAPTIONS", "ValidationSection", "validation_section", "wrench_figure",
           "residual_figure"]

_UNITS = {"f": "N", "t": "N·m"}
#: Figure captions by file stem.
CAPTIONS = {
    "validation_wrench": "Measured (solid) and predicted (dashed) wrench on the held-out samples",
    "validation_residual": "Residual on the held-out samples, with the ±2σ band of the noise "
                           "level",
}


def _with_breaks(t: np.ndarray, *ys: np.ndarray) -> tuple[np.ndarray, ...]:
    """Insert NaN rows where the samples jump (held-out blocks are drawn apart)."""
    if t.size < 3:
        return (t, *ys)
    dt = np.median(np.diff(t))
    cut = np.flatnonzero(np.diff(t) > 5 * dt) + 1
    t2 = np.insert(t.astype(float), cut, np.nan)
    return (t2, *(np.insert(y.astype(float), cut, np.nan, axis=0) for y in ys))


def _columns(v: Validation, columns: slice | None) -> list[int]:
    """The output columns drawn: ``columns`` of the outputs, at most 6 (default the first)."""
    return list(range(len(v.outputs)))[columns or slice(None)][:6]


def _axes_grid(n: int, height: float):
    fig, axes = new_figure(n // 2 if n > 1 else 1, 2 if n > 1 else 1, height=height)
    return fig, axes.ravel()


def _legend(fig: Figure, ax) -> None:
    """One legend for all panels, above them, off the data."""
    fig.legend(*ax.get_legend_handles_labels(), loc="outside upper center", ncol=2,
               frameon=False)


def wrench_figure(v: Validation, columns: slice | None = None) -> Figure:
    """Measured and predicted wrench on the compared samples, one panel per axis.

    ``columns`` picks the outputs drawn (at most 6; default the first 6), e.g. one sensor's
    axes of a stacked validation.
    """
    with style():
        cols = _columns(v, columns)
        fig, axes = _axes_grid(len(cols), 5.2)
        t, meas, pred = _with_breaks(v.t, v.measured, v.predicted)
        for j, k in enumerate(cols):
            ax = axes[j]
            name = v.outputs[k]
            ax.plot(t, meas[:, k], color=AXIS_COLORS[k % 3], linewidth=0.8, label="measured")
            ax.plot(t, pred[:, k], color=SECOND_COLORS[0], linewidth=1.0, linestyle="--",
                    label="predicted")
            unit = _UNITS.get(name.rsplit(".", 1)[-1][0], "")
            ax.set_ylabel(f"{name} ({unit})")
        for ax in axes[-2:]:
            ax.set_xlabel("t (s)")
        _legend(fig, axes[0])
    return fig


def residual_figure(v: Validation, columns: slice | None = None) -> Figure:
    """Residual (measured − predicted) per axis, with the ±2σ band of the noise level.

    ``columns`` as for :func:`wrench_figure`.
    """
    with style():
        cols = _columns(v, columns)
        fig, axes = _axes_grid(len(cols), 5.2)
        t, resid = _with_breaks(v.t, v.measured - v.predicted)
        for j, k in enumerate(cols):
            ax = axes[j]
            sd = float(v.noise_std[k])
            ax.axhspan(-2 * sd, 2 * sd, color=AXIS_COLORS[k % 3], alpha=BAND_ALPHA,
                       label="±2σ noise")
            ax.plot(t, resid[:, k], color=AXIS_COLORS[k % 3], linewidth=0.7, label="residual")
            name = v.outputs[k]
            unit = _UNITS.get(name.rsplit(".", 1)[-1][0], "")
            ax.set_ylabel(f"{name} ({unit})")
            ax.set_title(f"ratio {v.ratio[k]:.2f}, motion R² {v.motion_r2[k]:.2f}", loc="right")
        for ax in axes[-2:]:
            ax.set_xlabel("t (s)")
        _legend(fig, axes[0])
    return fig


@dataclass(frozen=True)
class ValidationSection:
    """The validation section of a report.

    Attributes
    ----------
    results : dict
        :meth:`Validation.to_dict`, for ``results.json`` (e.g. under ``report.validation``).
    figures : dict of str to Figure
        ``validation_wrench`` and ``validation_residual``.
    title : str
    """

    results: dict[str, Any]
    figures: dict[str, Figure]
    title: str = "Validation on held-out samples"

    def files(self) -> dict[str, bytes]:
        """PNG and SVG of every figure, ``{name: bytes}`` for ``figures/`` (write atomically)."""
        out: dict[str, bytes] = {}
        for stem, fig in self.figures.items():
            out.update(encode_figure(fig, stem))
        return out

    def html(self, first_figure: int = 1, files: dict[str, bytes] | None = None, *,
             heading: bool = True, figures: bool = True) -> str:
        """The section as HTML: a per-axis table and the two figures (PNG embedded).

        Parameters
        ----------
        first_figure : int
            Number of the first figure, to continue the report's numbering.
        files : dict, optional
            The output of :meth:`files`, when already encoded.
        heading : bool
            Wrap in ``<section id="validation">`` with an ``<h2>``; False for a page that
            numbers its own headings.
        figures : bool
            Embed the figures; False for a page that renders them itself (see
            :data:`CAPTIONS`).
        """
        if figures and files is None:
            files = self.files()
        r = self.results
        e = html.escape
        a, b = r["t_span"]
        rows = []
        for name, rms in r["residual_rms"].items():
            ve = r["variance_explained"][name]
            rows.append(
                f"<tr><td>{e(name)}</td><td class=\"num\">{rms:.4g}</td>"
                f"<td class=\"num\">{r['noise_std'][name]:.4g}</td>"
                f"<td class=\"num\">{r['ratio'][name]:.2f}</td>"
                f"<td class=\"num\">{'—' if ve is None or not np.isfinite(ve) else f'{ve:.5f}'}"
                f"</td><td class=\"num\">{r['motion_r2'][name]:.3f}</td></tr>")
        verdict = ("<p>No misfit: every ratio is at most "
                   f"{r['ratio_limit']:g} and no residual follows the motion.</p>"
                   if not r["flags"] else
                   "<p><b>Misfit:</b></p><ul>" + "".join(f"<li>{e(f)}</li>" for f in r["flags"])
                   + "</ul>")
        out = [f"<section id=\"validation\"><h2>{e(self.title)}</h2>" if heading else "",
               f"<p>The wrench predicted from the estimate on {r['n_samples']} samples "
               f"({a:g} to {b:g} s) that the fit did not use ({e(r['model'])} model), against "
               "the measurement. The ratio is the residual RMS over the noise level (third "
               "differences of the measurement); near 1 when only noise is left. Motion R² is "
               "the share of the residual variance explained by the kinematic signals.</p>",
               '<div class="table-wrap"><table><caption>Held-out residuals</caption><thead><tr>'
               "<th>axis</th><th>residual RMS</th><th>noise std</th><th>ratio</th>"
               "<th>variance explained</th><th>motion R²</th></tr></thead><tbody>",
               *rows, "</tbody></table></div>", verdict]
        for k, stem in enumerate(self.figures if figures else ()):
            png = files[f"{stem}.png"]
            width, height = struct.unpack(">II", png[16:24])
            data = base64.b64encode(png).decode("ascii")
            cap = CAPTIONS.get(stem, stem)
            out.append(f'<figure id="fig-{e(stem)}"><img src="data:image/png;base64,{data}" '
                       f'width="{width}" height="{height}" alt="{e(cap)}"><figcaption><b>Figure '
                       f"{first_figure + k}: {e(cap)}.</b> "
                       f'<span class="mute">(<a href="figures/{e(stem)}.png">PNG</a> · '
                       f'<a href="figures/{e(stem)}.svg">SVG</a>)</span></figcaption></figure>')
        if heading:
            out.append("</section>")
        return "".join(out)


def validation_section(v: Validation) -> ValidationSection:
    """Build the report's validation section from a held-out :class:`Validation`."""
    return ValidationSection(results=v.to_dict(),
                             figures={"validation_wrench": wrench_figure(v),
                                      "validation_residual": residual_figure(v)})
