"""``loadid estimate`` through click's CliRunner: output, exit codes, messages."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from loadid_cli import __version__
from loadid_cli.cli import main
from loadid_cli.io import write_csv
from tests.helpers.newton_euler import make_recording, random_load, smooth_motion, truth


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    rng = np.random.default_rng(7)
    load_ = random_load(rng, 2)
    t = np.arange(0, 30, 0.01)
    rot0, w, dw, acc, vel, pos = smooth_motion(t, amplitude=(1.0, 0.9, 0.8), linear=0.05)
    rec = make_recording(load_, t, rot0, w, dw, acc, vel_c=vel, pos_c=pos,
                         offsets=np.full((2, 6), 0.1), noise_std=np.sqrt(0.005), rng=rng,
                         with_acceleration=False, distribution="pinv")
    path = tmp_path_factory.mktemp("logs") / "two_arm.csv"
    write_csv(rec, path)
    return path, truth(load_)


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_version_and_help():
    r = run("--version")
    assert r.exit_code == 0 and __version__ in r.output
    r = run("--help")
    assert r.exit_code == 0 and "estimate" in r.output
    r = run("estimate", "--help")
    assert r.exit_code == 0 and "Examples:" in r.output


def test_table_output(log):
    path, tr = log
    r = run("estimate", path)
    assert r.exit_code == 0, r.output
    assert "model net" in r.output and "mass" in r.output and "±" in r.output


def test_window_longer_than_the_motion_is_warned(log):
    # the log has no accelerations: they are derived with the Savitzky–Golay window
    path, _ = log
    r = CliRunner().invoke(main, ["estimate", str(path), "--sg-window", "100", "--json"])
    assert r.exit_code == 0, r.output
    assert "Savitzky–Golay window (100 s, --sg-window) covers 100 % of the log" in r.stderr
    json.loads(r.stdout)  # the warning stays off stdout
    r = CliRunner().invoke(main, ["estimate", str(path), "--json"])
    assert r.exit_code == 0 and "--sg-window" not in r.stderr


def test_json_output_recovers_truth(log, tmp_path):
    path, tr = log
    out = tmp_path / "est.json"
    r = run("estimate", path, "--json", "-o", out)
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    for key in ("model", "reference", "n_samples", "mass", "com", "inertia_com",
                "inertia_origin", "offsets", "std", "theta", "unobservable", "warnings"):
        assert key in d
    assert d["model"] == "net" and d["reference"] == "arm1" and "lumped" in d["offsets"]
    assert abs(d["mass"] - tr["mass"]) / tr["mass"] < 0.005
    assert np.linalg.norm(np.array(d["com"]) - tr["com"]) < 0.002
    scale = np.max(np.linalg.eigvalsh(tr["inertia_com"]))
    assert np.max(np.abs(np.array(d["inertia_com"]) - tr["inertia_com"])) < 0.02 * scale


def test_stacked_and_segment(log):
    path, _ = log
    r = run("estimate", path, "--model", "stacked", "--segment", "5:15", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["model"] == "stacked" and set(d["offsets"]) == {"arm1", "arm2"}
    assert 5.0 <= d["t_span"][0] and d["t_span"][1] < 15.0


def test_static_segment_reports_unobservable_as_null(tmp_path, rng):
    load_ = random_load(rng, 1)
    t = np.arange(0, 10, 0.01)
    from scipy.spatial.transform import Rotation

    rot = Rotation.identity(t.size) * load_.sensor_rotations[0].inv()
    z = np.zeros((t.size, 3))
    p = tmp_path / "static.csv"
    write_csv(make_recording(load_, t, rot, z, z, z, noise_std=0.05, rng=rng,
                             with_acceleration=False), p)
    r = run("estimate", p, "--no-offsets", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert "mc_z" in d["unobservable"] and d["theta"]["mc_z"] is None
    assert d["com"][2] is None and d["theta"]["m"] is not None
    r = run("estimate", p, "--no-offsets")
    assert "unobservable: mc_z" in r.output


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda df: df.drop(columns=["arm1.fx"]), "missing column(s) arm1.fx"),
        (lambda df: df.assign(t=df["t"][::-1].to_numpy()), "goes backwards"),
        (lambda df: df.assign(**{"arm1.qw": 2.0}), "not a unit quaternion"),
        (lambda df: df.iloc[:1], "at least"),
    ],
)
def test_bad_input_one_line_exit_2(log, tmp_path, mutate, message):
    path, _ = log
    df = mutate(pd.read_csv(path))
    bad = tmp_path / "bad.csv"
    df.to_csv(bad, index=False)
    out = tmp_path / "never.json"
    r = run("estimate", bad, "--json", "-o", out)
    assert r.exit_code == 2
    assert message in r.output and "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1
    assert not out.exists()


def test_missing_file_and_bad_options(log):
    r = run("estimate", "nope.csv")
    assert r.exit_code == 2 and "does not exist" in r.output
    path, _ = log
    r = run("estimate", path, "--segment", "abc")
    assert r.exit_code == 2 and "START:END" in r.output
    r = run("estimate", path, "--gravity", "1,2")
    assert r.exit_code == 2 and "gx,gy,gz" in r.output
    r = run("estimate", path, "--reference", "arm7")
    assert r.exit_code == 2 and "arm7" in r.output


def test_input_log_is_not_modified(log):
    path, _ = log
    before = path.read_bytes()
    run("estimate", path, "--json")
    assert path.read_bytes() == before


def test_internal_error_exit_1(log, monkeypatch):
    from loadid_cli.estimators import batch

    def boom(self, problem):
        raise RuntimeError("kaboom")

    monkeypatch.setattr(batch.BatchLeastSquares, "fit", boom)
    path, _ = log
    r = run("estimate", path)
    assert r.exit_code == 1 and "internal error" in r.output and "kaboom" in r.output
    assert "Traceback" not in r.output


def test_file_named_mcap_that_is_not_mcap(tmp_path):
    bad = tmp_path / "run.mcap"
    bad.write_text("t,arm1.fx\n0,1\n")
    r = run("estimate", bad)
    assert r.exit_code == 2 and "not an MCAP file" in r.output and "Traceback" not in r.output
