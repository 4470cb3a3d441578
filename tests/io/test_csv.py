"""The canonical CSV reader: conventions, round trip and bad input."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from loadid_cli.errors import DataFormatError, MappingError
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.io import load, load_mapping, read_csv, write_csv
from loadid_cli.io.csv import EXTRA_PREFIXES, find_sensors
from tests.helpers.newton_euler import make_recording, random_load, random_states, smooth_motion


@pytest.fixture
def two_arm(rng):
    load_ = random_load(rng, 2)
    t = np.arange(400) * 0.01
    rot0, w, dw, acc = random_states(rng, t)
    return make_recording(load_, t, rot0, w, dw, acc, offsets=rng.normal(size=(2, 6)),
                          distribution="pinv")


def test_round_trip(tmp_path, two_arm):
    path = tmp_path / "log.csv"
    write_csv(two_arm, path)
    rec = read_csv(path)
    assert rec.sensor_names == ("arm1", "arm2") and rec.reference == "arm1"
    for a, b in zip(rec.sensors, two_arm.sensors, strict=True):
        np.testing.assert_allclose(a.force, b.force, rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(a.rotation.as_matrix(), b.rotation.as_matrix(), atol=1e-8)
        np.testing.assert_allclose(a.angular_acceleration, b.angular_acceleration, atol=1e-8)


def test_reference_option(tmp_path, two_arm):
    path = tmp_path / "log.csv"
    write_csv(two_arm, path)
    assert read_csv(path, reference="arm2").reference == "arm2"
    with pytest.raises(DataFormatError, match="reference sensor 'arm9' not found"):
        read_csv(path, reference="arm9")


def test_conventions_give_the_same_answer_once_mapped(tmp_path, rng):
    """Wrench on the sensor and twist in sensor axes, declared in a mapping file."""
    load_ = random_load(rng, 1)
    t = np.arange(0, 20, 0.01)
    rot0, w, dw, acc, vel, pos = smooth_motion(t, amplitude=(0.7, 0.6, 0.5), linear=0.05)
    rec = make_recording(load_, t, rot0, w, dw, acc, vel_c=vel, pos_c=pos, rng=rng,
                         noise_std=0.01, with_acceleration=False)
    canon = tmp_path / "canon.csv"
    write_csv(rec, canon)
    df = pd.read_csv(canon)
    rot = rec.sensors[0].rotation
    for v in ("v", "w"):
        cols = [f"arm1.{v}{a}" for a in "xyz"]
        df[cols] = rot.inv().apply(df[cols].to_numpy())
    for c in ("fx", "fy", "fz", "tx", "ty", "tz"):
        df[f"arm1.{c}"] = -df[f"arm1.{c}"]
    df = df.rename(columns={"arm1.fx": "Fx", "t": "time"})
    other = tmp_path / "other.csv"
    df.to_csv(other, index=False, float_format="%.12g")
    mapfile = tmp_path / "map.toml"
    mapfile.write_text('twist_frame = "sensor"\nwrench = "on-sensor"\n'
                       '[columns]\nt = "time"\n"arm1.fx" = "Fx"\n')
    a = BatchLeastSquares().fit(make_problem(load(canon)))
    b = BatchLeastSquares().fit(make_problem(load(other, mapfile)))
    np.testing.assert_allclose(a.theta, b.theta, rtol=1e-6, atol=1e-8)


def _write(tmp_path, df, name="bad.csv"):
    p = tmp_path / name
    df.to_csv(p, index=False)
    return p


@pytest.fixture
def frame(tmp_path, two_arm):
    path = tmp_path / "log.csv"
    write_csv(two_arm, path)
    return pd.read_csv(path)


def test_missing_column(tmp_path, frame):
    p = _write(tmp_path, frame.drop(columns=["arm2.qz"]))
    with pytest.raises(DataFormatError, match=r"bad.csv: sensor arm2 is missing column\(s\) "
                                              r"arm2.qz"):
        read_csv(p)


def test_missing_time(tmp_path, frame):
    p = _write(tmp_path, frame.drop(columns=["t"]))
    with pytest.raises(DataFormatError, match="missing time column 't'"):
        read_csv(p)


def test_non_numeric(tmp_path, frame):
    frame["arm1.fy"] = frame["arm1.fy"].astype(object)
    frame.loc[5, "arm1.fy"] = "oops"
    p = _write(tmp_path, frame)
    with pytest.raises(DataFormatError, match=r"column arm1.fy has non-numeric value 'oops' "
                                              r"at row 7"):
        read_csv(p)


def test_nan_rows_named_and_droppable(tmp_path, frame):
    frame.loc[[3, 9], "arm2.wx"] = np.nan
    frame.loc[4, "arm1.fz"] = np.inf
    p = _write(tmp_path, frame)
    with pytest.raises(DataFormatError, match=r"rows 5, 6, 11.*--drop-nan"):
        read_csv(p)
    rec = read_csv(p, drop_nan=True)
    assert rec.n_samples == len(frame) - 3 and "dropped 3 row" in rec.warnings[0]


def test_time_not_increasing(tmp_path, frame):
    f2 = frame.copy()
    f2.loc[10, "t"] = f2.loc[9, "t"]
    with pytest.raises(DataFormatError, match="duplicate stamps at row 12"):
        read_csv(_write(tmp_path, f2))
    f3 = frame.copy()
    f3.loc[10, "t"] = 0.0
    with pytest.raises(DataFormatError, match="goes backwards"):
        read_csv(_write(tmp_path, f3))


def test_bad_quaternion(tmp_path, frame):
    frame.loc[7, "arm1.qw"] = 3.0
    with pytest.raises(DataFormatError, match=r"not a unit quaternion at row 9"):
        read_csv(_write(tmp_path, frame))


def test_empty_and_not_csv(tmp_path):
    e = tmp_path / "empty.csv"
    e.write_text("")
    with pytest.raises(DataFormatError, match="empty file"):
        read_csv(e)
    b = tmp_path / "bin.csv"
    b.write_bytes(b"\x00\x01\x02garbage\x00")
    with pytest.raises(DataFormatError, match="binary data"):
        read_csv(b)
    txt = tmp_path / "notes.csv"
    txt.write_text("hello world\nthis is not a log\n")
    with pytest.raises(DataFormatError, match="notes.csv"):
        read_csv(txt)


def test_mapping_errors(tmp_path):
    m = tmp_path / "m.toml"
    m.write_text("twist_frame = 'body'\n")
    with pytest.raises(MappingError, match="twist_frame = 'body'"):
        load_mapping(m)
    m.write_text("colums = {}\n")
    with pytest.raises(MappingError, match="unknown key"):
        load_mapping(m)
    m.write_text("not toml [[[\n")
    with pytest.raises(MappingError, match="not valid TOML"):
        load_mapping(m)


# sensor names: the simulator's extra-column prefixes (obj, contact, ...) are never sensors
_names = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_", min_size=1,
                 max_size=8).filter(lambda n: n not in EXTRA_PREFIXES)


@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(_names, min_size=1, max_size=4, unique=True), st.randoms())
def test_find_sensors_keeps_first_appearance_order(names, rnd):
    cols = ["t"] + [f"{n}.{f}" for n in names for f in ("fx", "wz")] + ["obj.note"]
    order = list(names)
    assert find_sensors(cols) == order
    shuffled = cols[:]
    rnd.shuffle(shuffled)
    got = find_sensors(shuffled)
    assert sorted(got) == sorted(order)


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.floats(0.01, 100.0), st.integers(5, 40))
def test_reader_round_trips_arbitrary_rates(tmp_path, rate, n):
    rng = np.random.default_rng(n)
    load_ = random_load(rng, 1)
    t = np.arange(n) / rate
    rec = make_recording(load_, t, *random_states(rng, t))
    p = tmp_path / f"r{n}.csv"
    write_csv(rec, p)
    back = read_csv(p)
    np.testing.assert_allclose(back.t, t, rtol=1e-9)
    np.testing.assert_allclose(back.sensors[0].torque, rec.sensors[0].torque, rtol=1e-8,
                               atol=1e-8)


def test_sensor_conventions_on_read_only_columns(two_arm):
    """sensor_stream rotates a sensor-axes twist also when the columns are read-only views (a
    large CSV's pandas blocks are)."""
    from dataclasses import replace

    from loadid_cli.io.common import sensor_stream
    from loadid_cli.io.mapping import SensorConventions

    raw = two_arm.sensors[0]
    frozen = {}
    for name in ("force", "torque", "position", "linear_velocity", "angular_velocity"):
        v = getattr(raw, name).copy()
        v.flags.writeable = False
        frozen[name] = v
    conv = SensorConventions(twist_frame="sensor", wrench="on-sensor")
    got = sensor_stream(replace(raw, **frozen), conv)
    want = sensor_stream(raw, conv)
    np.testing.assert_array_equal(got.linear_velocity, want.linear_velocity)
    np.testing.assert_array_equal(got.angular_velocity, want.angular_velocity)
    np.testing.assert_array_equal(got.force, -raw.force)


def test_missing_value_markers_read_as_before(tmp_path, frame):
    """The first, fast read takes no missing-value markers: a file with an empty field or a
    ``NaN``/``NA`` marker is read again with them, giving the values and messages of the
    careful read (and a file of plain numbers the same numbers)."""
    path = _write(tmp_path, frame, "plain.csv")
    plain = read_csv(path)
    text = path.read_text().splitlines()
    head = text[0].split(",")
    j = head.index("arm2.wx")
    for marker in ("", "NaN", "nan", "NA"):
        rows = [r.split(",") for r in text[1:]]
        rows[3][j] = marker
        p = tmp_path / f"marker{marker or 'empty'}.csv"
        p.write_text("\n".join([text[0], *(",".join(r) for r in rows)]) + "\n")
        with pytest.raises(DataFormatError, match=r"arm2.wx.*row 5.*--drop-nan"):
            read_csv(p)
        rec = read_csv(p, drop_nan=True)
        assert rec.n_samples == plain.n_samples - 1
        keep = np.arange(plain.n_samples) != 3
        np.testing.assert_array_equal(rec.sensor("arm1").force, plain.sensor("arm1").force[keep])


def _same_recording(a, b):
    np.testing.assert_array_equal(a.t, b.t)
    for s in ("arm1", "arm2"):
        np.testing.assert_array_equal(a.sensor(s).force, b.sensor(s).force)
        np.testing.assert_array_equal(a.sensor(s).position, b.sensor(s).position)
        np.testing.assert_array_equal(a.sensor(s).rotation.as_quat(),
                                      b.sensor(s).rotation.as_quat())


def test_quotes_past_the_start_of_the_file_read_as_a_csv(tmp_path, frame):
    """The fast read tokenizes without quoting when the file's first 4 KB hold no quote: a
    quote further down (a quoted number, a quoted field with a comma or a line break in a
    text column, a quoted name in a header longer than 4 KB) gives what a CSV reader gives."""
    plain = read_csv(_write(tmp_path, frame, "plain.csv"))
    text = frame.to_csv(index=False).splitlines()
    assert len("\n".join(text[:12])) > 4096 and '"' not in "\n".join(text)
    head = text[0].split(",")
    j = head.index("arm1.fx")
    rows = [r.split(",") for r in text[1:]]
    rows[300][j] = f'"{rows[300][j]}"'  # a quoted number
    p = tmp_path / "quoted_number.csv"
    p.write_text("\n".join([text[0], *(",".join(r) for r in rows)]) + "\n")
    _same_recording(read_csv(p), plain)

    lines = [text[0] + ",note"] + [r + ",x" for r in text[1:]]
    lines[300] = text[300] + ',"a, b"'
    lines[301] = text[301] + ',"first\nsecond"'
    p = tmp_path / "quoted_text.csv"
    p.write_text("\n".join(lines) + "\n")
    got = read_csv(p)
    _same_recording(got, plain)
    assert "note" not in got.extras  # a text column: not a number

    pad = [f"extra{i:04d}" for i in range(450)]  # a header past 4 KB
    header = ",".join(head + pad[:-1] + ['"quoted name"'])
    assert header.index('"') > 4096
    zeros = ",0" * len(pad)
    p = tmp_path / "long_header.csv"
    p.write_text("\n".join([header, *(r + zeros for r in text[1:])]) + "\n")
    got = read_csv(p)
    _same_recording(got, plain)
    assert "quoted name" in got.extras and '"quoted name"' not in got.extras
