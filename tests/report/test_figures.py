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


def _legend_is_above_the_data(fig):
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is None:
            continue
        assert leg.get_window_extent(renderer).y0 >= ax.get_window_extent(renderer).y1 - 1


def test_pe_figure_is_linear_over_less_than_a_decade_and_keeps_legends_off_the_data():
    t = np.arange(0.5, 10, 1.0)
    lam = np.linspace(1e-3, 3e-3, t.size)  # a factor 3: a log axis would show nothing more
    o = np.linspace(1.2, 1.7, t.size)
    fig = F.pe_figure(t, lam, o, [], threshold=2e-3, window=1.0)
    assert [ax.get_yscale() for ax in fig.axes] == ["linear", "linear"]
    _legend_is_above_the_data(fig)
    # a threshold four decades below the data needs the log axis again
    fig = F.pe_figure(t, lam, o, [], threshold=1e-7, window=1.0)
    assert [ax.get_yscale() for ax in fig.axes] == ["log", "linear"]
    assert fig.axes[1].get_ylabel() == "$O$ (raw SI units)"


def test_every_figure_labels_its_axes_with_units(rng):
    t = np.linspace(0, 10, 200)
    figs = [
        F.time_series_figure([_panel(t, 3 + 0.01 * rng.normal(size=t.size),
                                     np.full(t.size, 0.01), truth=3.0)]),
        F.excitation_figure(t, rng.normal(size=(t.size, 3)), rng.normal(size=(t.size, 3)),
                            "arm1"),
        F.pe_figure(t, np.full(t.size, 1e-3), np.full(t.size, 1.5), [], threshold=1e-4),
        F.tracking_figure([("run", t, np.zeros((t.size, 3)), np.ones((t.size, 3)))]),
    ]
    for fig in figs:
        for ax in fig.axes:
            label = ax.get_ylabel()
            assert "(" in label and label.endswith(")"), label
        assert fig.axes[-1].get_xlabel() == "time $t$ (s)"
        _legend_is_above_the_data(fig)
    # the truth is dashed and the ±2σ band is drawn
    ax = figs[0].axes[0]
    assert any(ln.get_linestyle() == "--" for ln in ax.get_lines())
    assert ax.collections  # the fill_between band
