"""loadid's MCAP writer, checked by mcap-ros2-support's decoder and by a round trip."""

from __future__ import annotations

import numpy as np
import pytest
from ingest_helpers import make_recording

from loadid_cli.errors import DataFormatError
from loadid_cli.io import load_mapping
from loadid_cli.io.mcap import read_mcap
from loadid_cli.io.mcap_write import write_mcap


def _generic(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    with open(path, "rb") as fh:
        for _, ch, msg, dec in make_reader(fh, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            out.setdefault(ch.topic, []).append((msg.log_time, dec))
    return out


def test_generic_decoder_reads_what_the_writer_wrote(tmp_path, rng):
    rec = make_recording(rng, n_arms=2, n=120)
    rec = type(rec)(t=rec.t, sensors=rec.sensors, reference="arm1",
                    extras={"desired_wz": rng.normal(size=120)})
    p = tmp_path / "w.mcap"
    write_mcap(rec, p, rates={"pose": 500, "arm2.twist": 250})
    msgs = _generic(p)
    assert sorted(msgs) == ["/arm1/accel", "/arm1/pose", "/arm1/twist", "/arm1/wrench",
                            "/arm2/accel", "/arm2/pose", "/arm2/twist", "/arm2/wrench",
                            "/extras/desired_wz"]
    assert len(msgs["/arm1/wrench"]) == 120
    assert len(msgs["/arm1/pose"]) == 60 and len(msgs["/arm1/twist"]) == 120
    assert len(msgs["/arm2/twist"]) == 30
    s = rec.sensors[0]
    for i, (log, m) in enumerate(msgs["/arm1/wrench"]):
        assert log == round(rec.t[i] * 1e9)
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == log
        assert m.header.frame_id == "arm1"
        assert [m.wrench.force.x, m.wrench.force.y, m.wrench.force.z] == s.force[i].tolist()
        assert [m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z] == s.torque[i].tolist()
    q = s.rotation.as_quat()
    for k, (_, m) in enumerate(msgs["/arm1/pose"]):
        o = m.pose.orientation
        assert [o.x, o.y, o.z, o.w] == q[2 * k].tolist()
    for i, (_, m) in enumerate(msgs["/arm1/accel"]):
        assert [m.accel.angular.x, m.accel.angular.y, m.accel.angular.z] == \
            s.angular_acceleration[i].tolist()
    assert [m.data for _, m in msgs["/extras/desired_wz"]] == rec.extras["desired_wz"].tolist()
    # log order is time order, as a recorder writes
    logs = []
    from mcap.reader import make_reader

    with open(p, "rb") as fh:
        logs = [m.log_time for _, _, m in make_reader(fh).iter_messages(log_time_order=False)]
    assert logs == sorted(logs)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_and_conventions(tmp_path, rng, compression):
    rec = make_recording(rng, n_arms=2, n=200)
    p = tmp_path / "w.mcap"
    write_mcap(rec, p, wrench="on-sensor", twist_frame="sensor", compression=compression,
               time_origin_ns=1_700_000_000 * 10**9)
    m = tmp_path / "m.toml"
    m.write_text('wrench = "on-sensor"\ntwist_frame = "sensor"\n')
    out = read_mcap(p, load_mapping(m))
    np.testing.assert_allclose(out.t, rec.t, atol=1e-9)
    for a, b in zip(rec.sensors, out.sensors, strict=True):
        np.testing.assert_array_equal(a.force, b.force)
        np.testing.assert_allclose(a.angular_velocity, b.angular_velocity, atol=1e-12)
        np.testing.assert_allclose(a.linear_acceleration, b.linear_acceleration, atol=1e-12)


def test_write_is_atomic(tmp_path, rng, monkeypatch):
    rec = make_recording(rng, n_arms=1, n=50)
    p = tmp_path / "w.mcap"
    p.write_bytes(b"old")
    import mcap.writer

    def boom(self):
        raise RuntimeError("disk full")

    monkeypatch.setattr(mcap.writer.Writer, "finish", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        write_mcap(rec, p)
    assert p.read_bytes() == b"old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["w.mcap"]


def test_bad_options(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=20, accel=False)
    with pytest.raises(DataFormatError, match="compression"):
        write_mcap(rec, tmp_path / "a.mcap", compression="bz2")
    with pytest.raises(DataFormatError, match="no accelerations"):
        write_mcap(rec, tmp_path / "a.mcap", accel=True)
    with pytest.raises(DataFormatError, match="rate"):
        write_mcap(rec, tmp_path / "a.mcap", rates={"pose": 0})
    write_mcap(rec, tmp_path / "a.mcap")
    assert "/arm1/accel" not in _generic(tmp_path / "a.mcap")
