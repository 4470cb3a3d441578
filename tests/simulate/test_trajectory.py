"""Following a trajectory file (``--trajectory``): reading, interpolation, closed-loop tracking."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from loadid_cli.cli import main
from loadid_cli.errors import DataFormatError
from loadid_cli.io import read_csv
from loadid_cli.simulate.control import desired_from_trajectory
from loadid_cli.simulate.engine import simulate
from loadid_cli.simulate.scenario import Overrides, ScenarioError, load_scenario, preset_path
from loadid_cli.simulate.trajectory import TRAJECTORY_COLUMNS, Trajectory, read_trajectory

AXIS = np.array([1.0, 2.0, 2.0]) / 3.0  # a fixed rotation axis
LINE = np.array([0.0, 0.6, 0.8])  # a fixed translation direction
P0 = np.array([0.6, 0.1, 1.0])
R0 = Rotation.from_rotvec([0.1, -0.2, 0.3])


def _analytic(t: np.ndarray, amp: float = 0.4, freq: float = 0.5, lin: float = 0.05):
    """Rotation θ(t) = A sin(2πft) about a fixed axis, translation s(t) along a fixed line."""
    w0 = 2 * np.pi * freq
    th, dth, ddth = amp * np.sin(w0 * t), amp * w0 * np.cos(w0 * t), -amp * w0**2 * np.sin(w0 * t)
    s, ds, dds = lin * np.sin(w0 * t), lin * w0 * np.cos(w0 * t), -lin * w0**2 * np.sin(w0 * t)
    rot = Rotation.from_rotvec(th[:, None] * AXIS) * R0
    return {
        "p": P0 + s[:, None] * LINE, "rot": rot, "v": ds[:, None] * LINE,
        "w": dth[:, None] * AXIS, "a": dds[:, None] * LINE, "dw": ddth[:, None] * AXIS,
    }


def _write(path, t: np.ndarray, m: dict, t_offset: float = 0.0) -> None:
    q = m["rot"].as_quat()[:, [3, 0, 1, 2]]  # scalar first
    data = np.column_stack([t + t_offset, m["p"], q, m["v"], m["w"], m["a"], m["dw"]])
    lines = [",".join(TRAJECTORY_COLUMNS)] + [",".join(f"{x:.17g}" for x in row) for row in data]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture
def plan(tmp_path):
    t = np.arange(0, 401) / 100.0  # 4 s at 100 Hz
    path = tmp_path / "trajectory.csv"
    _write(path, t, _analytic(t))
    return path


def test_interpolation_matches_the_analytic_motion(plan):
    traj = read_trajectory(plan)
    assert traj.duration == pytest.approx(4.0)
    t = np.arange(0, 4001) / 1000.0
    d = desired_from_trajectory(traj, t, np.zeros(3))
    m = _analytic(t)
    np.testing.assert_allclose(d.position, m["p"], atol=1e-8)
    np.testing.assert_allclose(d.velocity, m["v"], atol=1e-6)
    np.testing.assert_allclose(d.angular_velocity, m["w"], atol=1e-5)
    np.testing.assert_allclose(d.acceleration, m["a"], atol=1e-3)
    np.testing.assert_allclose(d.angular_acceleration, m["dw"], atol=1e-2)
    err = (Rotation.from_matrix(d.rotation) * m["rot"].inv()).magnitude()
    assert err.max() < 1e-5


@settings(max_examples=20, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))
def test_control_point_moves_rigidly_with_the_load_frame(x, y, z):
    """The control point's twist is the rigid-body transport of the {1} origin's twist."""
    t = np.arange(0, 101) / 50.0
    m = _analytic(t)
    traj = Trajectory(t=t, position=m["p"], rotation=m["rot"], velocity=m["v"],
                      acceleration=m["a"], angular_velocity=m["w"], angular_acceleration=m["dw"])
    point = np.array([x, y, z])
    d = desired_from_trajectory(traj, t, point)  # at the file's own times: exact samples
    rho = m["rot"].apply(point)
    np.testing.assert_allclose(d.position, m["p"] + rho, atol=1e-12)
    np.testing.assert_allclose(d.velocity, m["v"] + np.cross(m["w"], rho), atol=1e-12)
    np.testing.assert_allclose(
        d.acceleration,
        m["a"] + np.cross(m["dw"], rho) + np.cross(m["w"], np.cross(m["w"], rho)), atol=1e-12)
    np.testing.assert_allclose(d.rotation, m["rot"].as_matrix(), atol=1e-12)


def test_the_run_follows_the_trajectory_and_lasts_its_duration(plan, tmp_path):
    out, truth = tmp_path / "run.csv", tmp_path / "run.truth.json"
    res = CliRunner().invoke(main, ["simulate", "--preset", "thesis-sim", "--trajectory",
                                    str(plan), "-o", str(out), "--truth", str(truth)])
    assert res.exit_code == 0, res.output
    rec = read_csv(out)
    assert rec.t[-1] == pytest.approx(4.0)
    ref = rec.reference_stream
    m = _analytic(rec.t)
    # the cooperative controller tracks the planned motion of the load frame {1}
    assert np.abs(ref.position - m["p"]).max() < 2e-3
    assert (ref.rotation * m["rot"].inv()).magnitude().max() < np.deg2rad(0.5)
    assert np.abs(ref.angular_velocity - m["w"]).max() < 0.05
    spec = json.loads(truth.read_text())["scenario"]
    assert spec["motion"]["trajectory"] == str(plan) and spec["duration"] == pytest.approx(4.0)


def test_trajectory_times_may_start_anywhere_and_duration_may_be_shorter(tmp_path):
    t = np.arange(0, 201) / 100.0
    path = tmp_path / "late.csv"
    _write(path, t, _analytic(t), t_offset=100.0)
    sc = load_scenario("thesis-sim", Overrides(trajectory=path, duration=0.5, estimator=False))
    assert sc.duration == 0.5
    np.testing.assert_allclose(sc.initial_position, P0)
    r = simulate(sc)
    assert r.recording.t[-1] == pytest.approx(0.5)
    assert r.max_position_drift < 1e-9
    with pytest.raises(ScenarioError, match="at most the trajectory's 2 s"):
        load_scenario("thesis-sim", Overrides(trajectory=path, duration=3.0))
    with pytest.raises(ScenarioError, match="does not apply to --trajectory"):
        load_scenario("thesis-sim", Overrides(trajectory=path, excite="z"))


def test_scenario_file_may_name_a_trajectory_relative_to_itself(plan, tmp_path):
    toml = tmp_path / "s.toml"
    text = preset_path("thesis-sim").read_text().replace("duration = 30.0", "duration = 0.1")
    toml.write_text(text.replace("[motion]", '[motion]\ntrajectory = "trajectory.csv"'))
    sc = load_scenario(toml)
    assert sc.motion.trajectory is not None and sc.duration == 0.1
    assert sc.motion.trajectory.source == str(plan)


def _damage(path, old: str, new: str, row: int | None = None):
    lines = path.read_text().splitlines()
    if row is None:
        lines[0] = lines[0].replace(old, new)
    else:
        cells = lines[row].split(",")
        cells[TRAJECTORY_COLUMNS.index(old)] = new
        lines[row] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (("qw", "q_w", None), "missing trajectory column(s) qw"),
        (("dwz", "nan", 5), "column dwz, row 6: not a finite number"),
        (("t", "0.0", 3), "column t, row 4: times must increase strictly"),
        (("qw", "3.0", 2), "columns qw,qx,qy,qz, row 3: not a unit quaternion"),
        (("px", "abc", 2), "row 3: not a number"),
    ],
)
def test_damaged_trajectory_files_exit_2_naming_the_column_or_row(plan, tmp_path, damage,
                                                                  message):
    _damage(plan, *damage)
    with pytest.raises(DataFormatError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_trajectory(plan)
    res = CliRunner().invoke(main, ["simulate", "--preset", "thesis-sim", "--trajectory",
                                    str(plan), "-o", str(tmp_path / "x.csv")])
    assert res.exit_code == 2 and message in res.output
    assert "Traceback" not in res.output


@pytest.mark.parametrize("rows", [0, 1])
def test_a_trajectory_needs_two_rows(plan, rows):
    lines = plan.read_text().splitlines()
    plan.write_text("\n".join(lines[:1 + rows]) + "\n")
    with pytest.raises(DataFormatError, match=f"at least 2 rows, found {rows}"):
        read_trajectory(plan)


def test_extra_and_reordered_columns_are_accepted(plan, tmp_path):
    rows = [ln.split(",")[::-1] for ln in plan.read_text().splitlines()]
    rows = [[*r, "extra" if k == 0 else "1.5"] for k, r in enumerate(rows)]
    shuffled = tmp_path / "shuffled.csv"
    shuffled.write_text("\n".join(",".join(r) for r in rows) + "\n")
    a, b = read_trajectory(plan), read_trajectory(shuffled)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.angular_acceleration, b.angular_acceleration)
    np.testing.assert_array_equal(a.rotation.as_quat(), b.rotation.as_quat())


def test_trajectory_and_excite_are_exclusive_and_missing_file_is_named(plan, tmp_path):
    runner = CliRunner()
    res = runner.invoke(main, ["simulate", "--preset", "thesis-sim", "--trajectory", str(plan),
                               "--excite", "z", "-o", str(tmp_path / "x.csv")])
    assert res.exit_code == 2 and "does not apply to --trajectory" in res.output
    res = runner.invoke(main, ["simulate", "--preset", "thesis-sim", "--trajectory",
                               str(tmp_path / "nope.csv"), "-o", str(tmp_path / "x.csv")])
    assert res.exit_code == 2 and "nope.csv: no such trajectory file" in res.output


def test_output_may_not_replace_the_trajectory(plan):
    before = plan.read_bytes()
    res = CliRunner().invoke(main, ["simulate", "--preset", "thesis-sim", "--trajectory",
                                    str(plan), "-o", str(plan)])
    assert res.exit_code == 2 and "refusing to replace it" in res.output
    assert plan.read_bytes() == before
