"""Issue 15, joint states with a URDF: forward kinematics of ``/joint_states`` gives the pose and
twist of each sensor, the same as the log with pose and twist topics (to 1e-9) and the same
estimate (to 1e-6)."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from click.testing import CliRunner
from ingest_helpers import _typestore, make_recording, ros_messages, rosbag_write

from loadid_cli.cli import main
from loadid_cli.errors import DataFormatError
from loadid_cli.io import load

pytest.importorskip("pinocchio")

# the motion of ingest_helpers.two_axis_motion: R = R_x(θ1) R_y(θ2); arm2 is mounted at
# (0, 0.2, 0) with a yaw of 0.7 rad (make_recording's offsets)
URDF = """<robot name="two_axis">
  <link name="base_link"/><link name="link1"/><link name="link2"/>
  <link name="arm1_ft"/><link name="arm2_ft"/>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="link1"/>
    <axis xyz="1 0 0"/><limit lower="-3" upper="3" effort="1" velocity="10"/></joint>
  <joint name="j2" type="continuous"><parent link="link1"/><child link="link2"/>
    <axis xyz="0 1 0"/></joint>
  <joint name="m1" type="fixed"><parent link="link2"/><child link="arm1_ft"/></joint>
  <joint name="m2" type="fixed"><parent link="link2"/><child link="arm2_ft"/>
    <origin xyz="0 0.2 0" rpy="0 0 0.7"/></joint>
</robot>
"""
MAPPING = ('[urdf]\nfile = "arm.urdf"\n\n[frames]\nfixed = "base_link"\narm1 = "arm1_ft"\n'
           'arm2 = "arm2_ft"\n')


def _joint_states(rec, velocities: bool = True, names=("j1", "j2")):
    T = _typestore().types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    t = rec.t
    th = [0.6 * np.sin(1.3 * t), 0.4 * np.sin(2.1 * t + 0.5)]
    dth = [0.6 * 1.3 * np.cos(1.3 * t), 0.4 * 2.1 * np.cos(2.1 * t + 0.5)]
    ns = np.round(t * 1e9).astype(np.int64)
    out = []
    for i in range(t.size):
        msg = T["sensor_msgs/msg/JointState"](
            header=Header(stamp=Time(sec=int(ns[i]) // 10**9, nanosec=int(ns[i]) % 10**9),
                          frame_id=""),
            name=list(names), position=np.array([th[0][i], th[1][i]]),
            velocity=np.array([dth[0][i], dth[1][i]]) if velocities else np.zeros(0),
            effort=np.zeros(0))
        out.append(("/joint_states", "sensor_msgs/msg/JointState", int(ns[i]), msg))
    return out


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("urdf")
    rec = make_recording(np.random.default_rng(9), n_arms=2, n=300, rate=200.0)
    msgs = ros_messages(rec)
    ref = rosbag_write(root / "ref", msgs)
    keep = [m for m in msgs if not m[0].endswith(("/pose", "/twist"))]
    js = rosbag_write(root / "js", sorted(keep + _joint_states(rec), key=lambda m: m[2]))
    (root / "arm.urdf").write_text(URDF)
    mapping = root / "map.toml"
    mapping.write_text(MAPPING)
    return rec, ref, js, mapping, keep, root


def test_forward_kinematics_equals_the_pose_and_twist_topics(logs):
    _, ref, js, mapping, _, _ = logs
    a, b = load(ref), load(js, mapping)
    np.testing.assert_array_equal(a.t, b.t)
    for sa, sb in zip(a.sensors, b.sensors, strict=True):
        for f in ("position", "linear_velocity", "angular_velocity"):
            np.testing.assert_allclose(getattr(sb, f), getattr(sa, f), rtol=0, atol=1e-9)
        np.testing.assert_allclose(sb.rotation.as_matrix(), sa.rotation.as_matrix(), atol=1e-9)
    assert [s["type"] for s in b.streams if s["role"] in ("pose", "twist")] == \
        ["sensor_msgs/JointState"] * 4


def test_the_same_estimate_through_the_urdf(logs):
    _, ref, js, mapping, _, _ = logs
    ra = CliRunner().invoke(main, ["estimate", str(ref), "--json"])
    rb = CliRunner().invoke(main, ["estimate", str(js), "--map", str(mapping), "--json"])
    assert ra.exit_code == 0 and rb.exit_code == 0, rb.output
    a, b = json.loads(ra.stdout), json.loads(rb.stdout)
    np.testing.assert_allclose(b["mass"], a["mass"], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(b["com"], float), np.asarray(a["com"], float),
                               rtol=1e-6, atol=1e-9)


def test_joint_states_without_velocities_are_differentiated(logs):
    rec, _, _, mapping, keep, root = logs
    p = rosbag_write(root / "novel", sorted(keep + _joint_states(rec, velocities=False),
                                            key=lambda m: m[2]))
    b, a = load(p, mapping), load(logs[1])
    assert any("'j1' has no velocities" in w for w in b.warnings)
    # a Savitzky–Golay derivative of smooth joint angles: close to the true twist inside
    inner = slice(20, -20)
    np.testing.assert_allclose(b.sensors[0].angular_velocity[inner],
                               a.sensors[0].angular_velocity[inner], atol=1e-3)


def test_missing_joint_frame_and_pinocchio_are_one_line_errors(logs, monkeypatch):
    rec, _, _, mapping, keep, root = logs
    p = rosbag_write(root / "renamed", sorted(keep + _joint_states(rec, names=("j1", "jx")),
                                              key=lambda m: m[2]))
    with pytest.raises(DataFormatError, match=r"joint 'j2' of arm.urdf \(it moves 'arm1_ft'\) "
                                              r"is not in the joint states; joints there: j1, jx"):
        load(p, mapping)
    m = root / "bad.toml"
    m.write_text(MAPPING.replace('"arm2_ft"', '"arm3_ft"'))
    with pytest.raises(DataFormatError, match="no link or frame 'arm3_ft'"):
        load(logs[2], m)
    monkeypatch.setitem(sys.modules, "pinocchio", None)  # as if not installed
    r = CliRunner().invoke(main, ["estimate", str(logs[2]), "--map", str(mapping)])
    assert r.exit_code == 2 and "pip install 'loadid[urdf]'" in r.stderr


def test_joint_states_in_a_ros1_and_a_sqlite3_bag(logs):
    """The ROS 1 route decodes JointState from rosbags' message objects, the db3 route from
    CDR: both give the recording of the MCAP route."""
    pytest.importorskip("rosbags")
    from test_bags import _write_db3, _write_ros1

    rec, _, js, mapping, keep, root = logs
    msgs = sorted(keep + _joint_states(rec), key=lambda m: m[2])
    ref = load(js, mapping)
    for path in (_write_ros1(root / "js.bag", msgs), _write_db3(root / "jsdb3", msgs)):
        got = load(path, mapping)
        for sa, sb in zip(ref.sensors, got.sensors, strict=True):
            np.testing.assert_array_equal(sb.position, sa.position)
            np.testing.assert_array_equal(sb.linear_velocity, sa.linear_velocity)
