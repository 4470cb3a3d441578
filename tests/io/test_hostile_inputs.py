"""Issue 12 (reliability) for the readers: each damaged or misleading input of the battery gives
one line and exit 2, or a recording with a warning; never a traceback, a huge allocation or a
silently wrong recording."""

from __future__ import annotations

import struct
import warnings as pywarnings

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from ingest_helpers import make_recording, mcap_records, mcap_write, ros_messages, rosbag_write

from loadid_cli.cli import main
from loadid_cli.errors import DataFormatError, LoadidError, MappingError
from loadid_cli.io import load, load_mapping, write_csv
from loadid_cli.io.inspect import inspect_log
from loadid_cli.io.mcap_container import scan_mcap

OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 3, 4, 5, 6


def _cli(*args: str):
    return CliRunner().invoke(main, list(args))


def _one_line_exit_2(r, *needles: str) -> str:
    assert r.exit_code == 2, (r.exit_code, r.output)
    err = r.stderr.strip().splitlines()
    errors = [line for line in err if line.startswith("error:")]
    assert len(errors) == 1, r.stderr
    assert "Traceback" not in r.output
    for n in needles:
        assert n in errors[0], errors[0]
    return errors[0]


@pytest.fixture(scope="module")
def messages():
    rec = make_recording(np.random.default_rng(12), n_arms=2, n=200)
    return rec, ros_messages(rec)


@pytest.fixture
def unchunked(tmp_path, messages) -> bytes:
    return mcap_write(tmp_path / "u.mcap", messages[1], chunked=False).read_bytes()


@pytest.fixture
def csv_frame(tmp_path, rng) -> pd.DataFrame:
    write_csv(make_recording(rng, n_arms=1, n=300, rate=100.0), tmp_path / "ok.csv")
    return pd.read_csv(tmp_path / "ok.csv")


# ------------------------------------------------------------------------------------------
# MCAP length fields
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("length", [2**63 - 1, 2**64 - 1, 2**40, 10**9])
@pytest.mark.parametrize("which", ["schema", "channel", "message", "last message"])
def test_record_length_past_the_end_of_file_is_damage(tmp_path, unchunked, length, which):
    recs = mcap_records(unchunked)
    pick = {"schema": [r for r in recs if r[0] == OP_SCHEMA][0],
            "channel": [r for r in recs if r[0] == OP_CHANNEL][0],
            "message": [r for r in recs if r[0] == OP_MESSAGE][150],
            "last message": [r for r in recs if r[0] == OP_MESSAGE][-1]}[which]
    data = bytearray(unchunked)
    struct.pack_into("<Q", data, pick[1] + 1, length)
    p = tmp_path / "bad.mcap"
    p.write_bytes(bytes(data))
    scan = scan_mcap(p)
    before = sum(1 for op, _, e in recs if op == OP_MESSAGE and e <= pick[1])
    assert scan.messages == before  # everything before the damage, nothing after
    assert scan.truncated_at == pick[1]
    (w,) = [w for w in scan.warnings if "truncated or damaged" in w]
    assert f"declares {length} bytes" in w
    assert p.read_bytes() == bytes(data)


@pytest.mark.parametrize("field", ["topic", "encoding"])
def test_channel_string_longer_than_its_record_is_skipped_with_a_warning(tmp_path, unchunked,
                                                                         field):
    data = bytearray(unchunked)
    op, s, e = [r for r in mcap_records(unchunked) if r[0] == OP_CHANNEL][0]
    p = s + 9 + 4  # channel id, schema id; then the topic string
    if field == "encoding":
        p += 4 + struct.unpack_from("<I", data, p)[0]
    struct.pack_into("<I", data, p, 0xFFFFFFF0)
    path = tmp_path / "bad.mcap"
    path.write_bytes(bytes(data))
    scan = scan_mcap(path)
    assert any(f"Channel record at byte {s} declares a string longer" in w
               for w in scan.warnings)
    # its messages are kept, named by the copy of the Channel record in the summary section
    assert scan.channels["/arm1/wrench"].count == 200


def test_schema_name_longer_than_its_record_is_skipped(tmp_path, unchunked):
    data = bytearray(unchunked)
    op, s, e = [r for r in mcap_records(unchunked) if r[0] == OP_SCHEMA][0]
    struct.pack_into("<I", data, s + 9 + 2, 2**31)
    path = tmp_path / "bad.mcap"
    path.write_bytes(bytes(data))
    scan = scan_mcap(path)
    assert any("Schema record" in w and "declares a string longer" in w for w in scan.warnings)


def _chunked(tmp_path, messages, compression="none") -> bytes:
    return mcap_write(tmp_path / "c.mcap", messages[1], compression=compression,
                      chunk_size=1 << 14).read_bytes()


@pytest.mark.parametrize("offset,what", [(8 + 8, "uncompressed size"),
                                         (8 + 8 + 8 + 4, "compression string length"),
                                         (None, "records length")])
@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_chunk_header_lengths_are_checked(tmp_path, messages, offset, what, compression):
    full = _chunked(tmp_path, messages, compression)
    good = scan_mcap(tmp_path / "c.mcap").messages
    data = bytearray(full)
    chunks = [r for r in mcap_records(full) if r[0] == OP_CHUNK]
    _, s, e = chunks[1]
    body = s + 9
    if offset is None:
        n = struct.unpack_from("<I", data, body + 28)[0]
        offset = 28 + 4 + n
    struct.pack_into("<Q" if what != "compression string length" else "<I", data,
                     body + offset, 2**62 if what != "compression string length" else 2**31)
    p = tmp_path / "bad.mcap"
    p.write_bytes(bytes(data))
    scan = scan_mcap(p)
    assert scan.messages < good
    assert any(f"chunk at byte {s}" in w for w in scan.warnings), scan.warnings
    # the other chunks are all read
    assert scan.messages >= good - 2 * max(1, good // len(chunks))


def test_message_length_inside_a_chunk_past_its_end(tmp_path, messages):
    full = _chunked(tmp_path, messages)
    data = bytearray(full)
    _, s, e = [r for r in mcap_records(full) if r[0] == OP_CHUNK][0]
    body = s + 9
    n = struct.unpack_from("<I", data, body + 28)[0]
    recs_at = body + 28 + 4 + n + 8
    inner = mcap_records(full, recs_at, e)
    _, ms, _ = [r for r in inner if r[0] == OP_MESSAGE][5]
    struct.pack_into("<Q", data, ms + 1, 2**62)
    # the chunk CRC would now reject the whole chunk: clear it to reach the record walk
    struct.pack_into("<I", data, body + 24, 0)
    p = tmp_path / "bad.mcap"
    p.write_bytes(bytes(data))
    scan = scan_mcap(p)
    assert any(f"the chunk at byte {s} has a damaged record" in w for w in scan.warnings)


def test_message_index_offsets_past_the_chunk_are_not_trusted(tmp_path, messages):
    full = _chunked(tmp_path, messages)
    data = bytearray(full)
    good = scan_mcap(tmp_path / "c.mcap")
    idx = [r for r in mcap_records(full) if r[0] == 7]
    for _, s, _ in idx[:3]:
        struct.pack_into("<Q", data, s + 9 + 6 + 8, 2**63 + 5)  # the first offset
    (_, end, _), = [r for r in mcap_records(full) if r[0] == 15]
    struct.pack_into("<I", data, end + 9, 0)  # no data-section CRC: only the index is wrong
    p = tmp_path / "bad.mcap"
    p.write_bytes(bytes(data))
    scan = scan_mcap(p)
    assert scan.messages == good.messages  # the bytes are walked instead
    assert scan.warnings == []


def test_message_index_entries_out_of_file_order_still_locate_the_messages(tmp_path,
                                                                            messages):
    """A Message Index may list a channel's messages in any order (it is sorted by log time):
    reversed entries give the same messages, in file order, with no warning."""
    full = _chunked(tmp_path, messages)
    good = scan_mcap(tmp_path / "c.mcap")
    data = bytearray(full)
    reversed_any = False
    for op, start, _ in mcap_records(full):
        if op != 7:
            continue
        n = struct.unpack_from("<I", full, start + 9 + 2)[0] // 16
        if n < 2:
            continue
        body = start + 9 + 2 + 4
        pairs = [full[body + 16 * i : body + 16 * (i + 1)] for i in range(n)]
        data[body : body + 16 * n] = b"".join(reversed(pairs))
        reversed_any = True
    assert reversed_any
    (_, end, _), = [r for r in mcap_records(full) if r[0] == 15]
    struct.pack_into("<I", data, end + 9, 0)  # no data-section CRC: only the index changed
    p = tmp_path / "reversed.mcap"
    p.write_bytes(bytes(data))
    scan = scan_mcap(p)
    assert scan.warnings == []
    assert scan.messages == good.messages
    assert any(ch.fields for ch in good.channels.values())
    for topic, ch in good.channels.items():
        np.testing.assert_array_equal(scan.channels[topic].log_time, ch.log_time)
        assert scan.channels[topic].fields.keys() == ch.fields.keys()
        for name, values in ch.fields.items():
            np.testing.assert_array_equal(scan.channels[topic].fields[name], values)


def test_tf_sequence_count_larger_than_the_payload(tmp_path):
    import numpy as np

    from loadid_cli.io.decode_cdr import decode_cdr

    payload = np.zeros(4 + 4 + 10, np.uint8)
    payload[1] = 1
    payload[4:8] = np.frombuffer(struct.pack("<I", 2**31), np.uint8)
    with pytest.raises(DataFormatError, match="too short"):
        decode_cdr("tf2_msgs/msg/TFMessage", payload, np.array([0]), np.array([payload.size]))


def test_flipped_twist_value_is_one_line_exit_2(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=200)
    msgs = ros_messages(rec)
    i = [k for k, m in enumerate(msgs) if m[0] == "/arm1/twist"][40]
    msgs[i][3].twist.linear.y = -5.5e303
    p = mcap_write(tmp_path / "x.mcap", msgs)
    with pywarnings.catch_warnings():
        pywarnings.simplefilter("error")  # no numpy RuntimeWarning on the way
        r = _cli("estimate", str(p))
    _one_line_exit_2(r, "/arm1/twist", "linear", "-5.5e+303", "message 40")


# ------------------------------------------------------------------------------------------
# Silent garbage
# ------------------------------------------------------------------------------------------

def test_duplicate_csv_columns_are_an_error(tmp_path, csv_frame):
    csv_frame.insert(3, "dup", 0.0)
    cols = list(csv_frame.columns)
    cols[3] = "arm1.fz"
    csv_frame.columns = cols
    p = tmp_path / "dup.csv"
    csv_frame.to_csv(p, index=False)
    _one_line_exit_2(_cli("estimate", str(p)), "duplicate column name", "arm1.fz")


def test_mapping_that_renames_onto_an_existing_column(tmp_path, csv_frame):
    csv_frame["my_fz"] = 0.0
    p = tmp_path / "log.csv"
    csv_frame.to_csv(p, index=False)
    m = tmp_path / "m.toml"
    m.write_text('[columns]\n"arm1.fz" = "my_fz"\n')
    _one_line_exit_2(_cli("estimate", str(p), "--map", str(m)), "arm1.fz", "already has")


def test_arm_with_some_streams_but_no_wrench_is_an_error(tmp_path, messages):
    rec, msgs = messages
    msgs = [m for m in msgs if m[0] != "/arm2/wrench"]
    p = rosbag_write(tmp_path / "bag", msgs)
    line = _one_line_exit_2(_cli("estimate", str(p)), "arm arm2", "/arm2/wrench")
    assert "/arm2/pose" in line  # the topics present are listed
    # mapped away: the [topics] table names the arms
    m = tmp_path / "m.toml"
    m.write_text('[topics]\n"arm1.wrench" = "/arm1/wrench"\n"arm1.pose" = "/arm1/pose"\n'
                 '"arm1.twist" = "/arm1/twist"\n"arm1.accel" = "/arm1/accel"\n')
    out = load(p, m)
    assert out.sensor_names == ("arm1",)


def test_arm_with_a_wrench_but_no_pose_is_an_error(tmp_path, messages):
    rec, msgs = messages
    p = rosbag_write(tmp_path / "bag", [m for m in msgs if m[0] != "/arm2/pose"])
    _one_line_exit_2(_cli("estimate", str(p)), "arm arm2 has no topic for pose", "/arm2/pose")


def test_lone_pose_topic_is_not_an_arm(tmp_path, messages):
    rec, msgs = messages
    extra = [("/base/pose", t, log, m) for top, t, log, m in msgs if top == "/arm1/pose"]
    p = rosbag_write(tmp_path / "bag", sorted(msgs + extra, key=lambda m: m[2]))
    assert load(p).sensor_names == ("arm1", "arm2")


@pytest.mark.parametrize("text,needle", [
    ("[sensors.arm9]\nwrench = \"on-sensor\"\n", "arm9"),
    ("[sensors.arm_2]\nwrench = \"on-sensor\"\n", "arm_2"),
    ("[columns]\n\"arm1.fxx\" = \"arm1.fx\"\n", "arm1.fxx"),
    ("[frames]\narm9 = \"ft\"\n", "arm9"),
])
def test_mapping_naming_what_the_csv_does_not_have(tmp_path, csv_frame, text, needle):
    p = tmp_path / "log.csv"
    csv_frame.to_csv(p, index=False)
    m = tmp_path / "m.toml"
    m.write_text(text)
    with pytest.raises(MappingError, match=needle):
        load(p, m)
    _one_line_exit_2(_cli("estimate", str(p), "--map", str(m)), needle)


def test_mapping_naming_a_sensor_the_mcap_does_not_have(tmp_path, messages):
    p = rosbag_write(tmp_path / "bag", messages[1])
    m = tmp_path / "m.toml"
    m.write_text("[sensors.arm9]\nwrench = \"on-sensor\"\n")
    with pytest.raises(MappingError, match=r"\[sensors.arm9\].*sensors: arm1, arm2"):
        load(p, m)


def test_unknown_derivative_key_is_named(tmp_path):
    m = tmp_path / "m.toml"
    m.write_text("[derivative]\noder = 3\n")
    with pytest.raises(MappingError, match=r"\[derivative\] unknown key\(s\) \['oder'\]"):
        load_mapping(m)
    m.write_text("[derivative]\nwindow = nan\n")
    with pytest.raises(MappingError, match="window > 0"):
        load_mapping(m)


def test_csv_tokenizer_message_fits_on_one_line(tmp_path, csv_frame):
    p = tmp_path / "log.csv"
    csv_frame.to_csv(p, index=False)
    lines = p.read_text().splitlines()
    lines[5] += "," * 60 + "1"
    p.write_text("\n".join(lines) + "\n")
    line = _one_line_exit_2(_cli("estimate", str(p)), "not a readable CSV file", "line 6")
    assert line.endswith(")")


# ------------------------------------------------------------------------------------------
# Extreme values and time spans
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("value", [1e308, -1e308, 1e12])
def test_extreme_cell_names_its_column_and_row(tmp_path, csv_frame, value):
    csv_frame["arm1.vy"] = csv_frame["arm1.vy"].astype(float)
    csv_frame.loc[7, "arm1.vy"] = value
    p = tmp_path / "big.csv"
    csv_frame.to_csv(p, index=False)
    with pywarnings.catch_warnings():
        pywarnings.simplefilter("error")
        r = _cli("estimate", str(p))
    _one_line_exit_2(r, "column arm1.vy", "row 9")


def _without_accelerations(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns=[c for c in frame.columns if c.split(".")[-1] in
                               ("ax", "ay", "az", "dwx", "dwy", "dwz")])


@pytest.mark.parametrize("last", [1e7, 1e308])
def test_giant_last_stamp_without_accelerations_is_bounded(tmp_path, csv_frame, last):
    frame = _without_accelerations(csv_frame)
    frame.loc[frame.index[-1], "t"] = last
    p = tmp_path / "span.csv"
    frame.to_csv(p, index=False)
    line = _one_line_exit_2(_cli("estimate", str(p)), "largest gap", "--segment")
    assert f"{last:.6g}" in line


def test_giant_span_with_accelerations_is_accepted_with_a_warning(tmp_path, csv_frame):
    csv_frame.loc[csv_frame.index[-1], "t"] = 1.7e9
    p = tmp_path / "span.csv"
    csv_frame.to_csv(p, index=False)
    rec = load(p)
    assert rec.t[-1] == 1.7e9
    assert any("largest gap" in w and "1.7e+09" in w for w in rec.warnings)


def test_mcap_time_base_with_a_huge_gap_and_no_twist(tmp_path, rng):
    rec = make_recording(rng, n_arms=1, n=200, accel=False)
    msgs = [m for m in ros_messages(rec) if m[0] != "/arm1/twist"]
    last = max(m[2] for m in msgs)
    late = 10**16  # the last sample of every topic 1e7 s after the others
    shifted = []
    for top, typ, log, m in msgs:
        if log == last:
            m.header.stamp.sec += late // 10**9
            log += late
        shifted.append((top, typ, log, m))
    p = mcap_write(tmp_path / "x.mcap", shifted)
    with pytest.raises(DataFormatError, match=r"the time base spans 1e\+07 s.*largest gap"):
        load(p)


# ------------------------------------------------------------------------------------------
# rosbag2 bag folders
# ------------------------------------------------------------------------------------------

def test_csv_file_is_what_detect_format_takes_for_a_csv(tmp_path, rng):
    """io.formats.csv_file (decided without pandas) agrees with detect_format: True for the CSV
    formats, False for an MCAP, a folder, and the paths that detect_format rejects."""
    from loadid_cli.io.formats import csv_file, detect_format
    from loadid_cli.io.mcap_write import write_mcap

    rec = make_recording(rng, n_arms=2, n=50)
    write_csv(rec, tmp_path / "run.csv")
    write_mcap(rec, tmp_path / "run.mcap")
    (tmp_path / "text.mcap").write_text("t\n0\n")  # an .mcap without the magic bytes
    cases = {"run.csv": True, "run.mcap": False, ".": False}
    for name, want in cases.items():
        path = tmp_path / name
        assert csv_file(path) is want, name
        assert (detect_format(path) in ("csv", "plotjuggler csv")) is want, name
    for rejected in ("text.mcap", "absent.csv"):
        with pytest.raises(DataFormatError):
            detect_format(tmp_path / rejected)
        assert csv_file(tmp_path / rejected) is False


def test_db3_bag_folder_is_not_taken_for_an_echo_folder(tmp_path, messages):
    folder = rosbag_write(tmp_path / "db3bag", messages[1], storage="sqlite3")
    assert (folder / "metadata.yaml").is_file()
    from loadid_cli.io import detect_format

    assert detect_format(folder) == "rosbag2"
    r = _cli("inspect", str(folder))
    assert "ros2 echo csv folder" not in r.output
    try:
        rec = load(folder)
    except LoadidError as err:
        assert "sqlite3" in str(err) and "per-topic CSV" not in str(err)
        assert r.exit_code == 2
    else:  # read through rosbags
        assert rec.sensor_names == ("arm1", "arm2")
        assert r.exit_code == 0 and "rosbag2" in r.output


def test_empty_folder_and_bag_without_data_files(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    _one_line_exit_2(_cli("inspect", str(empty)), "no per-topic CSV files", "empty folder")
    _one_line_exit_2(_cli("estimate", str(empty)), "no per-topic CSV files")
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 8\n"
                                       "  storage_identifier: mcap\n")
    _one_line_exit_2(_cli("inspect", str(bag)), "no .mcap or .db3 data file")
    _one_line_exit_2(_cli("estimate", str(bag)), "no .mcap or .db3 data file")


def test_mcap_bag_folder_is_read_and_inspected(tmp_path, messages):
    p = rosbag_write(tmp_path / "bag", messages[1])
    rec = load(p.parent)
    assert rec.sensor_names == ("arm1", "arm2")
    ins = inspect_log(p.parent)
    assert ins.format == "rosbag2 mcap bag, 1 data file" and ins.arms == ("arm1", "arm2")


# ------------------------------------------------------------------------------------------
# inspect
# ------------------------------------------------------------------------------------------

def test_inspect_prints_warnings_on_stderr_only(tmp_path, messages):
    full = mcap_write(tmp_path / "f.mcap", messages[1]).read_bytes()
    p = tmp_path / "cut.mcap"
    p.write_bytes(full[: len(full) * 2 // 3])
    r = _cli("inspect", str(p))
    assert r.exit_code == 0
    assert "warning:" not in r.stdout and "truncated" not in r.stdout
    assert "warning:" in r.stderr and "truncated" in r.stderr
    r = _cli("inspect", str(p), "--json")
    import json

    assert json.loads(r.stdout)["warnings"]  # still in the JSON, and on stderr
    assert "truncated" in r.stderr


def test_inspect_lists_sensor_streams_before_extras(tmp_path, messages):
    from ingest_helpers import _typestore

    T = _typestore().types
    rec, msgs = messages
    extras = [(f"/extras/{k:02d}", "std_msgs/msg/Float64", 10**6 * i, T["std_msgs/msg/Float64"](
        data=float(i))) for k in range(5) for i in range(3)]
    p = rosbag_write(tmp_path / "bag", sorted(msgs + extras, key=lambda m: m[2]))
    names = [s["name"] for s in inspect_log(p).streams]
    first_extra = min(i for i, n in enumerate(names) if n.startswith("/extras/"))
    assert all(not n.startswith("/extras/") for n in names[:first_extra])
    assert all(n.startswith("/extras/") for n in names[first_extra:])
    assert names[:first_extra] == sorted(names[:first_extra])
