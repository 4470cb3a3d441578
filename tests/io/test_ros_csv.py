"""PlotJuggler CSV exports and ``ros2 topic echo --csv`` files (examples in tests/data)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loadid_cli.errors import DataFormatError
from loadid_cli.io import load, load_mapping
from loadid_cli.io.ros_csv import is_plotjuggler, read_folder, read_plotjuggler

DATA = Path(__file__).resolve().parents[1] / "data"
sys.path.insert(0, str(DATA))
from make_ros_csv_examples import example_recording, write_echo, write_plotjuggler  # noqa: E402


@pytest.fixture(scope="module")
def truth():
    return example_recording()


def _check_against_truth(out, truth, atol):
    # the time base is the 100 Hz wrench stamps covered by the 50 Hz streams: 0 … 0.98 s
    assert out.n_samples == 99
    np.testing.assert_allclose(out.t, truth.t[:99], atol=atol)
    for a, b in zip(truth.sensors, out.sensors, strict=True):
        np.testing.assert_allclose(b.force, a.force[:99], atol=atol)
        # at the 50 Hz samples the values are the published ones; between, the average of
        # the neighbours (linear interpolation)
        np.testing.assert_allclose(b.position[::2], a.position[:99:2], atol=atol)
        mid = 0.5 * (a.angular_velocity[0:97:2] + a.angular_velocity[2:99:2])
        np.testing.assert_allclose(b.angular_velocity[1::2], mid, atol=max(atol, 1e-12))
        r0, r1 = a.rotation[0:97:2], a.rotation[2:99:2]
        half = r0 * Rotation.from_rotvec(0.5 * (r0.inv() * r1).as_rotvec())
        assert np.max((half.inv() * b.rotation[1::2]).magnitude()) < max(atol, 1e-12)


def test_the_examples_are_what_the_generator_writes(tmp_path, truth):
    write_plotjuggler(truth, tmp_path / "pj.csv")
    write_echo(truth, tmp_path / "echo")
    assert (tmp_path / "pj.csv").read_text() == (DATA / "plotjuggler_2arm.csv").read_text()
    for p in (DATA / "ros2_echo").iterdir():
        assert (tmp_path / "echo" / p.name).read_text() == p.read_text()


def test_echo_folder(truth):
    out = load(DATA / "ros2_echo")
    assert out.sensor_names == ("arm1", "arm2") and out.reference == "arm1"
    _check_against_truth(out, truth, atol=1e-12)
    names = [s["name"] for s in out.streams]
    assert "arm2.twist" in names
    assert out.streams[0]["time_origin_ns"] == 1_700_000_000 * 10**9


def test_echo_files_given_one_by_one(truth):
    files = sorted((DATA / "ros2_echo").glob("*.csv"))
    _check_against_truth(read_folder(files), truth, atol=1e-12)


def test_plotjuggler_csv_through_load(truth):
    out = load(DATA / "plotjuggler_2arm.csv")
    # stamps are float seconds since 1970 in the file: ~0.2 µs resolution
    _check_against_truth(out, truth, atol=1e-6)


def test_plotjuggler_receive_time(tmp_path, truth):
    m = tmp_path / "m.toml"
    m.write_text('time_source = "log"\n')
    out = read_plotjuggler(DATA / "plotjuggler_2arm.csv", load_mapping(m))
    assert out.n_samples == 99  # same samples, on the receive clock


def test_plotjuggler_detection():
    assert is_plotjuggler(["__time", "/arm1/wrench/wrench/force/x"])
    assert not is_plotjuggler(["t", "arm1.fx", "arm1.fy"])


def test_plotjuggler_missing_role_lists_topics(tmp_path):
    import pandas as pd

    df = pd.read_csv(DATA / "plotjuggler_2arm.csv")
    df = df[[c for c in df.columns if not c.startswith("/arm2/pose")]]
    df.to_csv(tmp_path / "pj.csv", index=False)
    with pytest.raises(DataFormatError, match="arm2 has no topic for pose.*topics present: "
                                              "/arm1/pose"):
        load(tmp_path / "pj.csv")


def test_plotjuggler_nan_rows(tmp_path):
    text = (DATA / "plotjuggler_2arm.csv").read_text().splitlines()
    cells = text[5].split(",")
    cells[3] = "nan"  # arm1 wrench force y of row 5
    text[5] = ",".join(cells)
    p = tmp_path / "pj.csv"
    p.write_text("\n".join(text) + "\n")
    with pytest.raises(DataFormatError, match="topic /arm1/wrench has empty, NaN or inf values "
                                              "at row 6"):
        load(p)
    out = load(p, drop_nan=True)
    assert any("dropped 1 incomplete row" in w for w in out.warnings)


def test_echo_wrong_column_count(tmp_path):
    shutil.copytree(DATA / "ros2_echo", tmp_path / "e")
    p = tmp_path / "e" / "arm1_twist.csv"
    p.write_text("\n".join(",".join(r.split(",")[:-1]) for r in p.read_text().splitlines()))
    with pytest.raises(DataFormatError, match="arm1_twist.csv: 8 columns; expected 9"):
        load(tmp_path / "e")


def test_echo_mapping_by_file_name(tmp_path, truth):
    shutil.copytree(DATA / "ros2_echo", tmp_path / "e")
    (tmp_path / "e" / "arm1_wrench.csv").rename(tmp_path / "e" / "left_ft.csv")
    m = tmp_path / "m.toml"
    m.write_text('[topics]\n"arm1.wrench" = "left_ft.csv"\n"arm1.pose" = "arm1_pose.csv"\n'
                 '"arm1.twist" = "arm1_twist.csv"\n')
    out = load(tmp_path / "e", load_mapping(m))
    assert out.sensor_names == ("arm1",)
    np.testing.assert_allclose(out.sensors[0].force, truth.sensors[0].force[:99], atol=1e-12)
    m.write_text('[topics]\n"arm1.wrench" = "nope.csv"\n')
    with pytest.raises(DataFormatError, match="file 'nope.csv' for arm1.wrench not found"):
        load(tmp_path / "e", load_mapping(m))


def test_echo_with_text_in_a_row(tmp_path):
    shutil.copytree(DATA / "ros2_echo", tmp_path / "e")
    p = tmp_path / "e" / "arm2_pose.csv"
    rows = p.read_text().splitlines()
    rows[3] = rows[3].replace(rows[3].split(",")[4], "abc")
    p.write_text("\n".join(rows) + "\n")
    with pytest.raises(DataFormatError, match="arm2_pose.csv: non-numeric, NaN or inf values at "
                                              "row 4"):
        load(tmp_path / "e")


def test_empty_folder(tmp_path):
    with pytest.raises(DataFormatError, match="no per-topic CSV files found"):
        load(tmp_path)


def test_echo_imu_file(tmp_path, rng):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from ingest_helpers import make_recording

    rec = make_recording(rng, n_arms=1, n=200, rate=100.0)
    s = rec.sensors[0]
    write_echo(type(rec)(t=rec.t, sensors=rec.sensors, reference="arm1"), tmp_path)
    (tmp_path / "arm1_twist.csv").unlink()
    inv = s.rotation.inv()
    w_s = inv.apply(s.angular_velocity)
    f_s = inv.apply(s.linear_acceleration - np.array([0.0, 0.0, -9.81]))
    ns = 1_700_000_000 * 10**9 + np.round(rec.t * 1e9).astype(np.int64)
    rows = []
    for i in range(rec.n_samples):
        vals = [0, 0, 0, 1] + [0] * 9 + list(w_s[i]) + [0] * 9 + list(f_s[i]) + [0] * 9
        rows.append(",".join([str(ns[i] // 10**9), str(ns[i] % 10**9), "imu"]
                             + [repr(float(v)) for v in vals]))
    (tmp_path / "arm1_imu.csv").write_text("\n".join(rows) + "\n")
    out = load(tmp_path)
    # at the samples where the (50 Hz) pose was published, the IMU's vectors in world axes
    got = out.sensors[0]
    np.testing.assert_allclose(got.angular_velocity[::2], s.angular_velocity[:199:2],
                               atol=1e-12)
    np.testing.assert_allclose(got.linear_acceleration[::2], s.linear_acceleration[:199:2],
                               atol=1e-12)


def test_plotjuggler_pose_from_tf_columns(tmp_path, truth):
    import pandas as pd

    df = pd.read_csv(DATA / "plotjuggler_2arm.csv")
    ren = {}
    for c in df.columns:
        if c.startswith("/arm1/pose/pose/position/"):
            ren[c] = "/tf/world/arm1_ft/translation/" + c[-1]
        elif c.startswith("/arm1/pose/pose/orientation/"):
            ren[c] = "/tf/world/arm1_ft/rotation/" + c[-1]
    df = df.rename(columns=ren).drop(columns=["/arm1/pose/header/stamp"])
    df.to_csv(tmp_path / "pj.csv", index=False)
    m = tmp_path / "m.toml"
    m.write_text('time_source = "log"\n[frames]\narm1 = "arm1_ft"\n')
    out = load(tmp_path / "pj.csv", load_mapping(m))
    np.testing.assert_allclose(out.sensors[0].position[::2], truth.sensors[0].position[:99:2],
                               atol=1e-12)
