"""The vectorised CDR decoder against mcap-ros2-support's generic decoder, on the same bytes."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

from loadid_cli.errors import DataFormatError
from loadid_cli.io.decode_cdr import decode_cdr
from loadid_cli.io.mcap_write import MSGDEFS, encode_stamped
from loadid_cli.io.messages import normalise_type


@functools.cache
def _msgdef(typ: str) -> str:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE).generate_msgdef(typ, ros_version=2)[0]


@functools.cache
def _codec(typ: str):
    text = _msgdef(typ)
    return serialize_dynamic(typ, text)[typ], generate_dynamic(typ, text)[typ]


_frames = st.text(alphabet=st.characters(codec="utf-8", exclude_characters="\x00"),
                  max_size=13)
_f = st.floats(allow_nan=False, allow_infinity=False, width=64)
_stamp = st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 999_999_999))


def _v3(v):
    return {"x": v[0], "y": v[1], "z": v[2]}


def _q(v):
    return {"x": v[0], "y": v[1], "z": v[2], "w": v[3]}


def _header(stamp, frame):
    return {"stamp": {"sec": stamp[0], "nanosec": stamp[1]}, "frame_id": frame}


def _concat(payloads: list[bytes]):
    """All payloads in one buffer at unaligned offsets, as inside an MCAP chunk."""
    buf = bytearray()
    offs, lens = [], []
    for p in payloads:
        buf += b"\xaa" * 3  # record bytes between payloads
        offs.append(len(buf))
        lens.append(len(p))
        buf += p
    return np.frombuffer(bytes(buf), np.uint8), np.array(offs), np.array(lens)


def _build(typ: str, msgs: list[dict]) -> tuple[list[bytes], list]:
    enc, dec = _codec(typ)
    payloads = [bytes(enc(m)) for m in msgs]
    return payloads, [dec(p) for p in payloads]


def _stamp_ns(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(_stamp, _frames, st.lists(_f, min_size=6, max_size=6)), min_size=1,
                max_size=8))
def test_wrench_twist_accel_match_generic_decoder(items):
    for typ, body, a, b in (
        ("geometry_msgs/msg/WrenchStamped", "wrench", "force", "torque"),
        ("geometry_msgs/msg/TwistStamped", "twist", "linear", "angular"),
        ("geometry_msgs/msg/AccelStamped", "accel", "linear", "angular"),
    ):
        msgs = [{"header": _header(s, f), body: {a: _v3(v[:3]), b: _v3(v[3:])}}
                for s, f, v in items]
        payloads, ref = _build(typ, msgs)
        out = decode_cdr(typ, *_concat(payloads))
        ka, kb = ("force", "torque") if body == "wrench" else ("linear", "angular")
        for i, m in enumerate(ref):
            part = getattr(m, body)
            assert out["stamp"][i] == _stamp_ns(m.header)
            assert out[ka][i].tolist() == [getattr(part, a).x, getattr(part, a).y,
                                           getattr(part, a).z]
            assert out[kb][i].tolist() == [getattr(part, b).x, getattr(part, b).y,
                                           getattr(part, b).z]
            if body == "wrench":  # the frame is kept, to check it against the mapped frame
                assert out["frame_id"][i].decode() == m.header.frame_id


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(_stamp, _frames, st.lists(_f, min_size=7, max_size=7)), min_size=1,
                max_size=8))
def test_pose_matches_generic_decoder(items):
    typ = "geometry_msgs/msg/PoseStamped"
    msgs = [{"header": _header(s, f), "pose": {"position": _v3(v[:3]),
                                               "orientation": _q(v[3:])}} for s, f, v in items]
    payloads, ref = _build(typ, msgs)
    out = decode_cdr(typ, *_concat(payloads))
    for i, m in enumerate(ref):
        p, q = m.pose.position, m.pose.orientation
        assert out["position"][i].tolist() == [p.x, p.y, p.z]
        assert out["orientation"][i].tolist() == [q.x, q.y, q.z, q.w]
        assert out["stamp"][i] == _stamp_ns(m.header)


@settings(max_examples=20, deadline=None)
@given(st.lists(st.tuples(_stamp, _frames, st.lists(_f, min_size=37, max_size=37)),
                min_size=1, max_size=5))
def test_imu_matches_generic_decoder(items):
    typ = "sensor_msgs/msg/Imu"
    msgs = [{"header": _header(s, f), "orientation": _q(v[0:4]),
             "orientation_covariance": v[4:13], "angular_velocity": _v3(v[13:16]),
             "angular_velocity_covariance": v[16:25], "linear_acceleration": _v3(v[25:28]),
             "linear_acceleration_covariance": v[28:37]} for s, f, v in items]
    payloads, ref = _build(typ, msgs)
    out = decode_cdr(typ, *_concat(payloads))
    for i, m in enumerate(ref):
        w, a = m.angular_velocity, m.linear_acceleration
        assert out["angular_velocity"][i].tolist() == [w.x, w.y, w.z]
        assert out["linear_acceleration"][i].tolist() == [a.x, a.y, a.z]
        assert out["orientation"][i].tolist() == [m.orientation.x, m.orientation.y,
                                                  m.orientation.z, m.orientation.w]


_tf = st.tuples(_stamp, _frames, _frames, st.lists(_f, min_size=7, max_size=7))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.lists(_tf, max_size=4), min_size=1, max_size=6))
def test_tf_message_matches_generic_decoder(batches):
    typ = "tf2_msgs/msg/TFMessage"
    msgs = [{"transforms": [
        {"header": _header(s, parent), "child_frame_id": child,
         "transform": {"translation": _v3(v[:3]), "rotation": _q(v[3:])}}
        for s, parent, child, v in items]} for items in batches]
    payloads, ref = _build(typ, msgs)
    out = decode_cdr(typ, *_concat(payloads))
    flat = [(i, tf) for i, m in enumerate(ref) for tf in m.transforms]
    assert out["child"].size == len(flat)
    for k, (i, tf) in enumerate(flat):
        assert out["message"][k] == i
        assert out["child"][k].decode() == tf.child_frame_id
        assert out["parent"][k].decode() == tf.header.frame_id
        assert out["stamp"][k] == _stamp_ns(tf.header)
        tr, q = tf.transform.translation, tf.transform.rotation
        assert out["position"][k].tolist() == [tr.x, tr.y, tr.z]
        assert out["orientation"][k].tolist() == [q.x, q.y, q.z, q.w]


@settings(max_examples=20, deadline=None)
@given(st.lists(st.tuples(_stamp, _frames, _frames, st.lists(_f, min_size=7, max_size=7)),
                min_size=1, max_size=6))
def test_transform_stamped_matches_generic_decoder(items):
    typ = "geometry_msgs/msg/TransformStamped"
    msgs = [{"header": _header(s, p), "child_frame_id": c,
             "transform": {"translation": _v3(v[:3]), "rotation": _q(v[3:])}}
            for s, p, c, v in items]
    payloads, ref = _build(typ, msgs)
    out = decode_cdr(typ, *_concat(payloads))
    for i, m in enumerate(ref):
        assert out["child"][i].decode() == m.child_frame_id
        assert out["position"][i].tolist() == [m.transform.translation.x,
                                               m.transform.translation.y,
                                               m.transform.translation.z]


@functools.cache
def _writer_decoder():
    typ = "geometry_msgs/msg/WrenchStamped"
    return generate_dynamic(typ, MSGDEFS[typ])[typ]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2**31 * 10**9 - 1), st.lists(_f, min_size=6, max_size=6)),
                min_size=1, max_size=6), _frames)
def test_writer_payloads_decode_with_generic_decoder(items, frame):
    """loadid's encoder, checked by the independent decoder."""
    stamps = np.array([s for s, _ in items], dtype=np.int64)
    values = np.array([v for _, v in items])
    rows = encode_stamped(stamps, frame, values)
    dec = _writer_decoder()
    for i, row in enumerate(rows):
        m = dec(row.tobytes())
        assert m.header.frame_id == frame
        assert _stamp_ns(m.header) == stamps[i]
        f, t = m.wrench.force, m.wrench.torque
        assert [f.x, f.y, f.z, t.x, t.y, t.z] == values[i].tolist()


def test_stamps_past_int32_seconds_are_refused():
    with pytest.raises(DataFormatError, match="int32"):
        encode_stamped(np.array([2**31 * 10**9]), "a", np.zeros((1, 6)))


def test_big_endian_payload_is_decoded():
    # CDR_BE: same layout, big-endian primitives
    import struct

    fid = b"ft\x00"
    body = struct.pack(">iiI", 7, 9, len(fid)) + fid
    body += b"\x00" * ((-len(body)) % 8) + struct.pack(">6d", 1, 2, 3, 4, 5, 6)
    payload = b"\x00\x00\x00\x00" + body
    out = decode_cdr("geometry_msgs/WrenchStamped", *_concat([payload]))
    assert out["stamp"][0] == 7 * 10**9 + 9
    assert out["torque"][0].tolist() == [4, 5, 6]


def test_short_payload_is_an_error():
    payloads, _ = _build("geometry_msgs/msg/WrenchStamped", [
        {"header": _header((1, 2), "a"), "wrench": {"force": _v3([1, 2, 3]),
                                                     "torque": _v3([4, 5, 6])}}])
    with pytest.raises(DataFormatError, match="too short"):
        decode_cdr("geometry_msgs/WrenchStamped", *_concat([payloads[0][:-8]]))


@pytest.mark.parametrize("name", ["geometry_msgs/msg/WrenchStamped", "geometry_msgs/WrenchStamped",
                                  "geometry_msgs.msg.WrenchStamped"])
def test_type_names_normalise(name):
    assert normalise_type(name) == "geometry_msgs/WrenchStamped"


@pytest.mark.parametrize("frames", [["ft"] * 40, ["ft", "left_ft"] * 20])
def test_equal_and_mixed_payload_lengths_agree_with_generic_decoder(rng, frames):
    # one frame_id for all (one payload length: column slices) or two (per-message cursors)
    typ = "geometry_msgs/msg/TwistStamped"
    vals = rng.normal(size=(len(frames), 6))
    msgs = [{"header": _header((i, 7 * i), f), "twist": {"linear": _v3(v[:3]),
                                                        "angular": _v3(v[3:])}}
            for i, (f, v) in enumerate(zip(frames, vals.tolist(), strict=True))]
    payloads, ref = _build(typ, msgs)
    out = decode_cdr(typ, *_concat(payloads))
    expect = np.array([[m.twist.linear.x, m.twist.linear.y, m.twist.linear.z,
                        m.twist.angular.x, m.twist.angular.y, m.twist.angular.z] for m in ref])
    np.testing.assert_array_equal(np.hstack([out["linear"], out["angular"]]), expect)
    assert out["stamp"].tolist() == [_stamp_ns(m.header) for m in ref]


_joint_names = st.lists(st.text(alphabet="abcdefghij_0123456789", min_size=1, max_size=9),
                        min_size=0, max_size=5, unique=True)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(_stamp, _frames, _joint_names, st.booleans(), st.data()),
                min_size=1, max_size=6))
def test_joint_state_matches_generic_decoder(items):
    typ = "sensor_msgs/msg/JointState"
    msgs = []
    for s, f, names, with_vel, data in items:
        pos = data.draw(st.lists(_f, min_size=len(names), max_size=len(names)))
        vel = data.draw(st.lists(_f, min_size=len(names), max_size=len(names))) \
            if with_vel else []
        msgs.append({"header": _header(s, f), "name": names, "position": pos,
                     "velocity": vel, "effort": []})
    payloads, ref = _build(typ, msgs)
    out = decode_cdr(typ, *_concat(payloads))
    row = 0
    for i, m in enumerate(ref):
        for j, name in enumerate(m.name):
            assert out["message"][row] == i and out["joint"][row].decode() == name
            assert out["stamp"][row] == _stamp_ns(m.header)
            assert out["position"][row] == m.position[j]
            if len(m.velocity):
                assert out["velocity"][row] == m.velocity[j]
            else:
                assert np.isnan(out["velocity"][row])
            row += 1
    assert row == out["joint"].size


def test_joint_state_counts_past_the_payload_are_errors():
    typ = "sensor_msgs/msg/JointState"
    (payload,), _ = _build(typ, [{"header": _header((1, 2), "x"), "name": ["a", "b"],
                                  "position": [1.0, 2.0], "velocity": [], "effort": []}])
    bad = bytearray(payload)
    at = 20  # encapsulation 4, stamp 8, frame_id length 4 and "x\0", aligned to 4: the count
    assert int.from_bytes(bad[at:at + 4], "little") == 2
    bad[at:at + 4] = (2**31).to_bytes(4, "little")
    with pytest.raises(DataFormatError, match="too short"):
        decode_cdr(typ, *_concat([bytes(bad)]))
