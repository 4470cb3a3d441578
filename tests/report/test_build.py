"""The library face of the report: sections present or left out, and said so."""

from __future__ import annotations

import numpy as np

from loadid_cli.report import ReportSettings, build_report
from loadid_cli.report import build as B


def test_missing_pieces_are_left_out_and_listed(logs, monkeypatch):
    _, _, rec, _ = logs["static"]
    real = B._optional
    monkeypatch.setattr(B, "_optional", lambda name: None if name in (
        "..observability", "..estimators.recursive") else real(name))
    rep = build_report(rec)
    omitted = rep.results["report"]["omitted"]
    assert {"observability", "rls", "tracking"} <= set(omitted)
    assert "observability" not in rep.results["report"]
    assert 'id="observability"' not in rep.html and 'id="convergence"' not in rep.html
    assert 'id="omitted"' in rep.html
    for reason in omitted.values():
        assert reason in rep.html.replace("&#x27;", "'")
    assert {f.stem for f in rep.figures} == {"data_excitation"}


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


def test_every_table_number_comes_from_the_results(logs):
    _, _, rec, truth = logs["dynamic"]
    rep = build_report(rec, truth=truth)
    rows = {r["key"]: r for r in rep.results["report"]["estimates"]["rows"]}
    assert rows["mass"]["value"] == rep.results["mass"]
    np.testing.assert_allclose([rows[f"com_{a}"]["value"] for a in "xyz"], rep.results["com"])
    assert rows["I_xy"]["value"] == rep.results["inertia_com"][0][1]
    assert rows["lumped/t_z"]["std"] == rep.results["std"]["offsets"]["lumped"][5]


def test_a_report_is_reproducible_byte_for_byte(logs):
    # committed reports must diff cleanly when regenerated: no dates, no random SVG ids
    _, _, rec, _ = logs["static"]
    a, b = build_report(rec), build_report(rec)
    assert a.html == b.html and a.results == b.results
    assert [f.files for f in a.figures] == [f.files for f in b.figures]
