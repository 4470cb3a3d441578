"""Reading ROS 2 MCAP logs written by independent writers (rosbags, mcap + mcap-ros2-support)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ingest_helpers import _typestore, make_recording, mcap_write, ros_messages, rosbag_write
from scipy.spatial.transform import Rotation

from loadid_cli.errors import DataFormatError
from loadid_cli.io import load, load_mapping, read_csv, write_csv
from loadid_cli.io.mcap import read_mcap

FIELDS = ("force", "torque", "position", "linear_velocity", "angular_velocity",
          "linear_acceleration", "angular_acceleration")


def _same_arrays(a, b):
    assert a.sensor_names == b.sensor_names
    for sa, sb in zip(a.sensors, b.sensors, strict=True):
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(sa, f), getattr(sb, f), err_msg=f)
        np.testing.assert_allclose(sa.rotation.as_matrix(), sb.rotation.as_matrix(),
                                   rtol=0, atol=1e-15)


def _mapping(tmp_path: Path, text: str):
    p = tmp_path / "map.toml"
    p.write_text(text)
    return load_mapping(p)


def test_rosbags_file_reads_back_exactly(recording, rosbag_mcap):
    rec = read_mcap(rosbag_mcap)
    _same_arrays(recording, rec)
    np.testing.assert_allclose(rec.t, recording.t, rtol=0, atol=1e-12)
    assert rec.reference == "arm1" and rec.warnings == ()
    names = [s["name"] for s in rec.streams]
    assert names == [f"arm{k}.{r}" for k in (1, 2) for r in ("wrench", "pose", "twist",
                                                               "accel")]
    w = rec.streams[0]
    assert w["topic"] == "/arm1/wrench" and w["type"] == "geometry_msgs/WrenchStamped"
    assert w["count"] == recording.n_samples and w["n_gaps"] == 0
    assert w["rate_hz"] == pytest.approx(1000.0)


def test_rosbag2_folder_is_read_through_load(recording, rosbag_mcap):
    _same_arrays(recording, load(rosbag_mcap.parent))


@pytest.mark.parametrize("kw", [dict(compression="zstd"), dict(compression="lz4"),
                                dict(compression="none"), dict(chunked=False),
                                dict(encoding="json"), dict(serializer="mcap_ros2")])
def test_every_container_variant_gives_the_same_arrays(tmp_path, rng, kw):
    rec = make_recording(rng, n_arms=2, n=200)
    p = mcap_write(tmp_path / "x.mcap", ros_messages(rec), **kw)
    out = read_mcap(p)
    _same_arrays(rec, out)
    assert out.warnings == ()


def test_csv_and_mcap_give_the_same_estimate(tmp_path, rng):
    from loadid_cli.estimators.base import make_problem
    from loadid_cli.estimators.batch import BatchLeastSquares

    rec = make_recording(rng, n_arms=2, n=2000)
    write_csv(rec, tmp_path / "log.csv")
    from_csv = read_csv(tmp_path / "log.csv")
    bag = rosbag_write(tmp_path / "bag", ros_messages(from_csv))
    from_mcap = load(bag)
    _same_arrays(from_csv, from_mcap)
    for model in ("net", "stacked"):
        a = BatchLeastSquares().fit(make_problem(from_csv, model=model)).to_dict()
        b = BatchLeastSquares().fit(make_problem(from_mcap, model=model)).to_dict()
        assert a["unobservable"] == b["unobservable"]
        for k, v in a["theta"].items():
            if v is None:
                assert b["theta"][k] is None
            else:
                assert b["theta"][k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
        assert b["mass"] == pytest.approx(a["mass"], rel=1e-9)


def test_multi_rate_streams_are_interpolated_and_never_extrapolated(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=601)
    p = rosbag_write(tmp_path / "bag", ros_messages(rec, rates={"pose": 2, "twist": 4,
                                                                "accel": 4}))
    out = read_mcap(p)
    # the time base is the wrench stamps that the 250 Hz streams cover: no extrapolation
    assert out.t[0] == pytest.approx(0.0) and out.t[-1] == pytest.approx(0.6)
    src = rec.sensors[0]
    got = out.sensors[0]
    i2 = np.arange(0, 601, 2)
    i4 = np.arange(0, 601, 4)
    t = rec.t
    # linear interpolation between the published samples, by hand
    k = np.clip(np.searchsorted(t[i4], out.t, side="right") - 1, 0, i4.size - 2)
    s = (out.t - t[i4][k]) / (t[i4][k + 1] - t[i4][k])
    v = src.angular_velocity
    expect = v[i4][k] + s[:, None] * (v[i4][k + 1] - v[i4][k])
    np.testing.assert_allclose(got.angular_velocity, expect, rtol=0, atol=1e-12)
    # slerp: r0 * exp(s * log(r0⁻¹ r1)), by hand
    k = np.clip(np.searchsorted(t[i2], out.t, side="right") - 1, 0, i2.size - 2)
    s = (out.t - t[i2][k]) / (t[i2][k + 1] - t[i2][k])
    r0, r1 = src.rotation[i2][k], src.rotation[i2][k + 1]
    expect_r = r0 * Rotation.from_rotvec(s[:, None] * (r0.inv() * r1).as_rotvec())
    assert np.max((expect_r.inv() * got.rotation).magnitude()) < 1e-12
    rates = {d["name"]: d["rate_hz"] for d in out.streams}
    assert rates["arm1.pose"] == pytest.approx(500.0)
    assert rates["arm1.twist"] == pytest.approx(250.0)


def test_base_samples_past_a_stream_end_are_dropped_with_a_warning(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=300)
    msgs = [m for m in ros_messages(rec)
            if not (m[0] == "/arm1/pose" and m[2] > 0.2 * 1e9)]
    out = read_mcap(mcap_write(tmp_path / "x.mcap", msgs))
    assert out.t[-1] <= 0.2 + 1e-12
    assert any("outside the time span of arm1.pose" in w for w in out.warnings)


def test_gaps_are_reported_and_not_interpolated_across(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=1000)
    msgs = [m for m in ros_messages(rec)
            if not (m[0] == "/arm1/twist" and 0.4e9 < m[2] < 0.5e9)]
    p = mcap_write(tmp_path / "x.mcap", msgs)
    out = read_mcap(p)
    assert not np.any((out.t > 0.4 + 1e-9) & (out.t < 0.5 - 1e-9))
    assert any("arm1.twist has 1 gap" in w for w in out.warnings)
    twist = [d for d in out.streams if d["name"] == "arm1.twist"][0]
    assert twist["n_gaps"] == 1 and twist["gaps"][0] == pytest.approx([0.4, 0.5])
    # a longer limit interpolates across it, without dropping samples
    out2 = read_mcap(p, _mapping(tmp_path, "[alignment]\nmax_gap = 0.2\n"))
    assert out2.n_samples == rec.n_samples


def test_log_time_and_wall_clock_origin(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=200)
    origin = 1_700_000_000 * 10**9
    msgs = ros_messages(rec, stamp_offset_ns=origin, log_delay_ns=3_000_000)
    p = mcap_write(tmp_path / "x.mcap", msgs)
    out = read_mcap(p)
    np.testing.assert_allclose(out.t, rec.t, rtol=0, atol=1e-9)
    assert out.streams[0]["time_origin_ns"] == origin
    out_log = read_mcap(p, _mapping(tmp_path, 'time_source = "log"\n'))
    assert out_log.streams[0]["time_origin_ns"] == origin + 3_000_000
    np.testing.assert_allclose(out_log.t, rec.t, rtol=0, atol=1e-9)


def test_zero_header_stamps_fall_back_to_log_time(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=100)
    msgs = ros_messages(rec, stamp_offset_ns=0)
    for _, _, _, m in msgs:
        m.header.stamp.sec = 0
        m.header.stamp.nanosec = 0
    out = read_mcap(mcap_write(tmp_path / "x.mcap", msgs))
    assert out.n_samples == 100
    assert any("zero header stamps" in w for w in out.warnings)


def test_topics_mapping_and_conventions(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=200)
    s = rec.sensors[0]
    rename = {"/arm1/wrench": "/ft/left/data", "/arm1/pose": "/left/tool_pose",
              "/arm1/twist": "/left/tool_twist", "/arm1/accel": "/left/accel"}
    msgs = []
    for topic, typ, log, m in ros_messages(rec):
        if topic == "/arm1/wrench":  # the device reports the wrench on the sensor
            m.wrench.force.x, m.wrench.force.y, m.wrench.force.z = -m.wrench.force.x, \
                -m.wrench.force.y, -m.wrench.force.z
            m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z = -m.wrench.torque.x, \
                -m.wrench.torque.y, -m.wrench.torque.z
        msgs.append((rename[topic], typ, log, m))
    p = mcap_write(tmp_path / "x.mcap", msgs)
    mp = _mapping(tmp_path, """
wrench = "on-sensor"
[topics]
left.wrench = "/ft/left/data"
left.pose = "/left/tool_pose"
left.twist = "/left/tool_twist"
left.accel = "/left/accel"
""")
    out = read_mcap(p, mp)
    assert out.sensor_names == ("left",)
    np.testing.assert_array_equal(out.sensors[0].force, s.force)
    np.testing.assert_array_equal(out.sensors[0].torque, s.torque)


def test_twist_in_sensor_axes_is_rotated(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=100)
    s = rec.sensors[0]
    inv = s.rotation.inv()
    msgs = []
    for i, (topic, typ, log, m) in enumerate(ros_messages(rec)):
        if topic in ("/arm1/twist", "/arm1/accel"):
            k = i // 4
            body = m.twist if topic.endswith("twist") else m.accel
            for part in ("linear", "angular"):
                v = np.array([getattr(getattr(body, part), c) for c in "xyz"])
                vs = inv[k].apply(v)
                for c, x in zip("xyz", vs, strict=True):
                    setattr(getattr(body, part), c, float(x))
        msgs.append((topic, typ, log, m))
    out = read_mcap(mcap_write(tmp_path / "x.mcap", msgs),
                    _mapping(tmp_path, 'twist_frame = "sensor"\n'))
    np.testing.assert_allclose(out.sensors[0].angular_velocity, s.angular_velocity, atol=1e-12)
    np.testing.assert_allclose(out.sensors[0].linear_acceleration, s.linear_acceleration,
                               atol=1e-12)


def _tf_messages(rec, child="arm1_ft"):
    T = _typestore().types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    s = rec.sensors[0]
    q = s.rotation.as_quat()
    out = []
    for i, ns in enumerate(np.round(rec.t * 1e9).astype(np.int64).tolist()):
        hdr = Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="world")
        tfs = [T["geometry_msgs/msg/TransformStamped"](
            header=hdr, child_frame_id=name,
            transform=T["geometry_msgs/msg/Transform"](
                translation=V3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                rotation=Q(x=float(r[0]), y=float(r[1]), z=float(r[2]), w=float(r[3]))))
            for name, p, r in (("base_link", [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0]),
                               (child, s.position[i], q[i]))][:: 1 if i % 2 else -1]
        out.append(("/tf", "tf2_msgs/msg/TFMessage", ns,
                    T["tf2_msgs/msg/TFMessage"](transforms=tfs)))
    return out


@pytest.mark.parametrize("encoding", ["cdr", "json"])
def test_pose_from_tf_child_frame(tmp_path, rng, encoding):
    rec = make_recording(rng, n_arms=1, n=150)
    msgs = [m for m in ros_messages(rec) if m[0] != "/arm1/pose"] + _tf_messages(rec)
    msgs.sort(key=lambda m: m[2])
    p = mcap_write(tmp_path / "x.mcap", msgs, encoding=encoding)
    with pytest.raises(DataFormatError, match="no topic for pose"):
        read_mcap(p)
    out = read_mcap(p, _mapping(tmp_path, '[frames]\narm1 = "arm1_ft"\n'))
    _same_arrays(rec, out)
    out2 = read_mcap(p, _mapping(tmp_path, '[frames.arm1]\nchild = "arm1_ft"\n'
                                           'parent = "world"\n'))
    _same_arrays(rec, out2)
    with pytest.raises(DataFormatError, match="child frames present: arm1_ft, base_link"):
        read_mcap(p, _mapping(tmp_path, '[frames]\narm1 = "tool0"\n'))


def test_imu_gives_angular_velocity_and_acceleration(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=400)
    s = rec.sensors[0]
    T = _typestore().types
    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    inv = s.rotation.inv()
    g = np.array([0.0, 0.0, -9.81])
    w_s = inv.apply(s.angular_velocity)
    f_s = inv.apply(s.linear_acceleration - g)  # an accelerometer's specific force
    msgs = []
    for topic, typ, log, m in ros_messages(rec):
        if topic == "/arm1/wrench":
            msgs.append((topic, typ, log, m))
            i = int(round(log * 1e-6))
            imu = T["sensor_msgs/msg/Imu"](
                header=m.header, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.zeros(9),
                angular_velocity=V3(x=float(w_s[i, 0]), y=float(w_s[i, 1]), z=float(w_s[i, 2])),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=V3(x=float(f_s[i, 0]), y=float(f_s[i, 1]),
                                       z=float(f_s[i, 2])),
                linear_acceleration_covariance=np.zeros(9))
            msgs.append(("/arm1/imu", "sensor_msgs/msg/Imu", log, imu))
        elif topic == "/arm1/pose":
            msgs.append((topic, typ, log, m))
    out = read_mcap(mcap_write(tmp_path / "x.mcap", msgs))
    got = out.sensors[0]
    np.testing.assert_allclose(got.angular_velocity, s.angular_velocity, atol=1e-12)
    np.testing.assert_allclose(got.linear_acceleration, s.linear_acceleration, atol=1e-12)
    assert got.angular_acceleration is None
    # no twist: v is differentiated from the positions (Savitzky–Golay)
    np.testing.assert_allclose(got.linear_velocity[20:-20], s.linear_velocity[20:-20],
                               atol=1e-4)


def test_not_mcap_is_one_clear_error(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_text("t,arm1.fx\n")
    with pytest.raises(DataFormatError, match="not an MCAP file"):
        read_mcap(p)


def test_missing_topic_lists_the_topics_present(tmp_path, rosbag_mcap):
    mp = _mapping(tmp_path, '[topics]\n"arm1.wrench" = "/nope"\n"arm1.pose" = "/arm1/pose"\n'
                            '"arm1.twist" = "/arm1/twist"\n')
    with pytest.raises(DataFormatError) as err:
        read_mcap(rosbag_mcap, mp)
    msg = str(err.value)
    assert "/nope" in msg and "/arm1/wrench, /arm1/pose" not in msg
    assert "topics present: /arm1/accel, /arm1/pose, /arm1/twist, /arm1/wrench" in msg
    assert "\n" not in msg


def test_unknown_schema_on_a_role_is_an_error(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=20)
    T = _typestore().types
    msgs = [m for m in ros_messages(rec) if m[0] != "/arm1/twist"]
    msgs += [("/arm1/twist", "std_msgs/msg/String", int(i * 1e6), T["std_msgs/msg/String"](
        data="hello")) for i in range(20)]
    with pytest.raises(DataFormatError, match="has type std_msgs/String; expected "
                                              "geometry_msgs/TwistStamped"):
        read_mcap(mcap_write(tmp_path / "x.mcap", msgs))


def test_no_sensor_topics(tmp_path):
    T = _typestore().types
    msgs = [("/chatter", "std_msgs/msg/String", i, T["std_msgs/msg/String"](data="x"))
            for i in range(3)]
    with pytest.raises(DataFormatError, match="no sensor topics found.*topics present: /chatter"):
        read_mcap(mcap_write(tmp_path / "x.mcap", msgs))


def test_estimate_cli_on_mcap_errors_in_one_line(tmp_path):
    from click.testing import CliRunner

    from loadid_cli.cli import main

    p = tmp_path / "bad.mcap"
    p.write_bytes(b"\x89MCAP0\r\n" + b"\x01" * 5)
    res = CliRunner().invoke(main, ["estimate", str(p)])
    assert res.exit_code == 2
    assert res.output.count("\n") == 1 and "no sensor topics found" in res.output


def test_nan_values_are_rejected_or_dropped(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=100)
    msgs = ros_messages(rec)
    wrench = [m for m in msgs if m[0] == "/arm1/wrench"]
    wrench[7][3].wrench.torque.y = float("nan")
    p = mcap_write(tmp_path / "x.mcap", msgs)
    with pytest.raises(DataFormatError, match=r"topic /arm1/wrench has NaN or inf values in "
                                              r"message\(s\) 7 .*--drop-nan"):
        load(p)
    out = load(p, drop_nan=True)
    assert out.n_samples == 99 and 0.007 not in out.t.round(9).tolist()
    assert any("dropped 1 message(s) of topic /arm1/wrench" in w for w in out.warnings)


def test_partial_topics_mapping_keeps_default_names(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=50)
    msgs = [(("/ft" if t == "/arm1/wrench" else t), ty, lg, m)
            for t, ty, lg, m in ros_messages(rec)]
    out = read_mcap(mcap_write(tmp_path / "x.mcap", msgs),
                    _mapping(tmp_path, '[topics]\n"arm1.wrench" = "/ft"\n'))
    _same_arrays(rec, out)


def test_one_topic_on_two_channels_is_one_stream(tmp_path, rng):
    from ingest_helpers import to_dict
    from mcap.writer import Writer
    from mcap_ros2._dynamic import serialize_dynamic

    from loadid_cli.io.mcap_write import MSGDEFS

    rec = make_recording(rng, n_arms=1, n=60)
    p = tmp_path / "two.mcap"
    with open(p, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="tests")
        ids, encs = {}, {}
        for topic, typ, log, m in ros_messages(rec):
            if typ not in encs:
                sid = w.register_schema(typ, "ros2msg", MSGDEFS[typ].encode())
                encs[typ] = (sid, serialize_dynamic(typ, MSGDEFS[typ])[typ])
            second = topic == "/arm1/wrench" and log >= 30 * 10**6
            key = (topic, second)
            if key not in ids:
                ids[key] = w.register_channel(topic, "cdr", encs[typ][0])
            w.add_message(ids[key], log_time=log, publish_time=log,
                          data=bytes(encs[typ][1](to_dict(m))))
        w.finish()
    _same_arrays(rec, read_mcap(p))


def test_twist_is_differentiated_from_the_pose_when_missing(tmp_path, rng):
    rec = make_recording(rng, n_arms=2, n=2000)
    msgs = [m for m in ros_messages(rec) if not m[0].endswith(("/twist", "/accel"))]
    out = read_mcap(mcap_write(tmp_path / "x.mcap", msgs))
    assert any("twist was differentiated from the pose" in w for w in out.warnings)
    for a, b in zip(rec.sensors, out.sensors, strict=True):
        # smooth motion at 1 kHz: the Savitzky–Golay derivative is accurate inside the log
        inner = slice(100, -100)
        np.testing.assert_allclose(b.angular_velocity[inner], a.angular_velocity[inner],
                                   atol=1e-5)
        np.testing.assert_allclose(b.linear_velocity[inner], a.linear_velocity[inner],
                                   atol=1e-5)
        assert b.linear_acceleration is None


def test_pose_angular_velocity_about_a_fixed_axis():
    from loadid_cli.frames import DerivativeSettings
    from loadid_cli.io.assemble import pose_angular_velocity

    t = np.arange(0, 4, 1e-3)
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    angle = 3.0 * t + 0.5 * t**2  # ω = (3 + t) axis, past π so the quaternion sign flips
    rot = Rotation.from_rotvec(np.outer(angle, axis)) * Rotation.from_rotvec([0.3, 0.0, 0.1])
    w = pose_angular_velocity(t, rot, DerivativeSettings())
    # a cubic Savitzky–Golay fit has a bias that grows with the window (quaternion
    # components turn at up to 3.5 rad/s here): small at 0.05 s, negligible at 11 samples
    np.testing.assert_allclose(w[50:-50], np.outer(3.0 + t, axis)[50:-50], rtol=1e-5,
                               atol=1e-9)
    w = pose_angular_velocity(t, rot, DerivativeSettings(window=0.011, order=3))
    np.testing.assert_allclose(w[50:-50], np.outer(3.0 + t, axis)[50:-50], rtol=1e-8,
                               atol=1e-9)
