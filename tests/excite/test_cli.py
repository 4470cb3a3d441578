"""``loadid excite`` through click's runner: files, columns, the grasp, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from loadid_cli.cli import main
from loadid_cli.excite import TRAJECTORY_COLUMNS

FAST = ["--harmonics", "2", "--starts", "1", "--duration", "10", "--period", "10",
        "--sample-rate", "10", "--rate", "20"]


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan") / "plan"
    res = CliRunner().invoke(main, ["excite", "--preset", "thesis-experiment", "-o", str(out),
                                    *FAST])
    assert res.exit_code == 0, res.output
    return out


def _read(path):
    with open(path) as fh:
        header = fh.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1)


def test_files_and_columns(plan_dir):
    for name in ("trajectory.csv", "trajectory.arm1.csv", "trajectory.arm2.csv", "plan.json",
                 "excite.png", "excite.svg"):
        assert (plan_dir / name).is_file()
    header, data = _read(plan_dir / "trajectory.csv")
    assert tuple(header) == TRAJECTORY_COLUMNS
    assert data.shape == (201, 20)
    assert np.allclose(data[[0, -1], 8:], 0.0, atol=1e-12)  # at rest at both ends
    assert np.allclose(np.linalg.norm(data[:, 4:8], axis=1), 1.0)


def test_arm_files_follow_the_grasp(plan_dir):
    _, load = _read(plan_dir / "trajectory.csv")
    _, arm2 = _read(plan_dir / "trajectory.arm2.csv")
    r1 = Rotation.from_quat(load[:, [5, 6, 7, 4]])
    r2 = Rotation.from_quat(arm2[:, [5, 6, 7, 4]])
    # thesis-experiment: arm2 at (0, -0.46, 0) in {1}, turned 180 deg about x
    assert np.allclose(load[:, 1:4] + r1.apply([0.0, -0.46, 0.0]), arm2[:, 1:4], atol=1e-9)
    rel = (r1.inv() * r2).as_matrix()
    assert np.allclose(rel, np.diag([1.0, -1.0, -1.0]), atol=1e-9)
    assert np.allclose(load[:, 11:14], arm2[:, 11:14])


def test_plan_json(plan_dir):
    plan = json.loads((plan_dir / "plan.json").read_text())
    for key in ("criterion", "criterion_value", "O", "sigma_min", "limits", "coefficients",
                "prediction", "reference_motion"):
        assert key in plan
    assert set(plan["prediction"]["std"]) == set(plan["prediction"]["relative_std"])
    assert len(plan["prediction"]["std"]) == 16
    assert np.asarray(plan["coefficients"]["rotvec"]["A"]).shape == (3, 2)
    assert all(v <= 1.0 for v in plan["limit_usage"].values())


def test_compare_prints_the_prediction_of_a_log(tmp_path):
    from loadid_cli.io import write_csv
    from loadid_cli.simulate.engine import simulate
    from loadid_cli.simulate.scenario import load_scenario

    log = tmp_path / "short.csv"
    write_csv(simulate(load_scenario("thesis-sim", duration=1.0)).recording, log)
    res = CliRunner().invoke(main, ["excite", "--compare", str(log), "--mass", "3",
                                    "--com", "-0.5,0,0", "--inertia", "10,10,10", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["reference_motion"]["prediction"]["n_samples"] == 201


@pytest.mark.parametrize("args, message", [
    (["--preset", "thesis-experiment", "--duration", "15", "--period", "10"],
     "not a whole number of base periods"),
    (["--preset", "thesis-experiment", "--max-angle", "1,2"], "expected 1 or 3"),
    (["--from-log", "missing.csv", "--mass", "1", "--box", "1,1,1"], "no such file"),
])
def test_errors_are_one_line(tmp_path, args, message):
    res = CliRunner().invoke(main, ["excite", "-o", str(tmp_path / "p"), *args])
    assert res.exit_code == 2
    assert message in res.output
    assert "Traceback" not in res.output
