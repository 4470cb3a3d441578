"""Figures: drawn off-screen, labelled, limits that show the converged estimates."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from loadid_cli.report import figures as F
from loadid_cli.report._style import FIG_WIDTH, PNG_DPI, figure_bytes


def _panel(t, v, std=None, truth=None):
    return F.Panel("mass $m$ (kg)", (F.Line("$m$", t, v, std, truth),))


def test_limits_skip_the_transient_but_keep_the_truth(rng):
    t = np.linspace(0, 10, 500)
    v = 3.0 + 0.01 * rng.normal(size=t.size)
    v[:20] = 1e3  # the first samples of a diffuse start
    fig = F.time_series_figure([_panel(t, v, np.full(t.size, 0.01), truth=2.9)])
    lo, hi = fig.axes[0].get_ylim()
    assert lo < 2.9 < 3.0 < hi < 10.0
    assert fig.axes[0].get_ylabel() == "mass $m$ (kg)"
    assert fig.axes[0].get_xlabel() == "time $t$ (s)"
    assert fig.axes[0].get_legend() is not None


def test_boundaries_and_unobservable_runs_are_explained(rng):
    t = np.linspace(0, 10, 200)
    lines = (F.Line("$m$", t[:100], np.full(100, 1.0), None, None, linestyle=":"),
             F.Line("_nolegend_", t[100:], np.full(100, 2.0), np.full(100, 0.1)))
    fig = F.time_series_figure([F.Panel("m (kg)", lines)],
                               boundaries=[F.Boundary("static", 0, 5), F.Boundary("dyn", 5, 10)])
    texts = [x.get_text() for x in fig.axes[0].texts]
    assert texts == ["static", "dyn"]
    note = fig.get_supxlabel()
    assert "unobservable" in note and "sequence" in note and "±2σ" in note
    # one legend entry per quantity, solid even if its first run is dotted
    (handle,) = fig.axes[0].get_legend().legend_handles
    assert handle.get_linestyle() == "-"


def test_png_is_print_size_and_paletted():
    t = np.linspace(0, 1, 50)
    fig = F.time_series_figure([_panel(t, t)])
    png = Image.open(io.BytesIO(figure_bytes(fig, "png")))
    assert png.mode == "P"
    assert png.size[0] == round(FIG_WIDTH * PNG_DPI)
    svg = figure_bytes(fig, "svg").decode()
    assert svg.lstrip().startswith("<?xml") and "mass" in svg


def test_pe_figure_shades_the_unexciting_stretch():
    t = np.arange(0.5, 10, 1.0)
    lam = np.where(t < 5, 1e-12, 1e-3)
    fig = F.pe_figure(t, lam, lam * 10, [(0.0, 5.0)], threshold=1e-6, window=1.0)
    shaded = [p for p in fig.axes[0].patches]
    assert len(shaded) == 1
    assert fig.axes[0].get_yscale() == "log"
    assert "not persistently exciting" in fig.get_supxlabel()
