"""The streaming MCAP reader: its windows joined end to end are ``read_mcap``'s Recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from ingest_helpers import make_recording

from loadid_cli.errors import DataFormatError, OptionError
from loadid_cli.io import load_mapping
from loadid_cli.io.mcap import read_mcap
from loadid_cli.io.mcap_container import iter_parts, scan_mcap
from loadid_cli.io.mcap_stream import McapStream, stream_mcap
from loadid_cli.io.mcap_write import MSGDEFS, encode_stamped, write_mcap, write_mcap_pieces
from loadid_cli.types import Recording

FIELDS = ("force", "torque", "position", "linear_velocity", "angular_velocity",
          "linear_acceleration", "angular_acceleration")


def _joined_equals_whole(stream: McapStream, whole: Recording) -> list[Recording]:
    """Check the contract of the stream against ``read_mcap``; return the windows."""
    parts = list(stream)
    assert parts, "no window"
    t = np.concatenate([p.t for p in parts])
    np.testing.assert_array_equal(t, whole.t)
    for a, b in zip(parts[:-1], parts[1:], strict=True):
        assert a.t[-1] < b.t[0]  # consecutive, non-overlapping
    assert stream.warnings == whole.warnings and stream.streams == whole.streams
    assert stream.reference == whole.reference and stream.sensor_names == whole.sensor_names
    np.testing.assert_array_equal(stream.t, whole.t)
    for p in parts:
        assert p.sensor_names == whole.sensor_names and p.reference == whole.reference
        assert p.source == whole.source and p.streams == whole.streams
        np.testing.assert_array_equal(p.gravity, whole.gravity)
        assert p.warnings == ()
    for i, s in enumerate(whole.sensors):
        for f in FIELDS:
            full = getattr(s, f)
            got = [getattr(p.sensors[i], f) for p in parts]
            if full is None:
                assert all(g is None for g in got), f
                continue
            np.testing.assert_allclose(np.concatenate(got), full, rtol=0, atol=1e-12,
                                       err_msg=f)
        q = np.concatenate([p.sensors[i].rotation.as_matrix() for p in parts])
        np.testing.assert_allclose(q, s.rotation.as_matrix(), rtol=0, atol=1e-12)
    return parts


def _with_gaps(rec: Recording, cuts: list[tuple[float, float]]) -> Recording:
    keep = np.ones(rec.t.size, bool)
    for a, b in cuts:
        keep &= ~((rec.t > a) & (rec.t < b))
    return rec.take(np.flatnonzero(keep))


@pytest.mark.slow
@settings(max_examples=12, deadline=None, phases=[Phase.explicit, Phase.reuse, Phase.generate],
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n_arms=st.integers(1, 2), pose_rate=st.sampled_from([None, 500.0, 333.0, 120.0]),
       twist_rate=st.sampled_from([None, 250.0, 90.0]), window=st.floats(0.05, 2.0),
       gap=st.booleans(), accel=st.booleans(), wall_clock=st.booleans(),
       seed=st.integers(0, 2**16))
def test_windows_join_to_read_mcap(tmp_path_factory, n_arms, pose_rate, twist_rate, window,
                                   gap, accel, wall_clock, seed):
    rng = np.random.default_rng(seed)
    rec = make_recording(rng, n_arms=n_arms, n=2500, accel=accel)
    if gap:
        rec = _with_gaps(rec, [(0.8, 1.1)])
    rates = {k: v for k, v in {"pose": pose_rate, "twist": twist_rate, "accel": 400.0}.items()
             if v is not None}
    path = tmp_path_factory.mktemp("s") / "log.mcap"
    write_mcap(rec, path, rates=rates, chunk_size=8192,
               time_origin_ns=1_700_000_000 * 10**9 if wall_clock else 0)
    whole = read_mcap(path)
    stream = stream_mcap(path, window=window)
    assert stream.streamed, stream.not_streamed
    parts = _joined_equals_whole(stream, whole)
    assert len(parts) == len(stream)
    # each window is the samples of one cell [t0 + k w, t0 + (k + 1) w) of the time base
    bounds = whole.t[0] + window * np.arange(int((whole.t[-1] - whole.t[0]) / window) + 2)
    cell = [np.searchsorted(bounds, p.t, side="right") - 1 for p in parts]
    assert all(c[0] == c[-1] for c in cell)
    assert np.all(np.diff([c[0] for c in cell]) > 0)


def test_the_stream_is_reiterable_and_reads_the_file_each_time(tmp_path, rng):
    path = tmp_path / "log.mcap"
    write_mcap(make_recording(rng, n_arms=2, n=3000), path, rates={"pose": 500.0})
    stream = stream_mcap(path, window=0.5)
    first = [p.t for p in stream]
    second = [p.t for p in stream]
    assert len(first) == 6
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(stream, stream, strict=True):  # two iterations at once do not mix
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_array_equal(a.sensors[1].force, b.sensors[1].force)
    path.write_bytes(path.read_bytes()[:-100])  # the file changes between two readings
    with pytest.raises(DataFormatError, match="changed since it was opened"):
        list(stream)


def _write_messages(path: Path, messages: list[tuple[str, str, int, np.ndarray]],
                    chunk_size: int = 2048, zero_stamps: bool = False) -> None:
    """``(topic, type, stamp_ns, doubles)`` in the given order; each topic on its own channel,
    ``topic#2`` on a second channel of the same topic. The log time is the stamp (the header
    stamp 0 with ``zero_stamps``)."""
    from mcap.writer import CompressionType, Writer

    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD, chunk_size=chunk_size)
        w.start(profile="ros2", library="tests")
        schemas, chans = {}, {}
        for topic, typ, stamp, values in messages:
            if typ not in schemas:
                schemas[typ] = w.register_schema(typ, "ros2msg", MSGDEFS[typ].encode())
            if topic not in chans:
                chans[topic] = w.register_channel(topic.split("#")[0], "cdr", schemas[typ])
            payload = encode_stamped(np.array([0 if zero_stamps else stamp]), "world",
                                     values[None, :])[0]
            w.add_message(chans[topic], log_time=stamp, publish_time=stamp,
                          data=payload.tobytes())
        w.finish()


def _shuffled_log(rng: np.random.Generator, n: int = 1500) -> list:
    """A log whose messages come out of time order, with repeated stamps and one topic on
    two channels (two publishers), as real recorders make them."""
    rec = make_recording(rng, n_arms=1, n=n, accel=False)
    s = rec.sensors[0]
    ns = np.round(rec.t * 1e9).astype(np.int64)
    msgs = []
    for i in range(n):
        msgs.append(("/arm1/wrench", "geometry_msgs/msg/WrenchStamped", int(ns[i]),
                     np.hstack([s.force[i], s.torque[i]])))
        if i % 2 == 0:
            msgs.append(("/arm1/pose" + ("#2" if i % 4 else ""), "geometry_msgs/msg/PoseStamped",
                         int(ns[i]), np.hstack([s.position[i], s.rotation.as_quat()[i]])))
        if i % 3 == 0:
            msgs.append(("/arm1/twist", "geometry_msgs/msg/TwistStamped", int(ns[i]),
                         np.hstack([s.linear_velocity[i], s.angular_velocity[i]])))
    # local disorder: swap neighbours, and repeat some messages
    order = np.arange(len(msgs))
    for k in rng.choice(len(msgs) - 1, size=len(msgs) // 10, replace=False):
        order[k], order[k + 1] = order[k + 1], order[k]
    out = [msgs[k] for k in order]
    for k in rng.choice(len(out), size=20, replace=False):
        out.insert(int(k), out[int(k)])
    return out


@pytest.mark.parametrize("window", [0.07, 0.3, 5.0])
def test_disorder_repeats_and_two_publishers_give_the_same_recording(tmp_path, window):
    rng = np.random.default_rng(7)
    path = tmp_path / "shuffled.mcap"
    _write_messages(path, _shuffled_log(rng))
    whole = read_mcap(path)
    assert any("out of order" in w for w in whole.warnings)
    assert any("repeated stamp" in w for w in whole.warnings)
    assert len(scan_mcap(path).channel_ids["/arm1/pose"]) == 2  # two publishers
    stream = stream_mcap(path, window=window)
    assert stream.streamed
    _joined_equals_whole(stream, whole)


def test_logs_that_need_the_whole_stream_are_read_whole_with_the_same_windows(tmp_path, rng):
    rec = make_recording(rng, n_arms=2, n=2000, accel=False)
    path = tmp_path / "nt.mcap"
    write_mcap(rec, path)
    no_twist = tmp_path / "no_twist.mcap"
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(path, "rb") as src, open(no_twist, "wb") as dst:  # drop the twist topics
        r = make_reader(src)
        w = Writer(dst)
        w.start(profile="ros2", library="tests")
        ids: dict[int, int] = {}
        for schema, channel, message in r.iter_messages():
            if channel.topic.endswith("twist"):
                continue
            if channel.id not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = w.register_channel(channel.topic, "cdr", sid)
            w.add_message(ids[channel.id], message.log_time, message.data, message.publish_time)
        w.finish()
    whole = read_mcap(no_twist)
    stream = stream_mcap(no_twist, window=0.4)
    assert not stream.streamed and "twist of arm1 is differentiated" in stream.not_streamed
    _joined_equals_whole(stream, whole)


def test_values_that_the_reader_rejects_give_its_error(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=500)
    force = rec.sensors[0].force.copy()
    force[123, 1] = np.nan
    from dataclasses import replace

    bad = Recording(t=rec.t, sensors=(replace(rec.sensors[0], force=force),),
                    reference="arm1")
    path = tmp_path / "nan.mcap"
    write_mcap(bad, path)
    with pytest.raises(DataFormatError) as whole:
        read_mcap(path)
    with pytest.raises(DataFormatError) as streamed:
        stream_mcap(path)
    assert str(streamed.value) == str(whole.value) and "123" in str(whole.value)
    dropped = stream_mcap(path, drop_nan=True, window=0.1)
    assert not dropped.streamed
    _joined_equals_whole(dropped, read_mcap(path, drop_nan=True))


def test_mapping_errors_are_those_of_read_mcap(tmp_path, rng):
    path = tmp_path / "log.mcap"
    write_mcap(make_recording(rng, n_arms=2, n=300), path)
    m = tmp_path / "m.toml"
    m.write_text('[alignment]\nbase = "arm3.wrench"\n')
    mapping = load_mapping(m)
    with pytest.raises(Exception) as whole:
        read_mcap(path, mapping)
    with pytest.raises(type(whole.value)) as streamed:
        stream_mcap(path, mapping)
    assert str(streamed.value) == str(whole.value)
    with pytest.raises(OptionError, match="window"):
        stream_mcap(path, window=0.0)


def test_a_mapped_base_and_reference_stream_like_the_whole(tmp_path, rng):
    path = tmp_path / "log.mcap"
    write_mcap(make_recording(rng, n_arms=2, n=2000), path, rates={"pose": 400.0})
    m = tmp_path / "m.toml"
    m.write_text('[alignment]\nbase = "arm2.pose"\nmax_gap = 0.05\n')
    mapping = load_mapping(m)
    whole = read_mcap(path, mapping, reference="arm2")
    _joined_equals_whole(stream_mcap(path, mapping, reference="arm2", window=0.3), whole)


def test_log_time_and_zero_stamps_stream_like_the_whole(tmp_path):
    """``time_source = "log"`` takes the log times; zero header stamps fall back to them."""
    rng = np.random.default_rng(3)
    msgs = [(topic, typ, stamp, v) for topic, typ, stamp, v in _shuffled_log(rng, n=800)]
    path = tmp_path / "log.mcap"
    _write_messages(path, msgs)
    m = tmp_path / "m.toml"
    m.write_text('time_source = "log"\n')
    mapping = load_mapping(m)
    stream = stream_mcap(path, mapping, window=0.2)
    assert stream.streamed
    _joined_equals_whole(stream, read_mcap(path, mapping))
    zero = tmp_path / "zero.mcap"
    _write_messages(zero, [(topic, typ, stamp, v) for topic, typ, stamp, v in msgs],
                    zero_stamps=True)
    whole = read_mcap(zero)
    assert any("zero header stamps" in w for w in whole.warnings)
    stream = stream_mcap(zero, window=0.2)
    assert not stream.streamed and "zero header stamps" in stream.not_streamed
    _joined_equals_whole(stream, whole)


def test_iter_parts_gives_the_parts_of_scan_mcap(tmp_path, rng):
    path = tmp_path / "log.mcap"
    write_mcap(make_recording(rng, n_arms=2, n=3000), path, chunk_size=4096)
    scan = scan_mcap(path)
    got: dict[str, list] = {}
    for ch, _, part in iter_parts(path, lambda topic, schema: True):
        if part is not None:
            got.setdefault(ch.topic, []).append(part["stamp"])
    assert set(got) == set(scan.channels)
    for topic, parts in got.items():
        np.testing.assert_array_equal(np.concatenate(parts), scan.channels[topic].fields["stamp"])


def test_batched_chunks_decode_as_chunk_by_chunk(tmp_path, rng):
    """Many small chunks (decoded in batches) and one big chunk give the same arrays."""
    rec = make_recording(rng, n_arms=2, n=4000)
    small, big = tmp_path / "small.mcap", tmp_path / "big.mcap"
    write_mcap(rec, small, chunk_size=2048, rates={"pose": 300.0})
    write_mcap(rec, big, chunk_size=1 << 26, rates={"pose": 300.0})
    a, b = scan_mcap(small), scan_mcap(big)
    assert a.messages == b.messages
    for topic, ch in a.channels.items():
        np.testing.assert_array_equal(ch.log_time, b.channels[topic].log_time)
        for k, v in ch.fields.items():
            np.testing.assert_array_equal(v, b.channels[topic].fields[k], err_msg=k)


def test_pieces_write_the_log_of_the_whole(tmp_path, rng):
    rec = make_recording(rng, n_arms=2, n=3000)
    whole, pieces = tmp_path / "whole.mcap", tmp_path / "pieces.mcap"
    write_mcap(rec, whole)
    write_mcap_pieces((rec.take(slice(a, a + 1000)) for a in range(0, 3000, 1000)), pieces)
    a, b = read_mcap(whole), read_mcap(pieces)
    np.testing.assert_array_equal(a.t, b.t)
    for sa, sb in zip(a.sensors, b.sensors, strict=True):
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(sa, f), getattr(sb, f))


def test_small_batches_decode_the_same_and_raise_the_same_error(tmp_path, rng, monkeypatch):
    """Many batches (decoded by the worker thread while the next chunks are read) give the
    arrays of one batch, and a payload that cannot be decoded the same error."""
    from mcap.writer import Writer

    import loadid_cli.io.mcap_container as container

    path = tmp_path / "log.mcap"
    # 8000 messages in chunks of 2 kB: some 400 chunks, a batch every two chunks below
    write_mcap(make_recording(rng, n_arms=2, n=1000), path, chunk_size=2048)
    whole = scan_mcap(path)
    bad = tmp_path / "bad.mcap"
    with open(bad, "wb") as fh:
        w = Writer(fh, chunk_size=2048)
        w.start(profile="ros2", library="tests")
        sid = w.register_schema("geometry_msgs/msg/WrenchStamped", "ros2msg",
                                MSGDEFS["geometry_msgs/msg/WrenchStamped"].encode())
        cid = w.register_channel("/arm1/wrench", "cdr", sid)
        good = encode_stamped(np.arange(2000) * 10**6, "arm1", rng.normal(size=(2000, 6)))
        for i, payload in enumerate(good):
            data = payload.tobytes() if i != 1500 else payload.tobytes()[:30]  # one too short
            w.add_message(cid, log_time=i * 10**6, data=data, publish_time=i * 10**6)
        w.finish()
    with pytest.raises(DataFormatError) as one_batch:
        scan_mcap(bad)
    monkeypatch.setattr(container, "_BATCH", 4096)
    small = scan_mcap(path)
    for topic, ch in whole.channels.items():
        np.testing.assert_array_equal(ch.log_time, small.channels[topic].log_time)
        for k, v in ch.fields.items():
            np.testing.assert_array_equal(v, small.channels[topic].fields[k], err_msg=k)
    with pytest.raises(DataFormatError) as many_batches:
        scan_mcap(bad)
    assert str(many_batches.value) == str(one_batch.value)
    assert "cannot be decoded" in str(one_batch.value)
