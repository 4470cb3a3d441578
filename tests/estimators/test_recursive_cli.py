"""``loadid estimate --method rls|gradient``, sequences and convergence, through CliRunner."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from loadid_cli.cli import main
from loadid_cli.io import write_csv
from tests.helpers.payload_change import thesis_sim


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """The report's simulation at 500 Hz, still for 2 s, then swung on three axes for 4 s."""
    rec, truth, _ = thesis_sim(6.0, rate=500.0, rng=np.random.default_rng(21), start=2.0)
    folder = tmp_path_factory.mktemp("rls")
    path = folder / "sim.csv"
    write_csv(rec, path)
    truth_path = folder / "truth.json"
    truth_path.write_text(json.dumps(truth))
    return path, truth, truth_path


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_rls_json_has_the_batch_keys_and_convergence(log):
    path, truth, _ = log
    r = run("estimate", path, "--model", "stacked", "--method", "rls", "--json",
            "--segment", "2:")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    for key in ("model", "reference", "n_samples", "mass", "com", "inertia_com",
                "inertia_origin", "offsets", "std", "theta", "unobservable", "warnings",
                "convergence", "convergence_reference", "convergence_tolerances"):
        assert key in d, key
    assert d["method"] == "rls" and d["convergence_reference"] == "final"
    assert abs(d["mass"] - 3.0) < 0.03
    b = json.loads(run("estimate", path, "--model", "stacked", "--json",
                       "--segment", "2:").output)
    assert "convergence" not in b
    assert abs(d["mass"] - b["mass"]) < 1e-6 * b["mass"]
    assert set(d["convergence"]) >= {"m", "c_x", "c_y", "c_z", "I_xx", "arm1/f_x"}
    assert d["details"]["n_resets"] == 0


def test_trajectory_file_and_decimation(log, tmp_path):
    path, _, _ = log
    out = tmp_path / "traj.csv"
    r = run("estimate", path, "--model", "stacked", "--method", "rls", "--trajectory", out,
            "--every", "0.1", "--reset", "detect")
    assert r.exit_code == 0, r.output
    df = pd.read_csv(out)
    assert list(df.columns[:3]) == ["t", "m", "mc_x"]
    assert "m_std" in df.columns and "arm2/t_z_std" in df.columns
    assert df.columns[-1] == "resets"
    np.testing.assert_allclose(np.diff(df["t"].to_numpy())[:-1], 0.1, atol=1e-6)
    assert "convergence" in r.output and "covariance resets (detect)" in r.output


def test_sequences_side_by_side_for_every_method(log):
    path, _, _ = log
    for method in ("batch", "rls"):
        r = run("estimate", path, "--model", "stacked", "--method", method, "--json",
                "--sequence", "static=0:2", "--sequence", "dynamic=2:")
        assert r.exit_code == 0, r.output
        d = json.loads(r.stdout)
        seq = d["sequences"]
        assert list(seq) == ["static", "dynamic"]
        assert {"I_xx", "I_yy", "I_zz"} <= set(seq["static"]["unobservable"])
        assert seq["static"]["theta"]["I_xx"] is None
        assert seq["dynamic"]["unobservable"] == []
        assert abs(seq["dynamic"]["mass"] - 3.0) < 0.03
        assert seq["static"]["span"] == [0.0, 2.0]
    r = run("estimate", path, "--model", "stacked", "--method", "rls",
            "--sequence", "static=0:2", "--sequence", "dynamic=2:")
    assert r.exit_code == 0
    assert "sequences:" in r.output and "static" in r.output and "unobservable" in r.output


def test_truth_and_tolerances(log):
    path, _, truth_path = log
    r = run("estimate", path, "--model", "stacked", "--method", "rls", "--json",
            "--segment", "2:", "--truth", truth_path, "--tolerance", "mass=0.01,com=0.005")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["convergence_reference"] == "truth"
    assert d["convergence_tolerances"]["com"] == 0.005
    assert d["convergence"]["m"] is not None and d["convergence"]["m"] < 2.0


def test_gradient_reports_no_standard_errors(log):
    path, _, _ = log
    r = run("estimate", path, "--model", "stacked", "--method", "gradient", "--json",
            "--segment", "2:")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["method"] == "gradient"
    assert all(v is None for v in d["theta_std"].values())


@pytest.mark.parametrize(
    "args, message",
    [
        (["--method", "rls", "--reset", "often"], "expected trace:VALUE"),
        (["--method", "rls", "--reset", "trace:1e12", "--p0", "1"], "reset bound"),
        (["--sequence", "static"], "NAME=START:END"),
        (["--sequence", "a=0:1", "--sequence", "a=1:2"], "given twice"),
        (["--sequence", "late=100:200"], "holds no sample"),
        (["--method", "rls", "--lambda", "0.99", "--memory", "1"], "not both"),
        (["--lambda", "0.99"], "need(s) --method rls"),
        (["--method", "rls", "--lambda", "1.5"], "--lambda"),
        (["--method", "rls", "--theta0", "mass=3"], "unknown parameter"),
        (["--method", "rls", "--theta0", "m"], "NAME=VALUE"),
        (["--tolerance", "speed=1", "--method", "rls"], "KEY=VALUE"),
    ],
)
def test_bad_options_exit_2_with_one_line(log, args, message):
    path, _, _ = log
    r = run("estimate", path, "--model", "stacked", *args)
    assert r.exit_code == 2, r.output
    assert message in r.output
    assert "Traceback" not in r.output


def test_bad_truth_file(log, tmp_path):
    path, _, _ = log
    bad = tmp_path / "truth.json"
    bad.write_text("{not json")
    r = run("estimate", path, "--method", "rls", "--truth", bad)
    assert r.exit_code == 2 and "not JSON" in r.output
    bad.write_text(json.dumps({"foo": 1}))
    r = run("estimate", path, "--method", "rls", "--truth", bad)
    assert r.exit_code == 2 and "expected the keys" in r.output


def test_help_explains_memory():
    r = run("estimate", "--help")
    assert r.exit_code == 0
    assert "--memory" in r.output and "0.1 s" in r.output and "--sequence" in r.output


def test_numba_is_loaded_beside_the_reading_of_a_csv_for_rls_only(log, monkeypatch):
    """``--method rls`` on a CSV starts the kernels' preload before the log is read; a batch
    fit does not, and the estimate is the same with and without it."""
    import loadid_cli.estimators.recursive as recursive

    calls = []
    real = recursive.preload_kernels
    monkeypatch.setattr(recursive, "preload_kernels", lambda: calls.append(1) or real())
    with_preload = run("estimate", log[0], "--method", "rls", "--json")
    assert with_preload.exit_code == 0 and calls == [1]
    run("estimate", log[0], "--json")
    assert calls == [1]
    monkeypatch.setattr(recursive, "preload_kernels", lambda: None)
    without = run("estimate", log[0], "--method", "rls", "--json")
    assert json.loads(without.stdout)["theta"] == json.loads(with_preload.stdout)["theta"]
