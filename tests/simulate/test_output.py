"""Writing runs: CSV, multi-rate MCAP, truth JSON."""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest

from loadid_cli.errors import OutputError
from loadid_cli.io import load
from loadid_cli.simulate.engine import simulate
from loadid_cli.simulate.output import write_log, write_truth
from loadid_cli.simulate.scenario import ScenarioError

from .conftest import scenario


@pytest.fixture(scope="module")
def short():
    return simulate(scenario(duration=0.3, output__rate=200.0))


def test_mcap_streams_at_different_rates(short, tmp_path):
    path = tmp_path / "multi.mcap"
    write_log(short, path, rates={"pose": 100.0, "twist": 100.0})
    rec = load(path)
    ref = short.recording
    # aligned onto the 200 Hz wrench stamps; poses interpolated from the 100 Hz stream
    assert rec.n_samples >= ref.n_samples - 2
    np.testing.assert_allclose(rec.sensor("arm1").force, ref.sensor("arm1").force[:rec.n_samples],
                               atol=1e-8)
    np.testing.assert_allclose(rec.sensor("arm2").position,
                               ref.sensor("arm2").position[:rec.n_samples], atol=1e-4)


def test_csv_refuses_stream_rates_and_unknown_suffixes(short, tmp_path):
    with pytest.raises(ScenarioError, match="per-stream rates need an .mcap"):
        write_log(short, tmp_path / "a.csv", rates={"pose": 100.0})
    with pytest.raises(OutputError, match="a.bag: unknown output format '.bag'"):
        write_log(short, tmp_path / "a.bag")
    assert not list(tmp_path.iterdir())


def test_truth_json_is_complete_and_readable(short, tmp_path):
    path = tmp_path / "t" / "truth.json"
    write_truth(short, path)
    data = json.loads(path.read_text())
    theta = data["theta"]
    assert list(theta)[:10] == ["m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_xz", "I_yy",
                                "I_yz", "I_zz"]
    assert {"arm1/f_x", "arm2/t_z", "lumped/f_z"} <= set(theta)
    # inertia about the sensor origin = about the com + parallel-axis term
    m, c = data["mass"], np.asarray(data["com"])
    i_o = np.asarray(data["inertia_com"]) + m * (c @ c * np.eye(3) - np.outer(c, c))
    np.testing.assert_allclose(data["inertia_origin"], i_o)
    umask = os.umask(0)
    os.umask(umask)
    # the permissions of a normally created file, not the 0600 of the temporary file
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o666 & ~umask
    log = tmp_path / "t" / "log.csv"
    write_log(short, log)
    assert stat.S_IMODE(os.stat(log).st_mode) == 0o666 & ~umask
