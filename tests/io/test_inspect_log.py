"""``loadid inspect``: the library summary and the command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from ingest_helpers import make_recording, mcap_write, ros_messages

from loadid_cli.cli import main
from loadid_cli.io import write_csv
from loadid_cli.io.inspect import inspect_log, timing_summary

DATA = Path(__file__).resolve().parents[1] / "data"


def test_timing_summary_against_hand_computation(rng):
    d = rng.uniform(0.9e-3, 1.1e-3, 500)
    d[200] = 0.05  # one gap
    t = np.concatenate([[0.0], np.cumsum(d)])
    s = timing_summary(t)
    assert s["count"] == 501
    assert s["rate_hz"] == pytest.approx(1.0 / np.median(d))
    assert s["jitter_s"] == pytest.approx(np.std(np.delete(d, 200)))
    assert s["n_gaps"] == 1 and s["gaps"][0] == pytest.approx([t[200], t[201]])
    assert s["t_start"] == 0.0 and s["duration_s"] == pytest.approx(t[-1])


def test_inspect_mcap_lists_every_topic(tmp_path, rng):
    from ingest_helpers import _typestore

    rec = make_recording(rng, n_arms=2, n=300)
    T = _typestore().types
    msgs = ros_messages(rec, rates={"pose": 2}, stamp_offset_ns=1_700_000_000 * 10**9)
    msgs += [("/chatter", "std_msgs/msg/String", 1_700_000_000 * 10**9 + i * 10**8,
              T["std_msgs/msg/String"](data="x")) for i in range(3)]
    msgs = [m for m in msgs if not (m[0] == "/arm2/twist" and 0.1e9 < m[2] % 10**9 < 0.15e9)]
    p = mcap_write(tmp_path / "x.mcap", sorted(msgs, key=lambda m: m[2]))
    ins = inspect_log(p)
    by = {s["name"]: s for s in ins.streams}
    assert ins.arms == ("arm1", "arm2") and ins.format == "mcap"
    assert by["/chatter"]["type"] == "std_msgs/String" and by["/chatter"]["count"] == 3
    assert by["/chatter"]["clock"] == "log"
    assert by["/arm1/pose"]["rate_hz"] == pytest.approx(500.0)
    assert by["/arm1/wrench"]["rate_hz"] == pytest.approx(1000.0)
    assert by["/arm1/wrench"]["t_start"] == pytest.approx(0.0)
    assert by["/arm2/twist"]["n_gaps"] == 1
    assert ins.messages == len(msgs)


def test_inspect_cli_text_and_json(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=100)
    p = mcap_write(tmp_path / "x.mcap", ros_messages(rec))
    r = CliRunner().invoke(main, ["inspect", str(p)])
    assert r.exit_code == 0, r.output
    assert "/arm1/wrench" in r.output and "geometry_msgs/WrenchStamped" in r.output
    assert "arms: arm1" in r.output
    r = CliRunner().invoke(main, ["inspect", str(p), "--json"])
    assert r.exit_code == 0
    d = json.loads(r.stdout)
    assert d["arms"] == ["arm1"]
    assert {s["name"] for s in d["streams"]} == {"/arm1/wrench", "/arm1/pose", "/arm1/twist",
                                                "/arm1/accel"}
    out = tmp_path / "ins.json"
    r = CliRunner().invoke(main, ["inspect", str(p), "--json", "-o", str(out)])
    assert r.exit_code == 0 and json.loads(out.read_text())["messages"] == 400


def test_inspect_csv_logs(tmp_path, rng):
    rec = make_recording(rng, n_arms=2, n=100)
    write_csv(rec, tmp_path / "log.csv")
    ins = inspect_log(tmp_path / "log.csv")
    assert ins.arms == ("arm1", "arm2") and ins.streams[0]["rate_hz"] == pytest.approx(1000.0)
    pj = inspect_log(DATA / "plotjuggler_2arm.csv")
    assert pj.format == "plotjuggler csv" and pj.arms == ("arm1", "arm2")
    assert {s["name"]: s["count"] for s in pj.streams}["/arm1/pose"] == 50
    echo = inspect_log(DATA / "ros2_echo")
    assert echo.format == "ros2 echo csv folder"
    assert {s["name"]: s["rate_hz"] for s in echo.streams}["arm2.twist"] == pytest.approx(50.0)


def test_inspect_truncated_mcap_warns(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=200)
    p = mcap_write(tmp_path / "x.mcap", ros_messages(rec))
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    r = CliRunner().invoke(main, ["inspect", str(p)])
    assert r.exit_code == 0
    assert "warning:" in r.output and "truncated" in r.output


def test_inspect_bad_input_exit_2(tmp_path):
    p = tmp_path / "x.csv"
    p.write_bytes(b"")
    r = CliRunner().invoke(main, ["inspect", str(p)])
    assert r.exit_code == 2 and r.output.startswith("error: ") and r.output.count("\n") == 1
