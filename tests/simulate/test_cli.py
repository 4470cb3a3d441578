"""``loadid simulate`` through click's CliRunner."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from loadid_cli.cli import main
from loadid_cli.io import load
from loadid_cli.simulate.scenario import preset_path

from .conftest import preset_dict

TRUTH_KEYS = {"reference", "mass", "com", "inertia_com", "inertia_origin", "offsets", "theta",
              "scenario"}


def test_csv_and_truth(tmp_path):
    out, truth = tmp_path / "s.csv", tmp_path / "s.truth.json"
    res = CliRunner().invoke(main, ["simulate", "--preset", "thesis-sim", "--duration", "0.3",
                                    "-o", str(out), "--truth", str(truth)])
    assert res.exit_code == 0, res.output
    assert "RMS omega tracking error" in res.output
    rec = load(out)
    assert rec.sensor_names == ("arm1", "arm2") and rec.n_samples == 61
    assert {"obj.wx_d", "obj.wx_a", "est.m", "internal.arm1_fx"} <= set(rec.extras)
    data = json.loads(truth.read_text())
    assert TRUTH_KEYS <= set(data)
    assert data["mass"] == 3.0 and data["reference"] == "arm1"
    assert data["scenario"]["duration"] == 0.3
    np.testing.assert_allclose(data["theta"]["I_yy"], 10.0 + 3.0 * 0.25)
    assert data["offsets"]["arm2"] == [0.1] * 6
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temporary file


def test_mcap_output_reads_back_like_csv(tmp_path):
    runner = CliRunner()
    args = ["simulate", "--preset", "thesis-sim", "--duration", "0.2", "--seed", "4"]
    assert runner.invoke(main, args + ["-o", str(tmp_path / "a.csv")]).exit_code == 0
    res = runner.invoke(main, args + ["-o", str(tmp_path / "a.mcap")])
    assert res.exit_code == 0, res.output
    a, b = load(tmp_path / "a.csv"), load(tmp_path / "a.mcap")
    assert a.sensor_names == b.sensor_names
    np.testing.assert_allclose(b.sensor("arm2").force, a.sensor("arm2").force, atol=1e-8)


def test_nominal_error_alone_turns_the_estimator_off(tmp_path):
    out = tmp_path / "f.csv"
    res = CliRunner().invoke(main, ["simulate", "--preset", "thesis-sim", "--duration", "0.2",
                                    "--nominal-error", "0.2", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "estimator off" in res.output
    np.testing.assert_allclose(load(out).extras["est.m"], 2.4)


def test_scenario_file_and_excite(tmp_path):
    assert preset_dict()["duration"] == 30.0
    text = tmp_path / "x.toml"
    text.write_text(preset_path("thesis-sim").read_text().replace("duration = 30.0",
                                                                  "duration = 0.2"))
    out = tmp_path / "z.csv"
    res = CliRunner().invoke(main, ["simulate", str(text), "--excite", "z", "-q", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert res.output == ""
    w = load(out).extras["obj.wx_d"]
    assert np.all(w == 0.0)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["-o", "x.csv"], "exactly one of SCENARIO.toml or --preset"),
        (["s.toml", "--preset", "thesis-sim", "-o", "x.csv"], "exactly one of"),
        (["--preset", "thesis-sim", "-o", "x.txt", "--duration", "0.01"],
         "unknown output format '.txt'"),
        (["missing.toml", "-o", "x.csv"], "missing.toml: no such scenario file"),
        (["--preset", "nope", "-o", "x.csv"], "Invalid value for '--preset'"),
    ],
)
def test_usage_errors_exit_2_with_one_line(args, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(main, ["simulate", *args])
    assert res.exit_code == 2
    assert message in res.output
    assert "Traceback" not in res.output
    assert not (tmp_path / "x.csv").exists() and not (tmp_path / "x.txt").exists()


def test_bad_scenario_key_is_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("duration = 1.0\n[load]\nmass = -3.0\n")
    res = CliRunner().invoke(main, ["simulate", str(bad), "-o", str(tmp_path / "o.csv")])
    assert res.exit_code == 2
    assert res.output.strip().count("\n") == 0
    assert "bad.toml: key load.mass: expected a positive number" in res.output


@pytest.mark.parametrize(
    ("output", "truth", "message"),
    [
        ("out.txt", None, "out.txt: unknown output format '.txt'; expected .csv or .mcap"),
        ("out", None, "unknown output format '(none)'"),
        ("afile/out.csv", None, "afile is a file, not a folder"),
        ("out.csv", "out.csv", "given for two outputs"),
    ],
)
def test_outputs_are_checked_before_the_run(output, truth, message, tmp_path, monkeypatch):
    """Issue 12: a bad output is refused at once, not after the (30 s) simulation."""
    import loadid_cli.simulate.engine as engine

    def never(*args, **kwargs):
        raise AssertionError("the simulation ran before the outputs were checked")

    monkeypatch.setattr(engine, "simulate", never)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    scenario = tmp_path / "s.toml"
    scenario.write_text(preset_path("thesis-sim").read_text())
    before = scenario.read_bytes()
    args = ["simulate", str(scenario), "-o", output] + (["--truth", truth] if truth else [])
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2, res.output
    assert message in res.output
    assert "Traceback" not in res.output
    assert scenario.read_bytes() == before


def test_seeds_write_one_log_and_truth_per_seed(tmp_path):
    """Issue 13: ``--seeds`` runs the scenario once per seed in one process; each log is the
    log of ``--seed N`` alone."""
    runner = CliRunner()
    common = ["simulate", "--preset", "thesis-sim", "--duration", "0.2"]
    res = runner.invoke(main, common + ["--seeds", "4,1-2,4", "-o", str(tmp_path / "s.csv"),
                                        "--truth", str(tmp_path / "t-{seed}.json")])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "s-1.csv", "s-2.csv", "s-4.csv", "t-1.json", "t-2.json", "t-4.json"]
    assert [line.split(":")[0] for line in res.output.splitlines() if "samples" in line] == [
        "thesis-sim seed 4", "thesis-sim seed 1", "thesis-sim seed 2"]
    alone = tmp_path / "alone"
    alone.mkdir()
    res = runner.invoke(main, common + ["--seed", "2", "-q", "-o", str(alone / "a.csv")])
    assert res.exit_code == 0, res.output
    assert (alone / "a.csv").read_bytes() == (tmp_path / "s-2.csv").read_bytes()
    assert json.loads((tmp_path / "t-4.json").read_text())["scenario"]["seed"] == 4
    forces = [load(tmp_path / f"s-{s}.csv").sensor("arm1").force for s in (1, 2)]
    assert not np.allclose(forces[0], forces[1])  # other noise


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--seeds", "0-2", "--seed", "1"], "give --seed or --seeds, not both"),
        (["--seeds", "3-1"], "'3-1': the range A-B needs A <= B"),
        (["--seeds", "1,x"], "'x' in '1,x' is not a seed N or a range A-B"),
        (["--seeds", "-1"], "is not a seed N or a range A-B"),
        (["--seeds", "0-10000"], "more than 10000 seeds"),
    ],
)
def test_bad_seeds_exit_2_before_any_run(args, message, tmp_path, monkeypatch):
    import loadid_cli.simulate.engine as engine

    def never(*a, **kw):
        raise AssertionError("a run started")

    monkeypatch.setattr(engine, "simulate_seeds", never)
    res = CliRunner().invoke(main, ["simulate", "--preset", "thesis-sim", *args,
                                    "-o", str(tmp_path / "x.csv")])
    assert res.exit_code == 2, res.output
    assert message in res.output
    assert "Traceback" not in res.output
    assert not list(tmp_path.iterdir())


def test_seeds_outputs_are_checked_before_the_runs(tmp_path, monkeypatch):
    """A seed's log that would replace the scenario file is refused before any run."""
    import loadid_cli.simulate.engine as engine

    def never(*a, **kw):
        raise AssertionError("a run started")

    monkeypatch.setattr(engine, "simulate_seeds", never)
    scenario = tmp_path / "s-3.csv"
    scenario.write_text(preset_path("thesis-sim").read_text())
    toml = tmp_path / "run.toml"
    toml.write_text(preset_path("thesis-sim").read_text())
    res = CliRunner().invoke(main, ["simulate", str(toml), "--seeds", "2-3",
                                    "--trajectory", str(scenario), "-o", str(tmp_path / "s.csv")])
    assert res.exit_code == 2, res.output
    assert "s-3.csv" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "s-2.csv").exists()
