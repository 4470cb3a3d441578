"""``loadid compensate`` through click's CliRunner: outputs, exit codes, messages."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from loadid_cli.cli import main
from loadid_cli.io import load
from loadid_cli.io.mcap_write import write_mcap

ROOT = Path(__file__).resolve().parents[2]
SIM = ROOT / "data" / "thesis-sim.csv"
TRUTH = ROOT / "data" / "thesis-sim.truth.json"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_csv_output_and_summary(tmp_path):
    out = tmp_path / "ext.csv"
    before = SIM.read_bytes()
    r = run("compensate", SIM, "--params", TRUTH, "-o", out)
    assert r.exit_code == 0, r.output
    assert "net external wrench" in r.stdout and "arm2.{fx…tz}_ext" in r.stdout
    assert SIM.read_bytes() == before  # the input is never modified
    df = pd.read_csv(out)
    assert {"arm1.fx_ext", "arm2.tz_ext", "net.fz_ext"} <= set(df.columns)
    assert len(df) == len(pd.read_csv(SIM))


def test_json_summary_is_pure_json(tmp_path):
    r = run("compensate", SIM, "--params", TRUTH, "-o", tmp_path / "e.csv", "--json",
            "--static-only")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["static_only"] and d["n_samples"] == 3001
    # static-only leaves the large inertial wrench of this fast motion
    assert d["net_external_rms"]["tx"] > 1.0


def test_estimate_then_compensate(tmp_path):
    est = tmp_path / "est.json"
    assert run("estimate", SIM, "--json", "-o", est).exit_code == 0
    r = run("compensate", SIM, "--params", est, "-o", tmp_path / "e.csv", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    # a net estimate has only the lumped offset: the net columns, no per-arm ones
    assert not d["per_sensor"] and d["added"] == ["net.{fx…tz}_ext"]
    assert all(v < 0.15 for v in d["net_external_rms"].values())


def test_mcap_in_and_out(tmp_path):
    src = tmp_path / "in.mcap"
    write_mcap(load(SIM).take(slice(0, 300)), src)
    out = tmp_path / "out.mcap"
    r = run("compensate", src, "--params", TRUTH, "-o", out)
    assert r.exit_code == 0, r.output
    assert "/net/wrench_external" in r.stdout
    rec = load(out)  # still a loadid log, the original topics untouched
    np.testing.assert_array_equal(rec.sensor("arm1").force, load(src).sensor("arm1").force)
    r = run("compensate", src, "--params", TRUTH, "-o", tmp_path / "out.csv")
    assert r.exit_code == 0, r.output
    assert "net.fx_ext" in pd.read_csv(tmp_path / "out.csv").columns


def test_user_mistakes_are_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"theta": {"m": 3}}')
    r = run("compensate", SIM, "--params", bad, "-o", tmp_path / "x.csv")
    assert r.exit_code == 2 and "bad.json: key theta lacks mc_x" in r.stderr
    assert "Traceback" not in r.output and len(r.stderr.strip().splitlines()) == 1
    r = run("compensate", SIM, "--params", TRUTH, "-o", SIM)
    assert r.exit_code == 2 and "refusing to replace" in r.stderr
    r = run("compensate", SIM, "--params", TRUTH, "-o", tmp_path / "x.mcap")
    assert r.exit_code == 2 and "MCAP output needs an MCAP input" in r.output
    r = run("compensate", SIM, "--params", TRUTH, "-o", tmp_path / "x.txt")
    assert r.exit_code == 2 and "expected a .csv or .mcap" in r.output
    nulls = json.loads(TRUTH.read_text())
    nulls["theta"]["I_xx"] = None
    p = tmp_path / "nulls.json"
    p.write_text(json.dumps(nulls))
    r = run("compensate", SIM, "--params", p, "-o", tmp_path / "x.csv")
    assert r.exit_code == 2 and "I_xx are unobservable" in r.stderr
    assert not (tmp_path / "x.csv").exists()
    r = run("compensate", SIM, "--params", p, "-o", tmp_path / "x.csv", "--static-only")
    assert r.exit_code == 0, r.output
    r = run("compensate", SIM, "--params", p, "-o", tmp_path / "y.csv", "--fill-unobservable")
    assert r.exit_code == 0, r.output
    assert "unobservable I_xx set from 0 identifiable combination(s)" in r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("writer", ["rosbags", "bag folder", "json"])
def test_mcap_from_independent_writers(tmp_path, writer):
    """Logs written by rosbags (CDR) and by the mcap library with JSON messages."""
    from mcap.reader import make_reader

    from tests.io.ingest_helpers import make_recording, mcap_write, ros_messages, rosbag_write

    rec = make_recording(np.random.default_rng(4), n_arms=2, n=3000)
    msgs = ros_messages(rec)
    data = (mcap_write(tmp_path / "in.mcap", msgs, encoding="json") if writer == "json"
            else rosbag_write(tmp_path / "bag", msgs))
    src = data.parent if writer == "bag folder" else data
    est = tmp_path / "est.json"
    assert run("estimate", src, "--model", "stacked", "--json", "-o", est).exit_code == 0
    out = tmp_path / "out.mcap"
    # this short two-axis swing leaves the inertia unobservable: gravity and offsets only
    r = run("compensate", src, "--params", est, "-o", out, "--static-only")
    assert r.exit_code == 0, r.output

    def topics(path):
        with open(path, "rb") as fh:
            return [(ch.topic, m.log_time, bytes(m.data)) for _, ch, m in
                    make_reader(fh).iter_messages(log_time_order=False)]

    before, after = topics(data), topics(out)
    assert [m for m in after if not m[0].endswith("_external")] == before
    for arm in ("arm1", "arm2"):
        n_src = sum(m[0] == f"/{arm}/wrench" for m in before)
        assert sum(m[0] == f"/{arm}/wrench_external" for m in after) == n_src
    assert sum(m[0] == "/net/wrench_external" for m in after) == 3000


def _one_line_error(r, *fragments):
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output and "internal error" not in r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for f in fragments:
        assert f in lines[0], lines[0]


def test_hand_written_json_without_sensors_is_read(tmp_path):
    # a JSON with only mass, com and inertia_com (no "sensors" key) used to fail with
    # "key sensors must be a list"
    p = tmp_path / "hand.json"
    p.write_text(json.dumps({"mass": 3.0, "com": [-0.5, 0.0, 0.0],
                             "inertia_com": [[10, 0, 0], [0, 10, 0], [0, 0, 10]]}))
    r = run("compensate", SIM, "--params", p, "-o", tmp_path / "x.csv", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["n_samples"] == 3001  # stdout is only the JSON
    assert "warning: " in r.stderr and "zero offsets assumed" in r.stderr


def test_params_of_another_log_name_the_sensor(tmp_path):
    df = pd.read_csv(SIM).rename(columns=lambda c: c.replace("arm1.", "left.")
                                 .replace("arm2.", "right."))
    log = tmp_path / "renamed.csv"
    df.to_csv(log, index=False)
    r = run("compensate", log, "--params", TRUTH, "-o", tmp_path / "x.csv")
    _one_line_error(r, "reference 'arm1' is not a sensor of", "sensors: left, right")


@pytest.mark.parametrize("patch, fragment", [
    ({"model": "bogus"}, "key model is 'bogus'; expected one of single, stacked, net"),
    ({"theta": [1, 2, 3]}, "key theta must be an object"),
    ({"reference": 1}, "key reference must be a sensor name"),
])
def test_malformed_params_are_one_line(tmp_path, patch, fragment):
    d = json.loads(TRUTH.read_text())
    d.update(patch)
    p = tmp_path / "p.json"
    p.write_text(json.dumps(d))
    _one_line_error(run("compensate", SIM, "--params", p, "-o", tmp_path / "x.csv"),
                    "p.json: ", fragment)
    assert not (tmp_path / "x.csv").exists()


def test_nan_in_params_is_not_called_unobservable(tmp_path):
    d = json.loads(TRUTH.read_text())
    d["theta"]["m"] = float("nan")  # json.dumps writes NaN, which is not JSON
    p = tmp_path / "p.json"
    p.write_text(json.dumps(d))
    _one_line_error(run("compensate", SIM, "--params", p, "-o", tmp_path / "x.csv"),
                    "key theta.m is nan; expected a finite number, or null")


def test_conflicting_reference_is_a_warning_not_silence(tmp_path):
    # θ of the truth file is about arm1: --reference arm2 cannot apply and was silently ignored
    r = run("compensate", SIM, "--params", TRUTH, "--reference", "arm2", "-o",
            tmp_path / "x.csv", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["reference"] == "arm1"
    assert "--reference arm2 ignored" in r.stderr and any(
        "--reference arm2 ignored" in w for w in d["warnings"])
    r = run("validate", SIM, "--params", TRUTH, "--reference", "arm2", "--json")
    assert r.exit_code == 0, r.output
    assert "θ is expressed in the frame of arm1; --reference arm2 ignored" in r.stderr
    assert json.loads(r.stdout)["warnings"][0].endswith("--reference arm2 ignored")


def test_sensors_the_params_do_not_name_are_a_warning(tmp_path):
    # parameters of a setup with fewer arms: the extra arm was left out silently, and its
    # share of the payload appeared as a large "external" wrench or misfit
    d = json.loads(TRUTH.read_text())
    d.update(sensors=["arm1"], model="net")
    p = tmp_path / "p.json"
    p.write_text(json.dumps(d))
    r = run("compensate", SIM, "--params", p, "-o", tmp_path / "x.csv", "--json")
    assert r.exit_code == 0, r.output
    assert "sensor(s) arm2 are not in" in r.stderr and "left out" in r.stderr
    assert json.loads(r.stdout)["sensors"] == ["arm1"]
    r = run("validate", SIM, "--params", p, "--json")
    assert r.exit_code == 0 and "sensor(s) arm2 are not in" in r.stderr
    r = run("compensate", SIM, "--params", TRUTH, "-o", tmp_path / "y.csv")
    assert r.exit_code == 0 and "left out" not in r.stderr
