"""Output safety, option validation and the stderr/stdout contract of every command (issue 12)."""

from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path

import pytest

from loadid_cli._atomic import (
    check_output,
    ensure_not_input,
    write_bytes_atomic,
    write_text_atomic,
)
from loadid_cli.errors import OutputError
from tests.cli.conftest import digest, invoke


@pytest.fixture
def run_csv(log200, tmp_path) -> Path:
    p = tmp_path / "run.csv"
    shutil.copyfile(log200, p)
    return p


def _refused(r, *words):
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for w in words:
        assert w in lines[0], lines[0]


# -- never replace an input ---------------------------------------------------------------------
@pytest.mark.parametrize("how", ["same", "dotdot", "symlink", "hardlink"])
def test_estimate_output_onto_the_input_is_refused(run_csv, tmp_path, how):
    (tmp_path / "in").mkdir()
    target = {"same": run_csv, "dotdot": tmp_path / "in" / ".." / "run.csv",
              "symlink": tmp_path / "link.csv", "hardlink": tmp_path / "hard.csv"}[how]
    if how == "symlink":
        target.symlink_to(run_csv)
    if how == "hardlink":
        os.link(run_csv, target)
    before = digest(run_csv)
    _refused(invoke("estimate", run_csv, "-o", target), str(target), "input")
    assert digest(run_csv) == before


def test_mcap_input_as_output_is_refused(mcap200, tmp_path):
    p = tmp_path / "run.mcap"
    shutil.copyfile(mcap200, p)
    before = digest(p)
    _refused(invoke("estimate", p, "--json", "-o", p), "input")
    _refused(invoke("inspect", p, "-o", p), "input")
    assert digest(p) == before


def test_side_outputs_onto_the_input_are_refused(run_csv, tmp_path):
    before = digest(run_csv)
    _refused(invoke("estimate", run_csv, "--method", "rls", "--trajectory", run_csv), "input")
    _refused(invoke("observability", run_csv, "--window", "2", "--series", run_csv), "input")
    _refused(invoke("observability", run_csv, "-o", run_csv), "input")
    assert digest(run_csv) == before
    # the map and the truth file are inputs too
    truth = tmp_path / "truth.json"
    truth.write_text('{"mass": 1.0}')
    _refused(invoke("estimate", run_csv, "--method", "rls", "--truth", truth, "-o", truth),
             "input")
    assert truth.read_text() == '{"mass": 1.0}'


def test_output_inside_an_input_folder_is_refused(tmp_path):
    src = Path(__file__).resolve().parents[1] / "data" / "ros2_echo"
    folder = tmp_path / "echo"
    shutil.copytree(src, folder)
    before = digest(folder)
    _refused(invoke("inspect", folder, "-o", folder / "streams.txt"), "inside the input folder")
    assert digest(folder) == before


def test_two_outputs_with_one_path_are_refused(run_csv, tmp_path):
    out = tmp_path / "x.csv"
    _refused(invoke("estimate", run_csv, "--method", "rls", "-o", out, "--trajectory", out),
             "two outputs")
    assert not out.exists()
    _refused(invoke("simulate", "--preset", "thesis-sim", "-o", out, "--truth", out),
             "two outputs")


def test_sequence_trajectories_are_checked_too(run_csv, tmp_path):
    # --trajectory T.csv --sequence a=… also writes T.a.csv: that one must not be an input
    victim = tmp_path / "traj.a.csv"
    shutil.copyfile(run_csv, victim)
    before = digest(victim)
    _refused(invoke("estimate", victim, "--method", "rls", "--sequence", "a=0:3",
                    "--trajectory", tmp_path / "traj.csv"), "input")
    assert digest(victim) == before


# -- read-only outputs and failed writes -------------------------------------------------------
def test_read_only_output_is_not_replaced(run_csv, tmp_path):
    out = tmp_path / "est.json"
    out.write_text("keep")
    out.chmod(0o444)
    try:
        _refused(invoke("estimate", run_csv, "--json", "-o", out), "read-only")
        assert out.read_text() == "keep"
        with pytest.raises(OutputError, match="read-only"):
            write_text_atomic(out, "x")
        assert out.read_text() == "keep"
    finally:
        out.chmod(0o644)


def test_parent_is_a_file(run_csv, tmp_path):
    _refused(invoke("estimate", run_csv, "-o", run_csv / "x.txt"),
             str(run_csv / "x.txt"), "is a file, not a folder")
    _refused(invoke("observability", run_csv, "--window", "2", "--series",
                    tmp_path / "run.csv" / "deep" / "pe.csv"), "is a file, not a folder")


def test_output_that_is_a_folder(run_csv, tmp_path):
    r = invoke("estimate", run_csv, "-o", tmp_path)  # click's own check of the option
    assert r.exit_code == 2 and "is a directory" in r.stderr
    with pytest.raises(OutputError, match="is a folder"):
        check_output(tmp_path)


def test_unwritable_folder(run_csv):
    # /proc refuses new files even to root
    _refused(invoke("estimate", run_csv, "-o", "/proc/loadid-test.json"),
             "/proc/loadid-test.json", "cannot write")


def test_disk_full_while_writing(run_csv, tmp_path, monkeypatch):
    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(Path, "write_text", full)
    out = tmp_path / "est.txt"
    r = invoke("estimate", run_csv, "-o", out)
    _refused(r, str(out), "no space left on the device")
    assert not out.exists()
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file is removed


def test_bytes_written_in_parts_or_not_at_all(tmp_path, monkeypatch):
    """The trajectory's pieces are written one after the other into the temporary file; a
    failure part way leaves neither a partial file nor the temporary one."""
    import numpy as np

    out = tmp_path / "traj.csv"
    parts = [b"t,m\n", np.frombuffer(b"0.0,1\n", dtype=np.uint8), memoryview(b"0.1,2\n")]
    write_bytes_atomic(out, parts)
    assert out.read_bytes() == b"t,m\n0.0,1\n0.1,2\n"

    def failing():
        yield b"t,m\n"
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(OutputError, match="no space left"):
        write_bytes_atomic(out, failing())
    assert out.read_bytes() == b"t,m\n0.0,1\n0.1,2\n"  # the old file stays whole
    assert not list(tmp_path.glob(".*.tmp"))


def test_trajectory_disk_full(run_csv, tmp_path, monkeypatch):
    import loadid_cli._atomic as atomic

    class _Full:
        """A file on a full disk: writing fails."""

        def __init__(self, path, mode):
            self._fh = open(path, mode)  # noqa: SIM115 - closed by __exit__

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self._fh.close()

        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic, "open", _Full, raising=False)
    out = tmp_path / "traj.csv"
    r = invoke("estimate", run_csv, "--method", "rls", "--trajectory", out)
    _refused(r, str(out), "no space left on the device")
    assert not out.exists()
    assert not list(tmp_path.glob(".*.tmp"))


def test_permission_denied(run_csv, tmp_path, monkeypatch):
    import tempfile

    def denied(*args, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))

    monkeypatch.setattr(tempfile, "mkstemp", denied)
    out = tmp_path / "est.json"
    _refused(invoke("estimate", run_csv, "--json", "-o", out), str(out), "Permission denied")
    with pytest.raises(OutputError, match="Permission denied"):
        write_text_atomic(out, "x")
    assert not out.exists()


def test_output_checks_come_before_the_work(tmp_path, monkeypatch):
    import loadid_cli.simulate.engine as engine

    def never(*args, **kwargs):
        raise AssertionError("the simulation ran before the output was checked")

    monkeypatch.setattr(engine, "simulate", never)
    r = invoke("simulate", "--preset", "thesis-sim", "-o", tmp_path / "out.txt")
    assert r.exit_code == 2 and "unknown output format" in r.output
    assert "Traceback" not in r.output
    ro = tmp_path / "ro.csv"
    ro.write_text("")
    ro.chmod(0o444)
    try:
        _refused(invoke("simulate", "--preset", "thesis-sim", "-o", ro), "read-only")
    finally:
        ro.chmod(0o644)


def test_ensure_not_input_library_api(tmp_path):
    a = tmp_path / "a.csv"
    a.write_text("x")
    (tmp_path / "d").mkdir()
    ensure_not_input(tmp_path / "b.csv", [a, None])
    with pytest.raises(OutputError, match="is the input"):
        ensure_not_input(tmp_path / "d" / ".." / "a.csv", [a])
    with pytest.raises(OutputError, match="inside the input folder"):
        ensure_not_input(tmp_path / "d" / "x" / "y.csv", [tmp_path / "d"])
    # a folder output (a report) that holds an input is refused when it may be replaced
    with pytest.raises(OutputError, match="holds the input"):
        ensure_not_input(tmp_path, [a], folder=True)
    ensure_not_input(tmp_path / "d", [a], folder=True)
    with pytest.raises(OutputError, match="is a file; expected a folder"):
        check_output(a, [], folder=True)
    check_output(tmp_path / "new" / "deeper" / "x.csv")  # missing folders are created later
    assert not (tmp_path / "new").exists()


# -- options: NaN, inf and overflow are refused at the CLI -------------------------------------
FLOAT_OPTIONS = [
    ("estimate", "--threshold", ()),
    ("estimate", "--lambda", ("--method", "rls")),
    ("estimate", "--memory", ("--method", "rls")),
    ("estimate", "--every", ("--method", "rls")),
    ("estimate", "--p0", ("--method", "rls")),
    ("estimate", "--false-alarm", ("--method", "rls", "--reset", "detect")),
    ("estimate", "--gain", ("--method", "gradient")),
    ("estimate", "--sg-window", ()),
    ("observability", "--require-O", ()),
    ("observability", "--require-sigma-min", ()),
    ("observability", "--window", ()),
    ("observability", "--threshold", ()),
    ("report", "--lambda", ("-o", "REP")),
    ("report", "--memory", ("-o", "REP")),
    ("report", "--every", ("-o", "REP")),
    ("report", "--window", ("-o", "REP")),
    ("report", "--pe-ratio", ("-o", "REP")),
    ("report", "--threshold", ("-o", "REP")),
    ("report", "--sg-window", ("-o", "REP")),
]


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e400"])
@pytest.mark.parametrize("command, option, extra", FLOAT_OPTIONS)
def test_non_finite_float_options_exit_2(run_csv, tmp_path, command, option, extra, value):
    extra = [str(tmp_path / "rep") if x == "REP" else x for x in extra]
    r = invoke(command, run_csv, *extra, option, value)
    assert r.exit_code == 2, (command, option, value, r.output)
    assert "Traceback" not in r.output and "internal error" not in r.output
    assert f"Invalid value for '{option}'" in r.output
    assert not (tmp_path / "rep").exists()


@pytest.mark.parametrize("command, option", [
    ("simulate", "--duration"), ("simulate", "--nominal-error"),
])
def test_non_finite_simulate_options_exit_2(tmp_path, command, option):
    r = invoke(command, "--preset", "thesis-sim", "-o", tmp_path / "s.csv", option, "nan")
    assert r.exit_code == 2 and "finite" in r.output
    assert not (tmp_path / "s.csv").exists()


@pytest.mark.parametrize("option", ["--leak", "--duration", "--rate"])
def test_non_finite_study_options_exit_2(option):
    r = invoke("study", "excitation", option, "inf")
    assert r.exit_code == 2 and "finite" in r.output


@pytest.mark.parametrize("value", ["m=nan", "m=inf", "m=1e308", "m=3,mc_x=-1e10"])
def test_theta0_must_be_finite_and_bounded(run_csv, value):
    r = invoke("estimate", run_csv, "--method", "rls", "--theta0", value)
    assert r.exit_code == 2 and "Invalid value for '--theta0'" in r.output
    assert "internal error" not in r.output


def test_theta0_in_range_is_accepted(run_csv):
    r = invoke("estimate", run_csv, "--method", "rls", "--theta0", "m=3,mc_x=-1.5", "--json")
    assert r.exit_code == 0, r.output


def test_require_o_nan_is_a_usage_error_not_a_failed_gate(run_csv):
    r = invoke("observability", run_csv, "--require-O", "nan")
    assert r.exit_code == 2  # 3 would claim the log is not exciting


def test_usage_errors_keep_clicks_format(run_csv):
    r = invoke("estimate", run_csv, "--lambda", "nan", "--method", "rls")
    lines = r.stderr.strip().splitlines()
    assert lines[0].startswith("Usage: loadid estimate")
    assert lines[-1].startswith("Error: Invalid value for '--lambda'")


# -- warnings go to stderr in every mode --------------------------------------------------------
@pytest.fixture
def truncated_mcap(mcap200, tmp_path) -> Path:
    p = tmp_path / "cut.mcap"
    data = mcap200.read_bytes()
    p.write_bytes(data[: int(len(data) * 0.6)])
    return p


@pytest.mark.parametrize("command", ["estimate", "observability", "inspect"])
def test_warnings_on_stderr_also_under_json(truncated_mcap, tmp_path, command):
    r = invoke(command, truncated_mcap, "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)  # stdout is pure JSON
    assert d["warnings"], "a truncated MCAP must be flagged"
    assert "truncated" in r.stderr
    for w in d["warnings"]:
        assert f"warning: {w}" in r.stderr
    # and with -o: nothing on stdout, the warnings still on stderr
    out = tmp_path / f"{command}.json"
    r = invoke(command, truncated_mcap, "--json", "-o", out)
    assert r.exit_code == 0 and r.stdout == ""
    assert "warning:" in r.stderr and json.loads(out.read_text())["warnings"]


def test_inspect_table_has_no_warning_lines(truncated_mcap):
    r = invoke("inspect", truncated_mcap)
    assert r.exit_code == 0
    assert "warning:" not in r.stdout and "warning:" in r.stderr


# -- the trajectory grid ------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["rls", "gradient"])
@pytest.mark.parametrize("every", [0.01, 0.05])
def test_trajectory_rows_lie_on_the_every_grid(log200, tmp_path, every, method):
    # 200 Hz: two samples per 0.01 s; the rows used to fall on the half-steps 0.005, 0.015, …
    traj = tmp_path / "traj.csv"
    r = invoke("estimate", log200, "--method", method, "--every", every, "--trajectory", traj)
    assert r.exit_code == 0, r.output
    t = [float(line.split(",", 1)[0]) for line in traj.read_text().splitlines()[1:]]
    steps = [x / every for x in t[:-1]]
    assert all(abs(s - round(s)) < 1e-6 for s in steps), t[:5]
    assert t[0] == 0.0 and abs(t[1] - every) < 1e-9


# -- the gradient estimator says when it has not converged -------------------------------------
def test_gradient_non_convergence_is_a_warning(log200):
    r = invoke("estimate", log200, "--method", "gradient", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    msg = [w for w in d["warnings"] if "did not converge" in w]
    assert msg and "least-squares" in msg[0]
    assert "did not converge" in r.stderr
    # started at the least-squares solution, it stays there: no warning
    b = json.loads(invoke("estimate", log200, "--json").stdout)
    theta0 = ",".join(f"{k}={v!r}" for k, v in b["theta"].items() if v is not None)
    r = invoke("estimate", log200, "--method", "gradient", "--theta0", theta0, "--json")
    assert r.exit_code == 0, r.output
    assert not [w for w in json.loads(r.stdout)["warnings"] if "did not converge" in w]


def test_every_float_option_is_finite():
    """No command takes a plain float or click.FloatRange (they let NaN or inf through)."""
    import ast

    cli = Path(__file__).resolve().parents[2] / "loadid_cli" / "cli"
    bad = []
    for path in sorted(cli.glob("*.py")):
        if path.name == "_common.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Attribute) and node.attr in ("FloatRange", "FLOAT"):
                bad.append(f"{path.name}:{node.lineno} click.{node.attr}")
            if isinstance(node, ast.keyword) and node.arg == "type" and \
                    isinstance(node.value, ast.Name) and node.value.id == "float":
                bad.append(f"{path.name}:{node.lineno} type=float")
    assert not bad, "use FINITE, POSITIVE or FiniteFloat of cli/_common.py:\n" + "\n".join(bad)


def test_errors_and_warnings_are_one_line_each():
    """A damaged file can put a line break into a name; the message stays one line."""
    import click
    from click.testing import CliRunner

    from loadid_cli.cli._common import echo_warnings, run_guarded
    from loadid_cli.errors import DataFormatError

    @click.command()
    @click.option("--warn", is_flag=True)
    @run_guarded
    def cmd(warn):
        if warn:
            echo_warnings(["topic /a\nb is odd"])
            return
        raise DataFormatError("run.mcap: topic /arm1/wrench has type geometry_m\ngs/X\x00")

    r = CliRunner().invoke(cmd, [])
    assert r.exit_code == 2
    assert r.stderr == "error: run.mcap: topic /arm1/wrench has type geometry_m\\ngs/X\\x00\n"
    r = CliRunner().invoke(cmd, ["--warn"])
    assert r.exit_code == 0 and r.stderr == "warning: topic /a\\nb is odd\n"


def test_extreme_gravity_and_window_step_are_user_errors(run_csv, tmp_path):
    r = invoke("estimate", run_csv, "--gravity", "0,0,-1e308")
    assert r.exit_code == 2 and "Invalid value for '--gravity'" in r.stderr
    m = tmp_path / "g.toml"
    m.write_text("gravity = [0.0, 0.0, -1e308]\n")
    _refused(invoke("estimate", run_csv, "--map", m), "g.toml", "gravity")
    # a step shorter than the sample period would ask for ~1e300 windows
    _refused(invoke("observability", run_csv, "--window", "1", "--step", "1e-300"),
             "shorter than the sample period")
