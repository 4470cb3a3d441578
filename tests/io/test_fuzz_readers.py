"""Fuzzing the readers: mutations of small valid CSV, MCAP and mapping files.

Every outcome must be a :class:`Recording` with finite arrays (with a warning when data was
lost) or a :class:`LoadidError`; never another exception, and the input is never modified.
The mutations are the slow set (``pytest -m slow``, which CI runs). The number of examples
scales with the hypothesis profile: ``ci`` (the default) runs about 150 in all,
``pytest -m slow --hypothesis-profile=long`` twenty times more.
"""

from __future__ import annotations

import importlib.util
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ingest_helpers import make_recording, mcap_write, ros_messages

from loadid_cli.errors import LoadidError
from loadid_cli.io import load, write_csv
from loadid_cli.types import Recording

# examples per test: half the profile's count for each of the fuzz tests below
_N = max(10, settings.default.max_examples // 2)
_FUZZ = settings(max_examples=_N, deadline=None, derandomize=False,
                 suppress_health_check=[HealthCheck.function_scoped_fixture,
                                        HealthCheck.too_slow, HealthCheck.data_too_large])
_HUGE = (2**64 - 1, 2**63 - 1, 2**63, 2**32 - 1, 2**31, 10**12, 1 << 20)
_SAMPLES = 60  # of the seed logs written here
_TREE_MAPPING = '[frames]\nfixed = "base_link"\narm1 = "arm1_ft"\n'
_JS_MAPPING = '[urdf]\nfile = "arm.urdf"\n\n[frames]\nfixed = "base_link"\narm1 = "arm1_ft"\n'
_DATA = Path(__file__).resolve().parents[1] / "data"
_CELLS = ("1e308", "-5.5e303", "nan", "inf", "", "x", "1e7", "-0", "1e-320", "0x10")


class _Seeds(dict):
    """The seed files by name (a short repr, for hypothesis' failure reports)."""

    def __repr__(self) -> str:
        return f"<seeds {sorted(self)}>"


def _seeds(folder: Path) -> dict[str, bytes]:
    rec = make_recording(np.random.default_rng(3), n_arms=1, n=_SAMPLES, rate=100.0)
    write_csv(rec, folder / "seed.csv")
    msgs = ros_messages(rec)
    mcap_write(folder / "flat.mcap", msgs, chunked=False)
    mcap_write(folder / "chunked.mcap", msgs, compression="none", chunk_size=2048)
    mcap_write(folder / "zstd.mcap", msgs, compression="zstd", chunk_size=2048)
    (folder / "plotjuggler.csv").write_bytes((_DATA / "plotjuggler_2arm.csv").read_bytes())
    from test_tf_tree import _tf_messages

    tree = [m for m in msgs if not m[0].endswith("/pose")] + _tf_messages(rec)
    mcap_write(folder / "tree.mcap", sorted(tree, key=lambda m: m[2]), compression="none",
               chunk_size=2048)
    (folder / "tree.toml").write_text(_TREE_MAPPING)
    if importlib.util.find_spec("pinocchio") is not None:
        from test_urdf import URDF, _joint_states

        js = [m for m in msgs if not m[0].endswith(("/pose", "/twist"))] + _joint_states(rec)
        mcap_write(folder / "js.mcap", sorted(js, key=lambda m: m[2]), compression="none",
                   chunk_size=2048)
        (folder / "arm.urdf").write_text(URDF)  # its second sensor link is not mapped
    if importlib.util.find_spec("rosbags") is not None:
        from test_bags import _write_db3, _write_ros1

        _write_ros1(folder / "run.bag", msgs)
        db3 = _write_db3(folder / "db3", msgs)
        (folder / "bag.db3").write_bytes(next(db3.glob("*.db3")).read_bytes())
        (folder / "metadata.yaml").write_bytes((db3 / "metadata.yaml").read_bytes())
        shutil.rmtree(db3)
    return _Seeds({p.name: p.read_bytes() for p in folder.iterdir()})


@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> dict[str, bytes]:
    return _seeds(tmp_path_factory.mktemp("seeds"))


def _length_fields(data: bytes, start: int = 8, end: int | None = None) -> list[tuple[int, str]]:
    """Offsets and struct formats of the length fields of every record (chunks: inside too)."""
    end = len(data) if end is None else end
    out, pos = [], start
    while pos + 9 <= end:
        op, n = struct.unpack_from("<BQ", data, pos)
        out.append((pos + 1, "<Q"))
        body = pos + 9
        if op == 3:  # Schema: id, name, encoding, data
            out.append((body + 2, "<I"))
        elif op == 4:  # Channel: id, schema id, topic, encoding
            out.append((body + 4, "<I"))
        elif op == 6 and body + 32 <= len(data):  # Chunk: times, sizes, crc, compression, records
            k = struct.unpack_from("<I", data, body + 28)[0]
            out += [(body + 16, "<Q"), (body + 28, "<I"), (body + 32 + k, "<Q")]
            if body + 40 + k <= len(data):
                out += _length_fields(data, body + 40 + k, min(pos + 9 + n, len(data)))
        if op == 2 or n > len(data):
            break
        pos += 9 + n
    return out


def _check_outcome(path: Path, before: bytes, mapping: Path | None = None,
                   container: bool = False) -> None:
    """``container``: the file can tell damage (MCAP), so lost samples need a warning; a CSV
    with a deleted row cannot know that it lost one."""
    try:
        rec = load(path, mapping)
    except LoadidError as err:
        assert "\n" not in str(err), str(err)  # one line
    else:
        _assert_finite(rec)
        if container and rec.n_samples < _SAMPLES:
            assert rec.warnings, "samples were lost without a warning"
    assert path.read_bytes() == before


def _assert_finite(rec: Recording) -> None:
    assert rec.n_samples > 0 and np.all(np.isfinite(rec.t))
    for s in rec.sensors:
        for a in (s.force, s.torque, s.position, s.linear_velocity, s.angular_velocity,
                  s.linear_acceleration, s.angular_acceleration, s.rotation.as_quat()):
            assert a is None or np.all(np.isfinite(a))


# ------------------------------------------------------------------------------------------
# MCAP
# ------------------------------------------------------------------------------------------

@pytest.mark.slow
@_FUZZ
@given(data=st.data(),
       name=st.sampled_from(["flat.mcap", "chunked.mcap", "zstd.mcap", "tree.mcap",
                             "js.mcap"]),
       kind=st.sampled_from(["flip", "cut", "length"]))
def test_mutated_mcap(tmp_path, seeds, data, name, kind):
    raw = bytearray(seeds[name])
    if kind == "flip":
        for _ in range(data.draw(st.integers(1, 4))):
            i = data.draw(st.integers(8, len(raw) - 1))
            raw[i] ^= data.draw(st.integers(1, 255))
    elif kind == "cut":
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    else:
        pos, fmt = data.draw(st.sampled_from(_length_fields(bytes(raw))))
        value = data.draw(st.sampled_from(_HUGE))
        struct.pack_into(fmt, raw, pos, value & (2 ** (8 * struct.calcsize(fmt)) - 1))
    p = tmp_path / f"m-{name}"
    p.write_bytes(bytes(raw))
    if name not in seeds:
        pytest.skip(f"{name}: its reader's extra is not installed")
    mapping = None
    if name == "tree.mcap":  # the poses only in the tf tree
        mapping = tmp_path / "tree.toml"
        mapping.write_bytes(seeds["tree.toml"])
    elif name == "js.mcap":  # the poses from the joint states and a URDF
        mapping = tmp_path / "js.toml"
        mapping.write_text(_JS_MAPPING)
        (tmp_path / "arm.urdf").write_bytes(seeds["arm.urdf"])
    _check_outcome(p, bytes(raw), mapping=mapping, container=True)


@pytest.mark.slow
@_FUZZ
@given(data=st.data(), name=st.sampled_from(["run.bag", "bag.db3"]),
       kind=st.sampled_from(["flip", "cut"]))
def test_mutated_bag(tmp_path, seeds, data, name, kind):
    """ROS 1 bags and rosbag2 sqlite3 bags, read through rosbags."""
    if name not in seeds:
        pytest.skip("rosbags is not installed")
    raw = bytearray(seeds[name])
    if kind == "flip":
        for _ in range(data.draw(st.integers(1, 4))):
            raw[data.draw(st.integers(0, len(raw) - 1))] ^= data.draw(st.integers(1, 255))
    else:
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    if name == "bag.db3":
        folder = tmp_path / "bag"
        folder.mkdir(exist_ok=True)
        (folder / "metadata.yaml").write_bytes(seeds["metadata.yaml"])
        name = "bag/" + Path(next(iter(_db3_name(seeds)))).name
        (tmp_path / name).write_bytes(bytes(raw))
        target = folder
    else:
        (tmp_path / name).write_bytes(bytes(raw))
        target = tmp_path / name
    try:
        rec = load(target)
    except LoadidError as err:
        assert "\n" not in str(err), str(err)
    else:
        _assert_finite(rec)
    assert (tmp_path / name).read_bytes() == bytes(raw)


def _db3_name(seeds) -> list[str]:
    """The data file that the bag's metadata.yaml names."""
    text = seeds["metadata.yaml"].decode()
    return [line.split("- ", 1)[1].strip() for line in text.splitlines()
            if line.strip().startswith("- ") and line.strip().endswith(".db3")][:1]


# ------------------------------------------------------------------------------------------
# CSV
# ------------------------------------------------------------------------------------------

def _csv_mutation(data, text: str) -> str:
    lines = text.splitlines()
    if not lines:
        return text
    kind = data.draw(st.sampled_from(["del_line", "dup_line", "del_col", "dup_col", "cell",
                                      "flip", "cut"]))
    if kind in ("del_line", "dup_line"):
        i = data.draw(st.integers(0, len(lines) - 1))
        lines[i:i + 1] = [] if kind == "del_line" else [lines[i], lines[i]]
    elif kind in ("del_col", "dup_col", "cell"):
        rows = [line.split(",") for line in lines]
        j = data.draw(st.integers(0, len(rows[0]) - 1))
        if kind == "cell":
            i = data.draw(st.integers(0, len(rows) - 1))
            if j < len(rows[i]):
                rows[i][j] = data.draw(st.sampled_from(_CELLS))
        else:
            for r in rows:
                if j < len(r):
                    r[j:j + 1] = [] if kind == "del_col" else [r[j], r[j]]
        lines = [",".join(r) for r in rows]
    else:
        raw = bytearray(text.encode())
        if kind == "flip":
            i = data.draw(st.integers(0, len(raw) - 1))
            raw[i] ^= data.draw(st.integers(1, 255))
        else:
            raw = raw[: data.draw(st.integers(0, len(raw)))]
        return raw.decode("utf-8", "replace")
    return "\n".join(lines) + "\n"


@pytest.mark.slow
@_FUZZ
@given(data=st.data(), n=st.integers(1, 3), name=st.sampled_from(["seed.csv",
                                                                  "plotjuggler.csv"]))
def test_mutated_csv(tmp_path, seeds, data, n, name):
    text = seeds[name].decode()
    for _ in range(n):
        text = _csv_mutation(data, text)
    p = tmp_path / "m.csv"
    p.write_text(text)
    _check_outcome(p, p.read_bytes())


# ------------------------------------------------------------------------------------------
# Mapping files
# ------------------------------------------------------------------------------------------

_MAPPING = """reference = "arm1"
gravity = [0.0, 0.0, -9.81]
time_unit = "s"
time_source = "header"
twist_frame = "world"
wrench = "on-load"

[sensors.arm1]
wrench = "on-load"
twist_frame = "world"

[derivative]
window = 0.05
order = 3

[alignment]
max_gap = 0.5
"""
_TOKENS = ("arm9", "arm_2", "nan", "inf", "-1", "1e308", "0", "[]", "{}", '"x"', "oder",
           "fxx", "[columns]", '"arm1.fxx" = "arm1.fx"', "[frames]", 'arm1 = "ft"', "[topics]",
           '"arm1.wrench" = "/nope"', '"arm1.pose" = "/arm1/wrench"', "[sensors]", "=",
           'fixed = "base_link"', 'arm1 = "arm1_ft"', "[alignment]", 'base = "arm1.pose"')


def _mapping_mutation(data, text: str) -> str:
    lines = text.splitlines()
    if not lines:
        return data.draw(st.sampled_from(_TOKENS))
    kind = data.draw(st.sampled_from(["del_line", "dup_line", "token", "line", "flip"]))
    i = data.draw(st.integers(0, len(lines) - 1))
    if kind == "del_line":
        del lines[i]
    elif kind == "dup_line":
        lines.insert(i, lines[i])
    elif kind == "token":  # replace one word of a line
        words = lines[i].split(" ") or [""]
        words[data.draw(st.integers(0, len(words) - 1))] = data.draw(st.sampled_from(_TOKENS))
        lines[i] = " ".join(words)
    elif kind == "line":
        lines.insert(i, data.draw(st.sampled_from(_TOKENS)))
    else:
        raw = bytearray(text.encode())
        raw[data.draw(st.integers(0, len(raw) - 1))] ^= data.draw(st.integers(1, 255))
        return raw.decode("utf-8", "replace")
    return "\n".join(lines) + "\n"


@pytest.mark.slow
@_FUZZ
@given(data=st.data(), log=st.sampled_from(["seed.csv", "flat.mcap", "tree.mcap"]),
       n=st.integers(1, 3))
def test_mutated_mapping(tmp_path, seeds, data, log, n):
    text = _TREE_MAPPING if log == "tree.mcap" else _MAPPING
    for _ in range(n):
        text = _mapping_mutation(data, text)
    m = tmp_path / "m.toml"
    m.write_text(text)
    p = tmp_path / log
    p.write_bytes(seeds[log])
    mapping_before = m.read_bytes()
    _check_outcome(p, seeds[log], mapping=m)
    assert m.read_bytes() == mapping_before


def test_seeds_read_cleanly(tmp_path, seeds):
    """The unmutated seeds give full recordings without warnings (so mutations are the cause)."""
    (tmp_path / "tree.toml").write_bytes(seeds["tree.toml"])
    (tmp_path / "js.toml").write_text(_JS_MAPPING)
    if "arm.urdf" in seeds:
        (tmp_path / "arm.urdf").write_bytes(seeds["arm.urdf"])
    for name, raw in seeds.items():
        if name in ("bag.db3", "metadata.yaml", "tree.toml", "arm.urdf"):
            continue
        p = tmp_path / name
        p.write_bytes(raw)
        maps = {"tree.mcap": tmp_path / "tree.toml", "js.mcap": tmp_path / "js.toml"}
        rec = load(p, maps.get(name))
        if name == "plotjuggler.csv":  # its pose ends a sample before its wrench
            assert rec.n_samples == 99 and len(rec.warnings) == 1
        else:
            assert rec.n_samples == _SAMPLES and rec.warnings == (), (name, rec.warnings)
    m = tmp_path / "m.toml"
    m.write_text(_MAPPING)
    assert load(tmp_path / "flat.mcap", m).n_samples == _SAMPLES
