"""The bundled simulated logs in ``data/``: small, and ``loadid estimate`` recovers their truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.io import read_csv

DATA = Path(__file__).resolve().parents[2] / "data"


def _files(name):
    log, truth = DATA / f"{name}.csv", DATA / f"{name}.truth.json"
    if not (log.exists() and truth.exists()):
        pytest.skip(f"{log} not generated (python scripts/make_data.py)")
    return log, json.loads(truth.read_text())


@pytest.mark.parametrize("name", ["thesis-sim", "thesis-experiment"])
def test_bundled_logs_are_small_and_match_their_scenario(name):
    log, truth = _files(name)
    assert log.stat().st_size < (5e6 if name == "thesis-sim" else 10e6)
    assert truth["scenario"]["name"] == name
    rec = read_csv(log)
    assert rec.sensor_names == ("arm1", "arm2")
    assert rec.t[-1] == pytest.approx(truth["scenario"]["duration"])
    # the truth file states the rate of the log it describes (issue 12: it said 200 Hz for the
    # 100 Hz thesis-sim log)
    assert 1.0 / np.median(np.diff(rec.t)) == pytest.approx(truth["scenario"]["output"]["rate"])
    assert truth["contacts"] == []


def test_thesis_sim_log_gives_back_its_truth():
    log, truth = _files("thesis-sim")
    est = BatchLeastSquares().fit(make_problem(read_csv(log))).to_dict()
    assert abs(est["mass"] - truth["mass"]) < 0.005 * truth["mass"]
    assert np.linalg.norm(np.subtract(est["com"], truth["com"])) < 2e-3
    largest = np.linalg.eigvalsh(np.asarray(truth["inertia_com"])).max()
    assert np.abs(np.subtract(est["inertia_com"], truth["inertia_com"])).max() < 0.02 * largest
    np.testing.assert_allclose(est["offsets"]["lumped"], truth["offsets"]["lumped"], atol=0.02)


def test_thesis_experiment_swings_identify_the_mass_not_the_inertia():
    """As in the report (2.3.2): small swings under JR3 noise leave the inertia unobservable."""
    log, truth = _files("thesis-experiment")
    problem = make_problem(read_csv(log), segment=(50.0, np.inf))
    est = BatchLeastSquares().fit(problem).to_dict()
    assert abs(est["mass"] - truth["mass"]) < 4 * est["std"]["mass"]
    assert {"I_xz", "I_yz", "I_zz"} <= set(est["unobservable"])
