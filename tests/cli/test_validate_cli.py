"""``loadid validate`` and ``loadid estimate --holdout`` through click's CliRunner."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from loadid_cli.cli import main

ROOT = Path(__file__).resolve().parents[2]
SIM = ROOT / "data" / "thesis-sim.csv"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def halves(tmp_path_factory):
    d = tmp_path_factory.mktemp("val")
    first = d / "first.json"
    r = run("estimate", SIM, "--segment", ":15", "--json", "-o", first)
    assert r.exit_code == 0, r.output
    wrong = json.loads(first.read_text())
    for k in ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_xz", "I_yy", "I_yz", "I_zz"):
        wrong["theta"][k] *= 1.2
    bad = d / "wrong.json"
    bad.write_text(json.dumps(wrong))
    return first, bad


def test_other_half_ratios_near_one(halves):
    first, _ = halves
    r = run("validate", SIM, "--params", first, "--segment", "15:", "--json",
            "--require-ratio", "1.5")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["ok"] and d["n_samples"] == 1501
    assert all(0.85 < x < 1.15 for x in d["ratio"].values()), d["ratio"]


def test_wrong_parameters_exit_3(halves):
    _, bad = halves
    r = run("validate", SIM, "--params", bad, "--segment", "15:")
    assert r.exit_code == 0, r.output  # without a gate it only reports
    assert "misfit:" in r.stdout and "follows the motion" in r.stdout
    r = run("validate", SIM, "--params", bad, "--segment", "15:", "--require-ratio", "1.5")
    assert r.exit_code == 3
    assert "exceeds --require-ratio 1.5" in r.stderr and "Traceback" not in r.output


def test_bad_input_exit_2(tmp_path, halves):
    first, _ = halves
    r = run("validate", SIM, "--params", first, "--segment", "40:50")
    assert r.exit_code == 2 and "0 sample(s) to validate on" in r.stderr
    r = run("validate", SIM, "--params", first, "--require-ratio", "nan")
    assert r.exit_code == 2


def test_estimate_holdout(tmp_path):
    r = run("estimate", SIM, "--holdout", "0.2")
    assert r.exit_code == 0, r.output
    assert "held out: 20 % of the log in 5 contiguous blocks" in r.stdout
    r = run("estimate", SIM, "--holdout", "0.2", "--json")
    d = json.loads(r.stdout)
    h = d["holdout"]
    assert h["available"] and h["ok"]
    assert all(0.8 < x < 1.2 for x in h["ratio"].values())
    # the estimate is fitted on the rest (and the gaps around the held-out blocks)
    assert d["n_samples"] < 3001 - h["n_samples"]
    assert run("estimate", SIM, "--holdout", "1").exit_code == 2


def test_few_samples_give_no_motion_r2_but_a_warning(halves):
    # 20 samples cannot tell a residual that follows 19 kinematic signals from noise: the
    # motion R² was printed as 1.000 (and "limit 9.5"); now null, with a warning on stderr
    first, _ = halves
    r = run("validate", SIM, "--params", first, "--segment", "20:20.2", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["n_samples"] == 20
    assert all(v is None for v in d["motion_r2"].values())
    assert "too few to tell a residual that follows the motion" in r.stderr
    assert all(v is not None and v > 0 for v in d["ratio"].values())
    r = run("validate", SIM, "--params", first, "--segment", "20:20.2")
    assert r.exit_code == 0 and "n/a" in r.stdout and "nan" not in r.stdout


def test_no_fill_names_the_option_of_validate(tmp_path, halves):
    first, _ = halves
    d = json.loads(first.read_text())
    d["theta"]["I_zz"] = None
    p = tmp_path / "nulls.json"
    p.write_text(json.dumps(d))
    r = run("validate", SIM, "--params", p, "--no-fill-unobservable")
    assert r.exit_code == 2 and "Traceback" not in r.output
    line = r.stderr.strip()
    assert "I_zz are unobservable (null)" in line and "--fill-unobservable" in line
    assert "--static-only" not in line  # an option of compensate, not of validate


def test_holdout_on_a_short_log_says_why(tmp_path):
    import pandas as pd

    short = tmp_path / "short.csv"
    pd.read_csv(SIM).iloc[:10].to_csv(short, index=False)
    r = run("estimate", short, "--holdout", "0.2")
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert "leaves no sample to fit on (10 samples over 0.09 s" in r.stderr
    assert "--sg-window" in r.stderr
