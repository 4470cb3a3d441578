"""``loadid report -o``: never an input, only over a report of its own, never missing."""

from __future__ import annotations

import json
import os
import shutil

import pytest
from click.testing import CliRunner

from loadid_cli.cli import main
from loadid_cli.errors import OutputError
from loadid_cli.report import MANIFEST, build_report, write_report
from loadid_cli.report import write as write_mod


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_line(r) -> str:
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


@pytest.fixture(scope="module")
def reports(logs):
    """Two different reports: one with a URDF (dynamic log), one without (static log)."""
    return build_report(logs["dynamic"][2]), build_report(logs["static"][2])


def _snapshot(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


@pytest.mark.parametrize("previous", ["report", "index.html only", "nothing"])
def test_a_folder_that_holds_the_input_is_refused(logs, tmp_path, previous):
    src, *_ = logs["static"]
    d = tmp_path / "d"
    d.mkdir()
    log = d / "run.csv"
    shutil.copy(src, log)
    if previous == "report":
        (d / MANIFEST).write_text(json.dumps({"files": ["index.html", "run.csv"]}))
    elif previous == "index.html only":
        (d / "index.html").write_text("<html></html>")
    before = _snapshot(d)
    r = run("report", log, "-o", d, "--quiet")
    assert r.exit_code == 2
    assert "run.csv" in one_line(r) and "input" in one_line(r)
    assert _snapshot(d) == before
    # the same folder by another name: a symbolic link, or a path through ..
    os.symlink(d, tmp_path / "link")
    for out in (tmp_path / "link", d / ".." / "d"):
        r = run("report", log, "-o", out, "--quiet")
        assert r.exit_code == 2 and "input" in one_line(r)
    assert _snapshot(d) == before


def test_the_truth_or_baseline_folder_is_an_input_too(logs, tmp_path):
    log, truth, *_ = logs["static"]
    d = tmp_path / "t"
    d.mkdir()
    t = d / "truth.json"
    shutil.copy(truth, t)
    r = run("report", log, "--truth", t, "-o", d, "--quiet")
    assert r.exit_code == 2 and "truth.json" in one_line(r)
    assert t.read_bytes() == truth.read_bytes()


def test_a_folder_that_is_not_a_report_is_refused_before_any_work(logs, tmp_path,
                                                                 monkeypatch):
    log, *_ = logs["static"]
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "thesis.tex").write_text("keep me")
    (out / "index.html").write_text("<html>a report of another tool</html>")

    def no_work(*a, **k):
        raise AssertionError("the log was loaded before the output was checked")

    monkeypatch.setattr("loadid_cli.cli.report.load", no_work)
    r = run("report", log, "-o", out, "--quiet")
    assert r.exit_code == 2 and "holds no report" in one_line(r) and MANIFEST in one_line(r)
    assert sorted(p.name for p in out.iterdir()) == ["index.html", "thesis.tex"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".thesis")]


@pytest.mark.parametrize("make", [
    lambda tmp: "/proc/loadid-report",
    lambda tmp: (tmp / "file.txt").write_text("x") and tmp / "file.txt" / "sub",
    lambda tmp: (tmp / "a-file").write_text("x") and tmp / "a-file",
])
def test_an_output_that_cannot_be_written_is_one_line_exit_2(logs, tmp_path, make,
                                                             monkeypatch):
    log, *_ = logs["static"]
    out = make(tmp_path)
    monkeypatch.setattr("loadid_cli.cli.report.load", lambda *a, **k: pytest.fail("loaded"))
    r = run("report", log, "-o", out, "--quiet")
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output and "internal error" not in r.output


@pytest.mark.slow
def test_replacing_a_report_removes_only_its_own_files(reports, tmp_path):
    with_urdf, without = reports
    out = tmp_path / "out"
    first = write_report(with_urdf, out)
    assert (out / "payload.urdf.xml").is_file()
    assert sorted(json.loads((out / MANIFEST).read_text())["files"]) == sorted(
        str(p) for p in first)
    (out / "notes.txt").write_text("mine")
    (out / "figures" / "my-sketch.png").write_bytes(b"not a report figure")
    second = write_report(without, out)
    files = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert files == {str(p) for p in second} | {MANIFEST, "notes.txt", "figures/my-sketch.png"}
    assert not (out / "payload.urdf.xml").exists()
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "index.html").read_text() == without.html
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]


@pytest.mark.slow
def test_a_manifest_that_names_files_outside_the_report_is_refused(reports, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    out = tmp_path / "out"
    out.mkdir()
    (out / MANIFEST).write_text(json.dumps({"files": ["index.html", "../victim.txt"]}))
    with pytest.raises(OutputError, match="outside the report"):
        write_report(reports[0], out)
    assert victim.read_text() == "keep"
    (out / MANIFEST).write_text("{not json")
    with pytest.raises(OutputError, match="not a report manifest"):
        write_report(reports[0], out)


class _Killed(BaseException):
    """Stands for a kill: raised from inside a rename, caught by nothing in the library."""


def _kill_at(monkeypatch, k: int) -> list[int]:
    calls = [0]
    real = os.replace

    def replace(a, b):
        if calls[0] == k:
            raise _Killed
        calls[0] += 1
        return real(a, b)

    monkeypatch.setattr(os, "replace", replace)
    return calls


@pytest.mark.slow
def test_a_kill_at_any_rename_leaves_the_old_or_the_new_report(reports, tmp_path,
                                                              monkeypatch):
    old_rep, new_rep = reports
    base = tmp_path / "base"
    write_report(old_rep, base)
    (base / "notes.txt").write_text("mine")
    old = _snapshot(base)
    new_dir = tmp_path / "new"
    write_report(new_rep, new_dir)
    new = _snapshot(new_dir)
    k = 0
    while True:
        out = tmp_path / f"k{k}"
        shutil.copytree(base, out)
        _kill_at(monkeypatch, k)
        try:
            write_report(new_rep, out)
            finished = True
        except _Killed:
            finished = False
        monkeypatch.undo()
        got = _snapshot(out)
        # the report is there, and every file holds its old or its new content
        assert {"index.html", "results.json", MANIFEST} <= set(got), k
        for name, data in got.items():
            if name == MANIFEST:
                continue
            assert data in (old.get(name), new.get(name)), (k, name)
        assert got["notes.txt"] == b"mine"
        # the manifest knows every file of the report: a rerun cleans up and succeeds
        listed = set(json.loads(got[MANIFEST])["files"])
        assert set(got) - {MANIFEST, "notes.txt"} <= listed, k
        write_report(new_rep, out)
        assert {n: d for n, d in _snapshot(out).items() if n != MANIFEST} == {
            **{n: d for n, d in new.items() if n != MANIFEST}, "notes.txt": b"mine"}
        if finished:
            break
        k += 1
    assert k > len(new) - 2  # every rename of the replacement was a kill point


@pytest.mark.slow
def test_a_new_folder_appears_whole_or_not_at_all(reports, tmp_path, monkeypatch):
    out = tmp_path / "fresh"
    calls = _kill_at(monkeypatch, 1)  # the manifest goes in, the folder's rename is killed
    with pytest.raises(_Killed):
        write_report(reports[0], out)
    monkeypatch.undo()
    assert calls[0] == 1 and not out.exists()
    assert not list(tmp_path.iterdir())  # and the staging folder is gone


@pytest.mark.slow
def test_write_report_refuses_a_foreign_folder(reports, tmp_path):
    out = tmp_path / "foreign"
    out.mkdir()
    (out / "results.json").write_text("{}")
    with pytest.raises(OutputError, match="holds no report"):
        write_report(reports[0], out)
    assert [p.name for p in out.iterdir()] == ["results.json"]
    assert write_mod.report_files(out) is None
