"""Issue 15, tf trees: the sensor pose composed from ``/tf`` + ``/tf_static`` chains of three
links per arm (two dynamic links and a static sensor mount) gives the same recording and the
same estimate as the log with explicit pose topics."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from ingest_helpers import _typestore, json_numbers, make_recording, ros_messages, rosbag_write
from scipy.spatial.transform import Rotation

from loadid_cli.cli import main
from loadid_cli.errors import DataFormatError
from loadid_cli.io import load
from loadid_cli.io.inspect import format_inspection, inspect_log

MAPPING = '[frames]\nfixed = "base_link"\narm1 = "arm1_ft"\narm2 = "arm2_ft"\n'


def _chain(rec, k: int, rng):
    """Links base -> l1 (dynamic) -> l2 (dynamic) -> ft (static) whose product is the
    recording's pose of sensor k: l1 carries part of the motion, the mount is a fixed offset,
    and l2 is solved so that the product is exact."""
    s = rec.sensors[k]
    n = rec.n_samples
    r_s = Rotation.from_rotvec(rng.normal(scale=0.4, size=3))
    p_s = rng.normal(scale=0.05, size=3)
    r_1 = Rotation.from_rotvec(np.outer(np.sin(rec.t), [0.1, -0.2, 0.3]))
    p_1 = np.column_stack([0.3 * np.cos(rec.t), 0.1 + 0 * rec.t, 0.5 + 0.01 * rec.t])
    # R = R1 R2 Rs, p = p1 + R1 p2 + R1 R2 ps
    r_2 = r_1.inv() * s.rotation * r_s.inv()
    p_2 = r_1.inv().apply(s.position - p_1 - (r_1 * r_2).apply(np.tile(p_s, (n, 1))))
    return (p_1, r_1), (p_2, r_2), (p_s, r_s)


def _tf_messages(rec, seed: int = 7, extra=()):
    T = _typestore().types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    TS, TF = T["geometry_msgs/msg/TransformStamped"], T["geometry_msgs/msg/Transform"]
    Msg = T["tf2_msgs/msg/TFMessage"]

    def ts(ns: int, parent: str, child: str, p, r) -> object:
        q = r.as_quat()
        return TS(header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9),
                                frame_id=parent), child_frame_id=child,
                  transform=TF(translation=V3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                               rotation=Q(x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                          w=float(q[3]))))

    rng = np.random.default_rng(seed)
    chains = [_chain(rec, k, rng) for k in range(len(rec.sensors))]
    ns = np.round(rec.t * 1e9).astype(np.int64)
    out = []
    static = [ts(0, f"arm{k + 1}_link2", f"arm{k + 1}_ft", *c[2]) for k, c in enumerate(chains)]
    out.append(("/tf_static", "tf2_msgs/msg/TFMessage", 0, Msg(transforms=static)))
    for i in range(rec.n_samples):
        tfs = []
        for k, ((p1, r1), (p2, r2), _) in enumerate(chains):
            tfs.append(ts(int(ns[i]), "base_link", f"arm{k + 1}_link1", p1[i], r1[i]))
            tfs.append(ts(int(ns[i]), f"arm{k + 1}_link1", f"arm{k + 1}_link2", p2[i], r2[i]))
        for parent, child in extra:
            tfs.append(ts(int(ns[i]), parent, child, np.zeros(3), Rotation.identity()))
        out.append(("/tf", "tf2_msgs/msg/TFMessage", int(ns[i]), Msg(transforms=tfs)))
    return out


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("tf")
    rec = make_recording(np.random.default_rng(21), n_arms=2, n=300, rate=200.0)
    msgs = ros_messages(rec)
    with_pose = rosbag_write(root / "pose", msgs)
    tf_only = [m for m in msgs if not m[0].endswith("/pose")] + _tf_messages(rec)
    tree = rosbag_write(root / "tree", sorted(tf_only, key=lambda m: m[2]))
    mapping = root / "tree.toml"
    mapping.write_text(MAPPING)
    return rec, with_pose, tree, mapping, msgs, root


def test_tree_pose_equals_the_pose_topic(logs):
    rec, with_pose, tree, mapping, _, _ = logs
    a, b = load(with_pose), load(tree, mapping)
    np.testing.assert_array_equal(a.t, b.t)
    for sa, sb in zip(a.sensors, b.sensors, strict=True):
        np.testing.assert_allclose(sb.position, sa.position, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sb.rotation.as_matrix(), sa.rotation.as_matrix(), rtol=0,
                                   atol=1e-12)
        np.testing.assert_array_equal(sb.force, sa.force)
    pose = [s for s in b.streams if s["name"] == "arm1.pose"][0]
    assert pose["tf_chain"] == ["base_link -> arm1_link1", "arm1_link1 -> arm1_link2",
                                "arm1_link2 -> arm1_ft"]


def test_the_same_estimate_through_the_tree(logs):
    _, with_pose, tree, mapping, _, _ = logs
    ra = CliRunner().invoke(main, ["estimate", str(with_pose), "--json"])
    rb = CliRunner().invoke(main, ["estimate", str(tree), "--map", str(mapping), "--json"])
    assert ra.exit_code == 0 and rb.exit_code == 0, rb.output
    a, b = json_numbers(json.loads(ra.stdout)), json_numbers(json.loads(rb.stdout))
    assert len(a) == len(b) > 20
    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9)


def _write(root, name, rec, msgs, extra=(), drop=None):
    tf = _tf_messages(rec, extra=extra)
    if drop is not None:  # remove one dynamic link from every /tf message
        for _, _, _, m in tf:
            m.transforms = [t for t in m.transforms if t.child_frame_id != drop]
    keep = [m for m in msgs if not m[0].endswith("/pose")]
    return rosbag_write(root / name, sorted(keep + tf, key=lambda m: m[2]))


def test_missing_link_names_the_frames(logs):
    rec, _, _, mapping, msgs, root = logs
    p = _write(root, "missing", rec, msgs, drop="arm2_link1")
    r = CliRunner().invoke(main, ["estimate", str(p), "--map", str(mapping)])
    assert r.exit_code == 2
    line = r.stderr.strip().splitlines()[-1]
    assert "no tf chain from 'base_link' to 'arm2_ft'" in line
    assert "arm2_ft <- arm2_link2 <- arm2_link1" in line and "missing link" in line


def test_two_parents_and_loops_are_errors(logs):
    rec, _, _, _, msgs, root = logs
    p = _write(root, "twoparents", rec, msgs, extra=[("world", "arm1_link2")])
    with pytest.raises(DataFormatError, match="'arm1_link2' has two parents.*'arm1_link1'.*"
                                              "'world'"):
        load(p, root / "tree.toml")
    p = _write(root, "loop", rec, msgs, extra=[("arm1_link1", "base_link")])
    m = root / "world.toml"
    m.write_text('[frames]\nfixed = "world"\narm1 = "arm1_ft"\narm2 = "arm2_ft"\n')
    with pytest.raises(DataFormatError, match="loop: arm1_ft <- arm1_link2 <- arm1_link1 <- "
                                              "base_link <- arm1_link1"):
        load(p, m)
    m.write_text('[frames]\nfixed = "base_link"\narm1 = "nope_ft"\narm2 = "arm2_ft"\n')
    with pytest.raises(DataFormatError, match="frame 'nope_ft' is not in the tf tree"):
        load(root / "tree" / "tree.mcap", m)


def test_inspect_prints_the_tree(logs):
    _, _, tree, mapping, _, _ = logs
    ins = inspect_log(tree, mapping)
    kinds = {(e["parent"], e["child"]): e for e in ins.tf_tree}
    assert kinds[("base_link", "arm1_link1")]["kind"] == "dynamic"
    assert kinds[("base_link", "arm1_link1")]["rate_hz"] == pytest.approx(200.0)
    assert kinds[("arm2_link2", "arm2_ft")]["kind"] == "static"
    text = format_inspection(ins)
    assert "tf tree (parent -> child):" in text
    assert "arm1_link2 -> arm1_ft  static, 1 transform" in text
    assert "base_link -> arm2_link1  dynamic, 300 transforms, 200.0 Hz" in text


def test_suggest_map_for_driver_topic_names(logs, tmp_path):
    """Wrench topics named by their drivers; the poses only in the tf tree."""
    import tomllib

    rec, _, _, _, msgs, root = logs
    rename = {"/arm1/wrench": "/force_torque_sensor_broadcaster/wrench",
              "/arm1/twist": "/force_torque_sensor_broadcaster/twist",
              "/arm1/accel": "/force_torque_sensor_broadcaster/accel",
              "/arm2/wrench": "/netft/data", "/arm2/twist": "/netft/twist",
              "/arm2/accel": "/netft/accel"}
    keep = [(rename.get(t, t), typ, log, m) for t, typ, log, m in msgs
            if not t.endswith("/pose")]
    p = rosbag_write(tmp_path / "drivers", sorted(keep + _tf_messages(rec), key=lambda m: m[2]))
    r = CliRunner().invoke(main, ["inspect", str(p), "--suggest-map"])
    assert r.exit_code == 0, r.output
    text = r.stdout
    parsed = tomllib.loads(text)
    assert parsed["topics"] == {
        "force_torque_sensor_broadcaster.wrench": "/force_torque_sensor_broadcaster/wrench",
        "force_torque_sensor_broadcaster.twist": "/force_torque_sensor_broadcaster/twist",
        "force_torque_sensor_broadcaster.accel": "/force_torque_sensor_broadcaster/accel",
        "netft.wrench": "/netft/data", "netft.twist": "/netft/twist",
        "netft.accel": "/netft/accel"}
    assert parsed["frames"]["fixed"] == "base_link"
    # the leaves of the tree are proposed as the sensor frames, the others listed
    assert parsed["frames"]["netft"] == "arm2_ft" and "one of: arm1_ft, arm1_link1" in text
    m = tmp_path / "map.toml"
    m.write_text(text)
    out = load(p, m)
    assert out.sensor_names == ("force_torque_sensor_broadcaster", "netft")
    ref = load(logs[1])
    np.testing.assert_allclose(out.sensors[1].position, ref.sensors[1].position, atol=1e-12)


def _with_wrench_frame(rec, msgs, frame: str, p=None, r=None):
    """arm1's wrench published in ``frame``, whose pose in arm1_ft is (p, r): the wrench that
    arm1_ft sees, (f, τ), is sent as f_w = rᵀ f, τ_w = rᵀ (τ − p × f)."""
    p = np.zeros(3) if p is None else p
    r = Rotation.identity() if r is None else r
    T = _typestore().types
    V3 = T["geometry_msgs/msg/Vector3"]
    out = []
    for top, typ, log, m in msgs:
        if top == "/arm1/wrench":
            f = np.array([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z])
            t = np.array([m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z])
            fw, tw = r.inv().apply(f), r.inv().apply(t - np.cross(p, f))
            m = type(m)(header=type(m.header)(stamp=m.header.stamp, frame_id=frame),
                        wrench=type(m.wrench)(force=V3(x=fw[0], y=fw[1], z=fw[2]),
                                              torque=V3(x=tw[0], y=tw[1], z=tw[2])))
        out.append((top, typ, log, m))
    return out


def test_wrench_in_another_frame_is_moved_by_the_static_link(logs):
    rec, with_pose, _, mapping, msgs, root = logs
    T = _typestore().types
    p_m = np.array([0.01, -0.02, 0.035])
    r_m = Rotation.from_rotvec([0.1, 0.2, -0.3])
    shifted = _with_wrench_frame(rec, msgs, "arm1_ft_meas", p_m, r_m)
    tf = _tf_messages(rec)
    q = r_m.as_quat()
    mount = T["geometry_msgs/msg/TransformStamped"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                        frame_id="arm1_ft"),
        child_frame_id="arm1_ft_meas",
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=p_m[0], y=p_m[1], z=p_m[2]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))
    tf[0][3].transforms.append(mount)  # on /tf_static
    keep = [m for m in shifted if not m[0].endswith("/pose")]
    p = rosbag_write(root / "meas", sorted(keep + tf, key=lambda m: m[2]))
    got, ref = load(p, mapping), load(with_pose)
    np.testing.assert_allclose(got.sensors[0].force, ref.sensors[0].force, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.sensors[0].torque, ref.sensors[0].torque, rtol=0,
                               atol=1e-12)
    assert any("in frame 'arm1_ft_meas'; moved to the sensor frame 'arm1_ft'" in w
               for w in got.warnings)


@pytest.mark.parametrize("frame,needle", [
    ("arm1_link1", "joined to the sensor frame 'arm1_ft' by the dynamic tf link(s) "
                   "arm1_link1 -> arm1_link2"),
    ("camera_link", "which no chain of tf links joins to the sensor frame 'arm1_ft'"),
])
def test_wrench_frame_that_cannot_be_moved(logs, frame, needle):
    rec, _, _, mapping, msgs, root = logs
    keep = [m for m in _with_wrench_frame(rec, msgs, frame) if not m[0].endswith("/pose")]
    p = rosbag_write(root / f"bad_{frame}", sorted(keep + _tf_messages(rec),
                                                   key=lambda m: m[2]))
    r = CliRunner().invoke(main, ["estimate", str(p), "--map", str(mapping)])
    assert r.exit_code == 2
    (line,) = [x for x in r.stderr.splitlines() if x.startswith("error:")]
    assert needle in line
