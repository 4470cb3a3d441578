"""The library face of the report: typed content, one fit per run, sections left out and said so."""

from __future__ import annotations

import numpy as np
import pytest

from loadid_cli._fmt import format_value
from loadid_cli.estimators import batch as batch_mod
from loadid_cli.estimators import recursive as recursive_mod
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.report import ReportSettings, build_report
from loadid_cli.report.content import ReportContent, estimate_rows

# every test builds a whole report (seconds each: the figures are rendered)
pytestmark = pytest.mark.slow


def test_a_log_without_tracking_columns_says_so(logs):
    _, _, rec, _ = logs["static"]
    rep = build_report(rec)
    assert isinstance(rep.content, ReportContent)
    omitted = rep.results["report"]["omitted"]
    assert set(omitted) == {"tracking"}
    assert "tracking" not in rep.results["report"] and 'id="tracking"' not in rep.html
    assert 'id="omitted"' in rep.html and omitted["tracking"] in rep.html
    assert {"observability", "rls"} <= set(rep.results["report"])
    assert "tracking" not in {f.stem for f in rep.figures}


def test_every_fit_is_made_once(logs, monkeypatch):
    # the batch fit of the log and of each sequence, and the RLS replay of each run, are made
    # once and handed on (observability, batch-against-RLS table, convergence figures)
    _, _, rec, truth = logs["mixed"]
    calls = {"fit": 0, "replay": 0}
    sizes = []
    depth = [0]  # a stacked fit may run a nested fit of its own: count the outer calls
    fit, replay = BatchLeastSquares.fit, recursive_mod.RecursiveLeastSquares.replay

    def counted_fit(self, problem):
        calls["fit"] += depth[0] == 0
        if depth[0] == 0:
            sizes.append(problem.n_samples)
        depth[0] += 1
        try:
            return fit(self, problem)
        finally:
            depth[0] -= 1

    def counted_replay(self, problem):
        calls["replay"] += 1
        return replay(self, problem)

    monkeypatch.setattr(batch_mod.BatchLeastSquares, "fit", counted_fit)
    monkeypatch.setattr(recursive_mod.RecursiveLeastSquares, "replay", counted_replay)
    rep = build_report(rec, truth=truth, settings=ReportSettings(
        model="stacked", sequences=(("static", 0.0, 6.0), ("dynamic", 6.0, float("inf")))))
    # the log, its two sequences, and the validation section's fit without the held-out
    # blocks (a different set of samples)
    assert calls == {"fit": 4, "replay": 2}
    n = rep.results["n_samples"]
    assert sizes[0] == n and sizes[-1] == rep.results["report"]["validation"]["fit"]["n_samples"]
    assert sizes[-1] < n - rep.results["report"]["validation"]["n_samples"]
    assert set(rep.results["report"]["rls"]["runs"]) == {"static", "dynamic"}


def test_excitation_study_table(logs):
    _, _, rec, _ = logs["static"]
    rep = build_report(rec, settings=ReportSettings(
        study="excitation", study_options={"axes": ("world",), "duration": 4.0, "rate": 50.0}))
    study = rep.results["report"]["study"]
    o = {(c["case"], c["offsets"]): c["O"] for c in study["cells"]}
    # the shape of the report's table: O falls as axes are removed, 0 without rotation
    for off in (True, False):
        assert o[("xyz", off)] > o[("yz", off)] > o[("none", off)]
        assert o[("none", off)] == 0
    assert 'id="study"' in rep.html and "0.8335" in rep.html  # the report's own numbers


def test_table_rows_are_the_fit_by_a_second_formulation(logs):
    # the rows against an independent fit, converted by hand: c = mc/m and the inertia
    # about c by the parallel-axis theorem, I_c = I_o − m(|c|²1 − c cᵀ)
    _, _, rec, truth = logs["dynamic"]
    rep = build_report(rec, truth=truth)
    rows = {r["key"]: r for r in rep.results["report"]["estimates"]["rows"]}
    est = BatchLeastSquares().fit(make_problem(rec))
    th = dict(zip(est.parameter_names, est.theta, strict=True))
    m = th["m"]
    c = np.array([th[f"mc_{a}"] for a in "xyz"]) / m
    i_o = np.array([[th["I_xx"], th["I_xy"], th["I_xz"]],
                    [th["I_xy"], th["I_yy"], th["I_yz"]],
                    [th["I_xz"], th["I_yz"], th["I_zz"]]])
    i_c = i_o - m * (c @ c * np.eye(3) - np.outer(c, c))
    assert rows["mass"]["value"] == pytest.approx(m, rel=1e-12)
    np.testing.assert_allclose([rows[f"com_{a}"]["value"] for a in "xyz"], c, rtol=1e-10)
    for (i, j), lab in (((0, 1), "xy"), ((1, 2), "yz"), ((2, 2), "zz")):
        assert rows[f"I_{lab}"]["value"] == pytest.approx(i_c[i, j], rel=1e-8, abs=1e-12)
    k = est.parameter_names.index("lumped/t_z")
    assert rows["lumped/t_z"]["std"] == pytest.approx(np.sqrt(est.covariance[k, k]), rel=1e-10)
    # and the page prints what the rows hold
    for key in ("mass", "com_x", "lumped/t_z"):
        value, std = format_value(rows[key]["value"], rows[key]["std"]).split(" ± ")
        # the cell breaks before its ± on a narrow page (html._cell)
        assert f"<span>{value}</span> <span>± {std}</span>" in rep.html
    # the typed rows and the JSON rows are one conversion
    assert [r.key for r in estimate_rows(rep.content.estimate.estimate)] == list(rows)


def test_unobservable_rows_are_null_not_numbers(logs):
    _, _, rec, _ = logs["static"]
    rep = build_report(rec)
    rows = {r["key"]: r for r in rep.results["report"]["estimates"]["rows"]}
    unobs = set(rep.results["unobservable"])
    assert "I_xx" in unobs
    assert rows["I_xx"]["std"] is None
    assert rep.results["report"]["urdf"]["file"] is None


def test_a_report_is_reproducible_byte_for_byte(logs):
    # committed reports must diff cleanly when regenerated: no dates, no random SVG ids
    _, _, rec, _ = logs["static"]
    a, b = build_report(rec), build_report(rec)
    assert a.html == b.html and a.results == b.results
    assert [f.files for f in a.figures] == [f.files for f in b.figures]


def test_figures_have_alt_text_and_thesis_numbers(logs):
    _, _, rec, truth = logs["mixed"]
    rep = build_report(rec, truth=truth, settings=ReportSettings(
        model="stacked", sequences=(("static", 0.0, 6.0), ("dynamic", 6.0, float("inf")))))
    thesis = {f.stem: f.thesis for f in rep.figures}
    assert thesis["convergence_mass_com"] == "2.8–2.9"
    assert thesis["convergence_inertia"] == "2.10"
    assert (thesis["convergence_offsets_arm1"], thesis["convergence_offsets_arm2"]) == (
        "2.11", "2.12")
    for f in rep.figures:
        assert len(f.alt) > 40 and f'alt="{f.alt}"' in rep.html.replace("&#x27;", "'")
    assert "Figure 3 (thesis figures 2.8–2.9)" in rep.html
    # the numbers in the page's order are the thesis's order
    numbers = [f.thesis for f in rep.figures if f.thesis]
    assert numbers == sorted(numbers, key=lambda n: tuple(int(x) for x in n.split("–")[0]
                                                          .split(".")))
