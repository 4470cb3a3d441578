"""The validation section of `loadid report --holdout`: the numbers of `estimate --holdout`."""

from __future__ import annotations

import html
import json
import re

import pytest
from click.testing import CliRunner

from loadid_cli.cli import main
from loadid_cli.report import ReportSettings, build_report

PER_AXIS = ("residual_rms", "noise_std", "ratio", "variance_explained", "motion_r2")


def _invoke(args):
    r = CliRunner().invoke(main, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    return r


@pytest.fixture(scope="module")
def held_report(logs, tmp_path_factory):
    log, truth, _, _ = logs["dynamic"]
    out = tmp_path_factory.mktemp("validation") / "rep"
    _invoke(["report", log, "--truth", truth, "--holdout", "0.25", "-o", out, "--quiet"])
    return log, out, json.loads((out / "results.json").read_text())


@pytest.mark.slow
def test_the_section_has_the_numbers_of_estimate_holdout(held_report):
    log, _, res = held_report
    est = json.loads(_invoke(["estimate", log, "--holdout", "0.25", "--json"]).stdout)
    want, got = est["holdout"], res["report"]["validation"]
    assert got["fraction"] == want["fraction"] == 0.25 and got["blocks"] == want["blocks"]
    assert got["n_samples"] == want["n_samples"] and got["t_span"] == want["t_span"]
    for key in PER_AXIS:
        assert list(got[key]) == list(want[key]) == [f"net.{a}" for a in
                                                      ("fx", "fy", "fz", "tx", "ty", "tz")]
        for axis, value in want[key].items():
            assert got[key][axis] == pytest.approx(value, rel=1e-12), (key, axis)
    assert got["flags"] == want["flags"] and got["ok"] == want["ok"]
    # the fit it checks is estimate --holdout's (fitted without the held-out blocks) ...
    rows = {r["key"]: r for r in got["fit"]["rows"]}
    assert got["fit"]["n_samples"] == est["n_samples"]
    assert rows["mass"]["value"] == pytest.approx(est["mass"], rel=1e-12)
    # ... while the report's own estimate uses every sample
    assert res["n_samples"] > got["fit"]["n_samples"] + got["n_samples"]
    full = json.loads(_invoke(["estimate", log, "--json"]).stdout)
    assert res["mass"] == pytest.approx(full["mass"], rel=1e-12)
    # the held-out blocks are contiguous stretches inside the compared span
    blocks = got["held_out"]
    assert len(blocks) == got["blocks"]
    assert blocks[0][0] == got["t_span"][0] and blocks[-1][1] == got["t_span"][1]
    assert all(a < b for a, b in blocks)


@pytest.mark.slow
def test_the_page_shows_the_table_and_numbered_figures(held_report):
    _, out, res = held_report
    page = (out / "index.html").read_text()
    v = res["report"]["validation"]
    assert '<h2 id="validation">' in page and "Held-out residual per axis" in page
    for axis, ratio in v["ratio"].items():
        assert f"<code>{axis}</code>" in page and f"{ratio:.2f}" in page
    figs = [f for f in res["report"]["figures"] if f["section"] == "validation"]
    assert [f["stem"] for f in figs] == ["validation_wrench", "validation_residual"]
    numbers = [int(n) for n in re.findall(r"<b>Figure (\d+)", page)]
    assert numbers == list(range(1, len(res["report"]["figures"]) + 1))
    for f in figs:
        for name in f["files"]:
            assert (out / name).stat().st_size > 5000, name
        m = re.search(rf'<figure id="fig-{f["stem"]}".*?alt="([^"]*)".*?<figcaption>'
                      r"<b>Figure \d+: ([^<]*)</b>([^<]*)", page)
        assert m, f["stem"]
        alt, title, caption = (html.unescape(x) for x in m.groups())
        assert len(alt) > 80 and "seconds" in alt and "N·m" in alt
        assert title == f["title"] + "." and "N·m" in caption and f["caption"] in caption
    # the residual figure's alt text gives the ratios of results.json
    resid_alt = re.search(r'id="fig-validation_residual".*?alt="([^"]*)"', page).group(1)
    for axis, ratio in v["ratio"].items():
        assert f"{axis.split('.')[1]} {ratio:.2f}" in html.unescape(resid_alt)


@pytest.mark.slow
def test_zero_turns_it_off(logs, tmp_path):
    log, *_ = logs["static"]
    out = tmp_path / "rep"
    _invoke(["report", log, "--holdout", "0", "-o", out, "--quiet"])
    res = json.loads((out / "results.json").read_text())["report"]
    assert "validation" not in res and "validation" not in res["omitted"]
    assert not [f for f in res["figures"] if f["section"] == "validation"]
    assert 'id="validation"' not in (out / "index.html").read_text()
    assert res["settings"]["holdout"] == 0


@pytest.mark.slow
def test_a_split_too_small_is_omitted_with_the_reason(logs, tmp_path):
    log, *_ = logs["dynamic"]
    out = tmp_path / "rep"
    # 1 s at 100 Hz, 5 % in 5 blocks: one sample per block, too few to compare
    r = CliRunner().invoke(main, ["report", str(log), "--segment", "0:1", "--holdout", "0.05",
                                  "-o", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    res = json.loads((out / "results.json").read_text())["report"]
    reason = res["omitted"]["validation"]
    assert reason.startswith("--holdout 0.05: ") and "at least 8" in reason
    assert "validation" not in res
    assert f"warning: no validation section: {reason}" in r.stderr
    assert html.escape(reason) in (out / "index.html").read_text()


@pytest.mark.parametrize("value", ["1", "-0.1", "nan"])
def test_a_bad_fraction_is_a_usage_error(logs, tmp_path, value):
    log, *_ = logs["static"]
    r = CliRunner().invoke(main, ["report", str(log), "--holdout", value, "-o",
                                  str(tmp_path / "rep"), "--quiet"])
    assert r.exit_code == 2 and "--holdout" in r.stderr


@pytest.mark.slow
def test_a_stacked_check_has_one_pair_of_figures_per_sensor(logs):
    _, _, rec, _ = logs["dynamic"]
    rep = build_report(rec, settings=ReportSettings(model="stacked", holdout=0.2))
    v = rep.results["report"]["validation"]
    assert v["model"] == "stacked" and len(v["ratio"]) == 12
    stems = [f.stem for f in rep.figures if f.section == "validation"]
    assert stems == ["validation_wrench_arm1", "validation_residual_arm1",
                     "validation_wrench_arm2", "validation_residual_arm2"]
    alt = {f.stem: f.alt for f in rep.figures}
    assert "arm2.tz" in alt["validation_residual_arm2"]
    assert "arm1.fx" not in alt["validation_residual_arm2"]
    # a correct model on a noise-only residual: every ratio near 1, nothing flagged
    assert max(v["ratio"].values()) < 1.5 and v["ok"]


def test_library_refuses_a_fraction_out_of_range(logs):
    from loadid_cli.errors import OptionError

    _, _, rec, _ = logs["static"]
    with pytest.raises(OptionError, match="holdout"):
        build_report(rec, settings=ReportSettings(holdout=1.0))
