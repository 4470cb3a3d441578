"""Issue 15, containers: the same simulated log as MCAP, rosbag2 sqlite3, ROS 1 bag and split
bags reads as the same recording, and gives the same estimate to 1e-9 through ``loadid
estimate``. The bags are written by the ``rosbags`` package, not by loadid."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from ingest_helpers import json_numbers, make_recording, ros_messages, rosbag_write

from loadid_cli.cli import main
from loadid_cli.errors import DataFormatError
from loadid_cli.io import detect_format, load
from loadid_cli.io.formats import csv_file
from loadid_cli.io.inspect import inspect_log

pytest.importorskip("rosbags")


def _write_db3(folder: Path, messages) -> Path:
    return rosbag_write(folder, messages, storage="sqlite3")


def _to_ros1(msg, types):
    """A ROS 2 (humble) message object as the ROS 1 (noetic) type: a Header gains ``seq``."""
    if not hasattr(msg, "__dataclass_fields__"):
        return msg
    cls = types[msg.__msgtype__]
    kw = {k: _to_ros1(getattr(msg, k), types) for k in cls.__dataclass_fields__
          if k != "__msgtype__" and hasattr(msg, k)}
    if msg.__msgtype__ == "std_msgs/msg/Header":
        kw["seq"] = 0
    return cls(**kw)


def _write_ros1(path: Path, messages) -> Path:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    conns = {}
    with Writer(path) as w:
        for topic, typ, log, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            w.write(conns[topic], log, ts.serialize_ros1(_to_ros1(msg, ts.types), typ))
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """The same two-arm log in every container."""
    root = tmp_path_factory.mktemp("bags")
    rec = make_recording(np.random.default_rng(15), n_arms=2, n=400, rate=200.0)
    msgs = ros_messages(rec, rates={"pose": 2, "twist": 2})
    out = {"mcap": rosbag_write(root / "mcapbag", msgs)}
    out["mcap folder"] = out["mcap"].parent
    out["db3"] = _write_db3(root / "db3bag", msgs)
    out["ros1"] = _write_ros1(root / "run.bag", msgs)
    # a split MCAP bag: the second half of the messages in a second file of the folder
    half = len(msgs) // 2
    first = rosbag_write(root / "split", msgs[:half])
    second = rosbag_write(root / "split_part", msgs[half:])
    shutil.move(second, first.parent / "split_1.mcap")
    first.rename(first.parent / "split_0.mcap")
    out["split mcap"] = first.parent
    return rec, out


@pytest.mark.parametrize("kind,fmt", [("mcap", "mcap"), ("mcap folder", "rosbag2"),
                                      ("db3", "rosbag2"), ("ros1", "ros1 bag"),
                                      ("split mcap", "rosbag2")])
def test_every_container_reads_the_same_recording(logs, kind, fmt):
    rec, paths = logs
    assert detect_format(paths[kind]) == fmt
    assert csv_file(paths[kind]) is False
    ref = load(paths["mcap"])
    got = load(paths[kind])
    assert got.sensor_names == ref.sensor_names == ("arm1", "arm2")
    np.testing.assert_array_equal(got.t, ref.t)
    for a, b in zip(got.sensors, ref.sensors, strict=True):
        for f in ("force", "torque", "position", "linear_velocity", "angular_velocity",
                  "linear_acceleration", "angular_acceleration"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        np.testing.assert_array_equal(a.rotation.as_quat(), b.rotation.as_quat())
    # and the samples are the simulated ones (the last wrench is after the last pose)
    n = got.n_samples
    assert n == rec.n_samples - 1
    np.testing.assert_array_equal(got.sensors[0].force, rec.sensors[0].force[:n])


def _estimate(path: Path) -> dict:
    r = CliRunner().invoke(main, ["estimate", str(path), "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


def test_the_same_estimate_through_every_container(logs):
    _, paths = logs
    ref = json_numbers(_estimate(paths["mcap"]))
    assert len(ref) > 20
    for kind in ("db3", "ros1", "split mcap", "mcap folder"):
        got = json_numbers(_estimate(paths[kind]))
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12, err_msg=kind)


@pytest.mark.parametrize("kind", ["db3", "ros1", "split mcap"])
def test_inspect_names_the_container(logs, kind):
    _, paths = logs
    ins = inspect_log(paths[kind])
    assert ins.arms == ("arm1", "arm2")
    assert {"ros1": "ROS 1 bag", "db3": "rosbag2 sqlite3 bag, 1 data file",
            "split mcap": "rosbag2 mcap bag, 2 data files"}[kind] == ins.format
    by = {s["name"]: s for s in ins.streams}
    assert by["/arm1/wrench"]["count"] == 400 and by["/arm1/pose"]["count"] == 200


def test_split_files_are_joined_in_numeric_order(tmp_path, logs):
    """``_10`` comes after ``_2``: a name sort would put the messages out of order."""
    _, paths = logs
    folder = tmp_path / "split"
    shutil.copytree(paths["split mcap"], folder)
    (folder / "split_1.mcap").rename(folder / "split_10.mcap")
    (folder / "split_0.mcap").rename(folder / "split_2.mcap")
    rec = load(folder)
    assert not any("out of order" in w for w in rec.warnings)
    np.testing.assert_array_equal(rec.t, load(paths["mcap"]).t)


def test_damaged_ros1_bag_is_one_line(tmp_path, logs):
    _, paths = logs
    raw = paths["ros1"].read_bytes()
    p = tmp_path / "cut.bag"
    p.write_bytes(raw[: len(raw) // 3])
    with pytest.raises(DataFormatError) as err:
        load(p)
    assert "\n" not in str(err.value) and "cut.bag" in str(err.value)
    p.write_bytes(b"not a bag at all")
    with pytest.raises(DataFormatError, match="not a ROS 1 bag"):
        load(p)


def test_bag_data_file_is_the_one_mcap_of_a_bag(logs):
    """For tools that copy an MCAP's records (``compensate -o x.mcap``)."""
    from loadid_cli.io.formats import bag_data_file
    from loadid_cli.io.rosbag import bag_folder

    _, paths = logs
    assert bag_data_file(bag_folder(paths["mcap folder"])) == paths["mcap"]
    with pytest.raises(DataFormatError, match="rosbag2 sqlite3 bag.*ros2 bag convert"):
        bag_data_file(bag_folder(paths["db3"]))
    with pytest.raises(DataFormatError, match="a split rosbag2 mcap bag, 2 data files"):
        bag_data_file(bag_folder(paths["split mcap"]))
