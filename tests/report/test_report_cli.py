"""``loadid report`` end to end: files, figures referenced, JSON = estimate JSON, URDF."""

from __future__ import annotations

import base64
import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from loadid_cli.cli import main


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def estimate_json(*args):
    r = run("estimate", *args, "--json")
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def dynamic_report(logs, tmp_path_factory):
    log, truth, _, _ = logs["dynamic"]
    base, *_ = logs["baseline"]
    out = tmp_path_factory.mktemp("rep") / "dynamic"
    r = run("report", log, "--truth", truth, "--baseline", base, "-o", out)
    assert r.exit_code == 0, r.output
    return out, r


@pytest.fixture(scope="module")
def sequence_report(logs, tmp_path_factory):
    log, truth, _, _ = logs["mixed"]
    out = tmp_path_factory.mktemp("rep") / "mixed"
    r = run("report", log, "--truth", truth, "--model", "stacked", "--sequence", "static=0:6",
            "--sequence", "dynamic=6:", "-o", out, "--quiet")
    assert r.exit_code == 0, r.output
    return out, r


def _results(out):
    return json.loads((out / "results.json").read_text())


@pytest.mark.slow
def test_all_files_exist_and_every_figure_is_referenced(dynamic_report):
    out, _ = dynamic_report
    for name in ("index.html", "results.json", "payload.urdf.xml"):
        assert (out / name).is_file()
    res = _results(out)
    html = (out / "index.html").read_text()
    listed = res["report"]["figures"]
    stems = {f["stem"] for f in listed}
    # the sections of the issue that this log has: data, observability, convergence, tracking
    assert {"data_excitation", "observability_pe", "convergence_mass_com",
            "convergence_inertia", "convergence_offsets_lumped", "tracking"} <= stems
    on_disk = sorted(p.name for p in (out / "figures").iterdir())
    assert on_disk == sorted(f"{s}.{ext}" for s in stems for ext in ("png", "svg"))
    for name in on_disk:
        assert f'href="figures/{name}"' in html, name
    # self-contained: one embedded PNG per figure, identical to the file, nothing fetched
    embedded = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    assert len(embedded) == len(stems)
    files = {(out / "figures" / f"{s}.png").read_bytes() for s in stems}
    assert {base64.b64decode(e) for e in embedded} == files
    assert not re.search(r'(src|href)="(https?:)?//', html)


@pytest.mark.slow
def test_results_match_loadid_estimate_json(dynamic_report, logs):
    out, _ = dynamic_report
    log, *_ = logs["dynamic"]
    est = estimate_json(log)
    res = _results(out)
    assert {k: v for k, v in res.items() if k != "report"} == est


@pytest.mark.slow
def test_sequences_match_loadid_estimate_on_each_segment(sequence_report, logs):
    out, _ = sequence_report
    log, *_ = logs["mixed"]
    res = _results(out)
    whole = estimate_json(log, "--model", "stacked", "--sequence", "static=0:6",
                          "--sequence", "dynamic=6:")
    assert {k: v for k, v in res.items() if k != "report"} == whole
    # and each sequence is the estimate of its segment alone
    for name, seg in (("static", "0:6"), ("dynamic", "6:")):
        est = estimate_json(log, "--model", "stacked", "--segment", seg)
        assert {k: res["sequences"][name][k] for k in est if k != "span"} == {
            k: v for k, v in est.items() if k != "span"}


@pytest.mark.slow
def test_urdf_parses_and_inertia_is_spd(dynamic_report):
    out, _ = dynamic_report
    res = _results(out)
    root = ET.parse(out / "payload.urdf.xml").getroot()
    assert root.tag == "inertial"
    xyz = np.array(root.find("origin").get("xyz").split(), float)
    np.testing.assert_allclose(xyz, res["com"], rtol=1e-8)
    assert float(root.find("mass").get("value")) == pytest.approx(res["mass"], rel=1e-8)
    a = {k: float(v) for k, v in root.find("inertia").attrib.items()}
    inertia = np.array([[a["ixx"], a["ixy"], a["ixz"]],
                        [a["ixy"], a["iyy"], a["iyz"]],
                        [a["ixz"], a["iyz"], a["izz"]]])
    np.testing.assert_allclose(inertia, inertia.T)
    assert np.all(np.linalg.eigvalsh(inertia) > 0)
    ref = np.asarray(res["inertia_com"])
    np.testing.assert_allclose(inertia, 0.5 * (ref + ref.T), rtol=1e-7, atol=1e-12)


@pytest.mark.slow
def test_truth_errors_are_estimate_minus_truth(dynamic_report, logs):
    out, _ = dynamic_report
    _, _, _, truth = logs["dynamic"]
    res = _results(out)
    err = res["report"]["errors"]["estimate"]
    assert err["mass"] == pytest.approx(res["mass"] - truth["mass"], abs=1e-12)
    np.testing.assert_allclose(err["com"], np.subtract(res["com"], truth["com"]), atol=1e-12)
    big = np.max(np.linalg.eigvalsh(np.asarray(truth["inertia_com"])))
    ie = np.abs(np.subtract(res["inertia_com"], truth["inertia_com"])).max()
    assert err["inertia_com_relative_to_largest_moment"] == pytest.approx(ie / big)
    # the noise is small: the report's errors are within a few standard errors
    assert abs(err["mass"]) < 5 * res["std"]["mass"]


@pytest.mark.slow
def test_tracking_rms_and_baseline(dynamic_report, logs):
    out, _ = dynamic_report
    _, _, rec, _ = logs["dynamic"]
    _, _, base, _ = logs["baseline"]
    runs = _results(out)["report"]["tracking"]["runs"]
    for name, r in (("with the estimator", rec), ("baseline", base)):
        e = np.column_stack([r.extras[f"obj.w{a}_a"] - r.extras[f"obj.w{a}_d"] for a in "xyz"])
        np.testing.assert_allclose([runs[name]["rms_error"][a] for a in "xyz"],
                                   np.sqrt(np.mean(e**2, axis=0)), rtol=1e-6)
    assert runs["baseline"]["rms_error_norm"] > runs["with the estimator"]["rms_error_norm"]


@pytest.mark.slow
def test_rls_ends_where_batch_ends(dynamic_report):
    res = _results(dynamic_report[0])
    (run_,) = res["report"]["rls"]["runs"].values()
    for row in run_["rows"]:
        assert row["rls"] == pytest.approx(row["batch"], rel=1e-6, abs=1e-6 * (
            row["batch_std"] or 1.0)), row["key"]


@pytest.mark.slow
def test_sequences_are_marked_and_static_unobservable(sequence_report):
    out, _ = sequence_report
    res = _results(out)
    assert set(res["report"]["rls"]["runs"]) == {"static", "dynamic"}
    static = res["sequences"]["static"]
    assert "I_xx" in static["unobservable"] and res["sequences"]["dynamic"]["unobservable"] == []
    assert {"convergence_offsets_arm1", "convergence_offsets_arm2"} <= {
        f["stem"] for f in res["report"]["figures"]}
    # the static stretch is shaded as not exciting, and it ends where the motion starts
    (a, b), *_ = res["report"]["observability"]["series"]["unexciting"]
    assert a == pytest.approx(0.0) and 5.0 <= b <= 7.5
    svg = (out / "figures" / "convergence_mass_com.svg").read_text()
    assert "static" in svg and "dynamic" in svg


@pytest.mark.slow
def test_static_log_has_no_urdf_and_says_why(logs, tmp_path):
    log, *_ = logs["static"]
    out = tmp_path / "static"
    r = run("report", log, "-o", out, "--quiet")
    assert r.exit_code == 0, r.output
    assert not (out / "payload.urdf.xml").exists()
    res = _results(out)
    assert res["report"]["urdf"]["file"] is None
    assert "I_xx" in res["report"]["urdf"]["reason"]
    html = (out / "index.html").read_text()
    assert "No URDF file" in html
    # no tracking columns: the section is left out and listed as such
    assert "tracking" in res["report"]["omitted"] and 'id="tracking"' not in html


@pytest.mark.slow
def test_quiet_and_no_tty_print_no_progress(dynamic_report, sequence_report):
    _, loud = dynamic_report
    _, quiet = sequence_report
    assert "\r" not in loud.stderr  # CliRunner's stderr is not a terminal
    assert "wrote" in loud.stderr
    assert quiet.stderr == ""


def test_bad_truth_file_is_one_line_exit_2(logs, tmp_path):
    log, *_ = logs["dynamic"]
    bad = tmp_path / "truth.json"
    bad.write_text("{not json")
    out = tmp_path / "out"
    r = run("report", log, "--truth", bad, "-o", out)
    assert r.exit_code == 2
    assert str(bad) in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_refuses_to_replace_a_folder_that_is_not_a_report(logs, tmp_path):
    log, *_ = logs["static"]
    out = tmp_path / "precious"
    out.mkdir()
    (out / "thesis.tex").write_text("keep me")
    r = run("report", log, "-o", out, "--quiet")
    assert r.exit_code == 2 and "holds no report" in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".precious")]


def test_bad_sequence_is_a_usage_error(logs, tmp_path):
    log, *_ = logs["static"]
    r = run("report", log, "--sequence", "0:5", "-o", tmp_path / "x")
    assert r.exit_code == 2 and "NAME=START:END" in r.output
    r = run("report", log, "--lambda", "0.99", "--memory", "2", "-o", tmp_path / "x")
    assert r.exit_code == 2 and "not both" in r.output
    r = run("report", log, "--tolerance", "mass=1,bogus=2", "-o", tmp_path / "x")
    assert r.exit_code == 2 and "--tolerance" in r.output and "bogus" in r.output
    assert not (tmp_path / "x").exists()


DATA = Path(__file__).resolve().parents[2] / "data"


@pytest.mark.slow
@pytest.mark.skipif(not (DATA / "thesis-sim.csv").is_file(), reason="bundled data not built")
def test_report_of_the_bundled_log(tmp_path):
    log, truth = DATA / "thesis-sim.csv", DATA / "thesis-sim.truth.json"
    out = tmp_path / "sim"
    r = run("report", log, "--truth", truth, "--segment", "0:8", "-o", out, "--quiet")
    assert r.exit_code == 0, r.output
    assert {p.name for p in out.iterdir()} == {"index.html", "figures", "results.json",
                                               "payload.urdf.xml", ".loadid-report.json"}
    res = _results(out)
    html = (out / "index.html").read_text()
    for f in res["report"]["figures"]:
        for name in f["files"]:
            assert (out / name).is_file() and f'href="{name}"' in html
    est = estimate_json(log, "--segment", "0:8")
    assert {k: v for k, v in res.items() if k != "report"} == est
    # the preset's truth is recovered within the foundations' accuracy bars
    err = res["report"]["errors"]["estimate"]
    assert abs(err["mass_relative"]) < 0.005 and err["com_norm"] < 0.002
    assert err["inertia_com_relative_to_largest_moment"] < 0.02


@pytest.mark.slow
def test_mcap_log_lists_its_topics_and_rates(logs, tmp_path):
    from loadid_cli.io.mcap_write import write_mcap

    _, _, rec, _ = logs["static"]
    log = tmp_path / "static.mcap"
    write_mcap(rec, log)
    out = tmp_path / "mcap"
    r = run("report", log, "-o", out, "--quiet")
    assert r.exit_code == 0, r.output
    streams = _results(out)["report"]["data"]["streams"]
    topics = {s["topic"] for s in streams}
    assert {"/arm1/wrench", "/arm2/pose"} <= topics
    html = (out / "index.html").read_text()
    for s in streams:
        assert f"<td>{s['topic']}</td>" in html
    assert {k: v for k, v in _results(out).items() if k != "report"} == estimate_json(log)


class _Terminal:
    """A stderr that says it is a terminal, and keeps what is written to it."""

    def __init__(self):
        self.text = ""

    def write(self, s):
        self.text += s

    def flush(self):
        pass

    def isatty(self):
        return True


def test_progress_bar_on_a_terminal_only(monkeypatch):
    from loadid_cli.cli import report as cli_report

    term = _Terminal()
    monkeypatch.setattr(cli_report.sys, "stderr", term)
    with cli_report._progress(True) as bar:
        for k, stage in enumerate(cli_report.STEPS):
            bar(stage, k, len(cli_report.STEPS))
        bar("writing figures", 3, 12)
    assert "report" in term.text and "writing figures 3/12" in term.text
    assert "\r" in term.text or "\x1b" in term.text  # redrawn in place
    with cli_report._progress(False) as bar:  # --quiet
        assert bar is None
    monkeypatch.setattr(term, "isatty", lambda: False)
    with cli_report._progress(True) as bar:  # a pipe or a file
        assert bar is None


def test_pdf_without_a_browser_is_one_line_exit_2(logs, tmp_path, monkeypatch):
    log, *_ = logs["static"]
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.delenv("LOADID_BROWSER", raising=False)
    out = tmp_path / "out"
    r = run("report", log, "-o", out, "--pdf")
    assert r.exit_code == 2
    (line,) = r.stderr.strip().splitlines()
    assert "--pdf" in line and "apt-get install chromium" in line
    assert not out.exists()
    monkeypatch.setenv("LOADID_BROWSER", "no-such-browser")
    r = run("report", log, "-o", out, "--pdf")
    assert r.exit_code == 2 and "LOADID_BROWSER=no-such-browser" in r.stderr
