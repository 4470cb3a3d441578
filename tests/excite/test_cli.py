"""``loadid excite`` through click's runner: files, columns, the grasp, errors."""

from __future__ import annotations

import json
from pathlib import Path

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


@pytest.mark.slow
def test_files_and_columns(plan_dir):
    for name in ("trajectory.csv", "trajectory.arm1.csv", "trajectory.arm2.csv", "plan.json",
                 "excite.png", "excite.svg"):
        assert (plan_dir / name).is_file()
    header, data = _read(plan_dir / "trajectory.csv")
    assert tuple(header) == TRAJECTORY_COLUMNS
    assert data.shape == (201, 20)
    assert np.allclose(data[[0, -1], 8:], 0.0, atol=1e-12)  # at rest at both ends
    assert np.allclose(np.linalg.norm(data[:, 4:8], axis=1), 1.0)


@pytest.mark.slow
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


@pytest.mark.slow
def test_plan_json(plan_dir):
    plan = json.loads((plan_dir / "plan.json").read_text())
    for key in ("criterion", "criterion_value", "O", "sigma_min", "limits", "coefficients",
                "prediction", "reference_motion"):
        assert key in plan
    assert set(plan["prediction"]["std"]) == set(plan["prediction"]["relative_std"])
    assert len(plan["prediction"]["std"]) == 16
    assert np.asarray(plan["coefficients"]["rotvec"]["A"]).shape == (3, 2)
    assert all(v <= 1.0 for v in plan["limit_usage"].values())
    # the criterion is the worst-se of the prediction; the floors bound its inertia from below
    pred, full = plan["prediction"], plan["prediction_full_covariance_weighting"]
    assert plan["criterion_value"] == pytest.approx(pred["worst_se"])
    floor = plan["inertia_floor"]
    for name in ("I_xx", "I_yy", "I_zz"):
        assert full["std"][name] >= floor["best_weighting"][name]
        assert pred["std"][name] >= full["std"][name] * (1 - 1e-9)
    assert max(pred["std"][n] for n in ("I_xx", "I_yy", "I_zz")) >= \
        floor["worst_of_three_estimator_weighting"]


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



@pytest.mark.parametrize("changes, extra, message", [
    # an estimate of a static log writes null for the inertia it cannot determine: this was
    # an internal LinAlgError
    ({"inertia_com": [[10.0, 0, 0], [0, None, None], [0, None, None]]}, [],
     "key inertia_com has unobservable (null) entries; give it with --mass"),
    ({"mass": None}, [], "key mass is unobservable (null); expected a positive mass"),
    ({"mass": -3.0}, [], "key mass is -3 kg; expected a positive mass"),
    ({}, ["--inertia", "-1,-1,-1"], "is not that of a body that can exist"),
    ({}, ["--inertia", "1,1,5"], "triangle inequalities"),
    ({}, ["--box", "1e300,1,1"], "expected finite moments of a body at most 1000 m"),
    ({}, ["--com", "1e300,0,0"], "expected within 1000 m of the reference sensor"),
])
def test_bad_nominal_load_is_one_line(tmp_path, changes, extra, message):
    d = {"mass": 3.0, "com": [-0.5, 0.0, 0.0],
         "inertia_com": [[10.0, 0, 0], [0, 10.0, 0], [0, 0, 10.0]]}
    d.update(changes)
    nominal = tmp_path / "nominal.json"
    nominal.write_text(json.dumps(d))
    res = CliRunner().invoke(main, ["excite", "--preset", "thesis-sim", "--nominal",
                                    str(nominal), "-o", str(tmp_path / "p"), *extra, *FAST])
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and "internal error" not in res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], res.stderr
    assert not (tmp_path / "p").exists()


def test_a_log_is_read_with_the_map_like_every_command(tmp_path):
    # a recording with its own column names needs --map: excite had no way to give one
    import pandas as pd

    from loadid_cli.io import write_csv
    from loadid_cli.simulate.engine import simulate
    from loadid_cli.simulate.scenario import load_scenario

    canon = tmp_path / "canon.csv"
    write_csv(simulate(load_scenario("thesis-sim", duration=1.0)).recording, canon)
    df = pd.read_csv(canon).rename(columns={"t": "time"})
    df["time"] *= 1000.0
    log = tmp_path / "robot.csv"
    df.to_csv(log, index=False)
    mapping = tmp_path / "robot.toml"
    mapping.write_text('time_unit = "ms"\n[columns]\nt = "time"\n')
    args = ["excite", "--compare", str(log), "--mass", "3", "--com", "-0.5,0,0",
            "--inertia", "10,10,10", "--json"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2 and "missing time column 't'" in res.stderr
    res = CliRunner().invoke(main, [*args, "--map", str(mapping)])
    assert res.exit_code == 0, res.output
    with_map = json.loads(res.stdout)["reference_motion"]["prediction"]
    res = CliRunner().invoke(main, [*args[:2], str(canon), *args[3:]])
    plain = json.loads(res.stdout)["reference_motion"]["prediction"]
    assert with_map["n_samples"] == plain["n_samples"] == 201
    assert with_map["relative_std"].keys() == plain["relative_std"].keys()
    for k, v in plain["relative_std"].items():
        assert with_map["relative_std"][k] == pytest.approx(v, rel=1e-9)


def test_nominal_from_a_urdf_equals_the_same_load_by_options(tmp_path):
    # a CAD model's URDF is the natural nominal load; it was refused as "not JSON"
    urdf = tmp_path / "payload.urdf"
    urdf.write_text('<robot name="r"><link name="load"><inertial><origin xyz="-0.5 0 0"/>'
                    '<mass value="3"/><inertia ixx="10" ixy="0" ixz="0" iyy="10" iyz="0" '
                    'izz="10"/></inertial></link></robot>')
    sim = Path(__file__).resolve().parents[2] / "data" / "thesis-sim.csv"
    base = ["excite", "--preset", "thesis-sim", "--compare", str(sim), "--json"]
    by_file = CliRunner().invoke(main, [*base, "--nominal", str(urdf)])
    assert by_file.exit_code == 0, by_file.output
    by_opts = CliRunner().invoke(main, [*base, "--mass", "3", "--com", "-0.5,0,0",
                                        "--inertia", "10,10,10"])
    assert by_opts.exit_code == 0, by_opts.output
    a = json.loads(by_file.stdout)["reference_motion"]["prediction"]["std"]
    b = json.loads(by_opts.stdout)["reference_motion"]["prediction"]["std"]
    assert a.keys() == b.keys() and all(a[k] == pytest.approx(b[k], rel=1e-9) for k in a)
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link>")
    res = CliRunner().invoke(main, [*base, "--nominal", str(bad)])
    assert res.exit_code == 2 and "bad.urdf: not XML" in res.stderr
