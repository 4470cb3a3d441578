"""Damaged MCAP files: truncation at several points, CRC errors, files without a summary."""

from __future__ import annotations

import re
import struct

import numpy as np
import pytest
from ingest_helpers import make_recording, mcap_records, mcap_write, ros_messages

from loadid_cli.errors import DataFormatError
from loadid_cli.io.mcap import read_mcap
from loadid_cli.io.mcap_container import scan_mcap


@pytest.fixture(scope="module")
def messages():
    rec = make_recording(np.random.default_rng(5), n_arms=1, n=600)
    return rec, ros_messages(rec)


def _library_count(path) -> int:
    """Messages that the mcap library's stream reader yields before it meets the damage."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    n = 0
    with open(path, "rb") as fh:
        try:
            for r in StreamReader(fh).records:
                n += isinstance(r, Message)
        except Exception:  # any failure marks the damage
            pass
    return n


def _message_ends(data: bytes) -> list[int]:
    """File offsets at which each top-level message record ends (unchunked files)."""
    return [end for op, _, end in mcap_records(data) if op == 5]


@pytest.mark.parametrize("variant", [dict(chunked=False), dict(compression="none"),
                                     dict(compression="zstd")])
@pytest.mark.parametrize("frac", [0.05, 0.33, 0.5, 0.77, 0.95])
def test_truncated_file_gives_every_complete_message(tmp_path, messages, variant, frac):
    rec, msgs = messages
    full = mcap_write(tmp_path / "full.mcap", msgs, **variant).read_bytes()
    cut = int(len(full) * frac)
    p = tmp_path / "cut.mcap"
    p.write_bytes(full[:cut])
    scan = scan_mcap(p)
    if variant.get("chunked", True) is False:
        # every message record that ends before the cut is recovered, and no other
        expect = sum(1 for end in _message_ends(full) if end <= cut)
        assert scan.messages == expect
    else:
        # whole chunks before the cut are recovered; an uncompressed partial chunk gives
        # its complete records too
        assert _library_count(p) <= scan.messages <= len(msgs)
    assert scan.truncated_at is not None and scan.truncated_at <= cut
    (w,) = [w for w in scan.warnings if "truncated" in w]
    m = re.search(r"truncated or damaged at byte (\d+).*recovered (\d+) complete messages", w)
    assert m and int(m.group(1)) == scan.truncated_at and int(m.group(2)) == scan.messages
    if scan.channels.get("/arm1/wrench") and scan.channels["/arm1/wrench"].count > 10 and all(
            scan.channels.get(f"/arm1/{r}") for r in ("pose", "twist")):
        out = read_mcap(p)
        # the recovered samples are the first ones of the log, unchanged
        n = out.n_samples
        np.testing.assert_array_equal(out.sensors[0].force, rec.sensors[0].force[:n])
        assert any("truncated" in x for x in out.warnings)


def test_partial_uncompressed_chunk_yields_its_complete_messages(tmp_path, messages):
    _, msgs = messages
    full = mcap_write(tmp_path / "f.mcap", msgs, compression="none",
                      chunk_size=1 << 16).read_bytes()
    chunks = [(s, e) for op, s, e in mcap_records(full) if op == 6]
    s, e = chunks[1]
    p = tmp_path / "cut.mcap"
    p.write_bytes(full[: (s + e) // 2])
    scan = scan_mcap(p)
    before = scan_mcap_count(tmp_path, full[:s])
    assert scan.messages > before
    assert "inside a chunk" in scan.warnings[-1]


def scan_mcap_count(tmp_path, data: bytes) -> int:
    p = tmp_path / "prefix.mcap"
    p.write_bytes(data)
    return scan_mcap(p).messages


def test_crc_error_in_a_chunk_is_reported_and_the_chunk_skipped(tmp_path, messages):
    _, msgs = messages
    full = bytearray(mcap_write(tmp_path / "f.mcap", msgs, compression="none",
                                chunk_size=1 << 14).read_bytes())
    chunks = [(s, e) for op, s, e in mcap_records(bytes(full)) if op == 6]
    s, e = chunks[2]
    full[e - 3] ^= 0x40  # inside the last record of the chunk: a double's byte
    p = tmp_path / "bad.mcap"
    p.write_bytes(bytes(full))
    good = scan_mcap(tmp_path / "f.mcap").messages
    scan = scan_mcap(p)
    assert scan.crc_errors >= 1
    assert any(f"CRC error in the chunk at byte {s}" in w for w in scan.warnings)
    assert scan.messages < good
    out = read_mcap(p)
    assert any("CRC" in w for w in out.warnings)


def test_crc_error_in_an_unchunked_file_is_reported(tmp_path, messages):
    _, msgs = messages
    full = bytearray(mcap_write(tmp_path / "f.mcap", msgs, chunked=False).read_bytes())
    ends = _message_ends(bytes(full))
    full[ends[100] - 2] ^= 0x01
    p = tmp_path / "bad.mcap"
    p.write_bytes(bytes(full))
    scan = scan_mcap(p)
    assert scan.crc_errors == 1
    assert any("data section CRC mismatch" in w for w in scan.warnings)


def test_file_without_summary_reads_without_warning(tmp_path, messages):
    from mcap.writer import CompressionType, IndexType, Writer
    from mcap_ros2._dynamic import serialize_dynamic

    from loadid_cli.io.mcap_write import MSGDEFS

    rec, msgs = messages
    p = tmp_path / "nosummary.mcap"
    with open(p, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD, index_types=IndexType.NONE,
                   repeat_channels=False, repeat_schemas=False, use_statistics=False,
                   use_summary_offsets=False)
        w.start(profile="ros2", library="tests")
        chans, encs = {}, {}
        from ingest_helpers import to_dict

        for topic, typ, log, m in msgs:
            if typ not in encs:
                sid = w.register_schema(typ, "ros2msg", MSGDEFS[typ].encode())
                encs[typ] = (sid, serialize_dynamic(typ, MSGDEFS[typ])[typ])
            if topic not in chans:
                chans[topic] = w.register_channel(topic, "cdr", encs[typ][0])
            w.add_message(chans[topic], log_time=log, publish_time=log,
                          data=bytes(encs[typ][1](to_dict(m))))
        w.finish()
    footer = p.read_bytes()[-8 - 29:-8]  # opcode, length, summary_start, offset_start, crc
    assert struct.unpack_from("<Q", footer, 9)[0] == 0  # summary_start = 0: no summary
    out = read_mcap(p)
    assert out.warnings == ()
    np.testing.assert_array_equal(out.sensors[0].force, rec.sensors[0].force)


def test_empty_and_header_only_files(tmp_path):
    p = tmp_path / "e.mcap"
    p.write_bytes(b"")
    with pytest.raises(DataFormatError, match="not an MCAP file"):
        read_mcap(p)
    p.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(DataFormatError, match="no sensor topics found"):
        read_mcap(p)
