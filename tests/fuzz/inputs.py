"""Small valid inputs for the CLI fuzz tests, and the mutations that damage them.

Every input is a few kilobytes so that one example (one mutation, one to three CLI runs) takes
some tens of milliseconds; the CI profile runs a few hundred examples, ``--hypothesis-profile
long`` many more (profiles in tests/conftest.py).
"""

from __future__ import annotations

import struct
from functools import cache

import numpy as np
from hypothesis import strategies as st

from loadid_cli.io import write_csv
from tests.helpers.newton_euler import make_recording, random_load, smooth_motion

#: what a damaged cell may become
CELLS = ["nan", "inf", "-inf", "1e308", "-5.5e303", "", "x", "0", "1e-320", "--1", "1,2"]
#: values written over a length field of a binary file
HUGE = [2**32 - 1, 2**31, 2**63 - 1, 2**64 - 1, 2**40]


def _recording(n: int = 60, with_acceleration: bool = False):
    rng = np.random.default_rng(5)
    load_ = random_load(rng, 2)
    t = np.arange(n) * 0.01
    rot0, w, dw, acc, vel, pos = smooth_motion(t, amplitude=(1.0, 0.9, 0.8),
                                               periods=(0.5, 0.4, 0.3), linear=0.05)
    return make_recording(load_, t, rot0, w, dw, acc, vel_c=vel, pos_c=pos,
                          offsets=np.full((2, 6), 0.1), noise_std=0.05, rng=rng,
                          with_acceleration=with_acceleration, distribution="pinv")


@cache
def csv_bytes() -> bytes:
    """Two arms, 60 samples at 100 Hz, canonical CSV without accelerations."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "run.csv"
        write_csv(_recording(), p)
        return p.read_bytes()


@cache
def mcap_bytes() -> bytes:
    """The same kind of log as ROS 2 MCAP (with accelerations), without the extras."""
    import tempfile
    from pathlib import Path

    from loadid_cli.io.mcap_write import write_mcap

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "run.mcap"
        write_mcap(_recording(with_acceleration=True), p, extras=False)
        return p.read_bytes()


def mapped_csv_bytes() -> bytes:
    """:func:`csv_bytes` with the first arm's columns renamed (``arm1.fx`` → ``left_fx``)."""
    text = csv_bytes().decode()
    head, rest = text.split("\n", 1)
    cols = [c.replace("arm1.", "left_") for c in head.split(",")]
    return (",".join(cols) + "\n" + rest).encode()


MAPPING = """\
reference = "arm1"
gravity = [0.0, 0.0, -9.81]
time_unit = "s"
twist_frame = "world"
wrench = "on-load"

[columns]
"arm1.fx" = "left_fx"
"arm1.fy" = "left_fy"
"arm1.fz" = "left_fz"
"arm1.tx" = "left_tx"
"arm1.ty" = "left_ty"
"arm1.tz" = "left_tz"
"arm1.px" = "left_px"
"arm1.py" = "left_py"
"arm1.pz" = "left_pz"
"arm1.qw" = "left_qw"
"arm1.qx" = "left_qx"
"arm1.qy" = "left_qy"
"arm1.qz" = "left_qz"
"arm1.vx" = "left_vx"
"arm1.vy" = "left_vy"
"arm1.vz" = "left_vz"
"arm1.wx" = "left_wx"
"arm1.wy" = "left_wy"
"arm1.wz" = "left_wz"

[sensors.arm2]
wrench = "on-load"

[derivative]
window = 0.05
order = 3
"""


def mcap_records(data: bytes) -> list[tuple[int, int]]:
    """(offset, length) of the top-level records after the 8-byte magic."""
    out = []
    i = 8
    while i + 9 <= len(data):
        op = data[i]
        (length,) = struct.unpack_from("<Q", data, i + 1)
        out.append((i, length))
        if op == 0x02 or i + 9 + length > len(data):  # footer, or no sane length
            break
        i += 9 + length
    return out


# -- mutations ----------------------------------------------------------------------------------
# A strategy draws a small description of the damage (a tuple that hypothesis prints and
# shrinks); ``apply`` makes the damaged bytes from it.
def byte_mutation(size: int) -> st.SearchStrategy[tuple]:
    """Flips, a truncation, or a run of bytes overwritten: any file."""
    pos = st.integers(0, size - 1)
    return st.one_of(
        st.tuples(st.just("flip"), st.lists(st.tuples(pos, st.integers(1, 255)), min_size=1,
                                            max_size=3)),
        st.tuples(st.just("truncate"), pos),
        st.tuples(st.just("overwrite"), pos,
                  st.sampled_from([b"\xff" * 8, b"\x00" * 8, b"\x7f" * 4])),
    )


def _apply_bytes(m: tuple, data: bytes) -> bytes:
    buf = bytearray(data)
    if m[0] == "flip":
        for i, mask in m[1]:
            buf[i] ^= mask
    elif m[0] == "truncate":
        buf = buf[: m[1]]
    else:
        buf[m[1] : m[1] + len(m[2])] = m[2]
    return bytes(buf)


def mcap_mutation(data: bytes) -> st.SearchStrategy[tuple]:
    """Byte damage, or a length field (of a record, or a string, map, array or chunk length
    inside one) set to a huge value."""
    recs = mcap_records(data)
    return st.one_of(
        byte_mutation(len(data)),
        st.tuples(st.just("record-length"), st.integers(0, len(recs) - 1), st.sampled_from(HUGE)),
        st.tuples(st.just("inner-length"), st.integers(0, len(recs) - 1), st.floats(0, 1),
                  st.sampled_from(HUGE), st.sampled_from([4, 8])),
    )


def apply_mcap(m: tuple, data: bytes) -> bytes:
    if m[0] not in ("record-length", "inner-length"):
        return _apply_bytes(m, data)
    buf = bytearray(data)
    off, length = mcap_records(data)[m[1]]
    if m[0] == "record-length":
        struct.pack_into("<Q", buf, off + 1, m[2])
        return bytes(buf)
    _, _, where, value, width = m
    inner = off + 9 + int(where * max(0, length - width))
    if inner + width <= len(buf):
        struct.pack_into("<Q" if width == 8 else "<I", buf, inner, value & (2 ** (8 * width) - 1))
    return bytes(buf)


def csv_mutation(data: bytes) -> st.SearchStrategy[tuple]:
    """Byte damage, or lines and columns deleted or duplicated, or a cell replaced."""
    n_lines = data.count(b"\n")
    n_cols = data.split(b"\n", 1)[0].count(b",") + 1
    line = st.integers(0, n_lines - 1)
    return st.one_of(
        byte_mutation(len(data)),
        st.tuples(st.sampled_from(["del-line", "dup-line"]), line),
        st.tuples(st.sampled_from(["del-col", "dup-col"]), st.integers(0, n_cols - 1)),
        st.tuples(st.just("cell"), st.integers(1, n_lines - 1), st.integers(0, n_cols - 1),
                  st.sampled_from(CELLS)),
    )


def apply_csv(m: tuple, data: bytes) -> bytes:
    if m[0] in ("flip", "truncate", "overwrite"):
        return _apply_bytes(m, data)
    body = [x for x in data.decode().split("\n") if x]
    if m[0] == "del-line":
        del body[m[1]]
    elif m[0] == "dup-line":
        body.insert(m[1], body[m[1]])
    elif m[0] in ("del-col", "dup-col"):
        rows = [r.split(",") for r in body]
        for r in rows:
            if m[1] < len(r):
                if m[0] == "del-col":
                    del r[m[1]]
                else:
                    r.insert(m[1], r[m[1]])
        body = [",".join(r) for r in rows]
    else:
        row = body[m[1]].split(",")
        row[m[2] % len(row)] = m[3]
        body[m[1]] = ",".join(row)
    return ("\n".join(body) + "\n").encode()


VALUES = ['"nope"', "nan", "inf", "-1", "0", "[1, 2]", "1e308", "{}", '"sensor"', '"ms"', "true",
          "[0.0, 0.0, -1e308]", "[nan, 0, 0]", "1e-300",
          '"arm9"']
KEYS = ["oder", '"arm9.fx"', '"arm1.fxx"', "xx", "window"]
TABLES = ["[sensors.arm9]", "[sensors.arm_2]", "[columns]", "[[x]]", "[derivative]", "junk"]


def toml_mutation(text: str) -> st.SearchStrategy[tuple]:
    """Byte damage, lines deleted or duplicated, a value, a key or a table replaced."""
    line = st.integers(0, text.count("\n"))
    return st.one_of(
        byte_mutation(len(text.encode())),
        st.tuples(st.sampled_from(["del-line", "dup-line"]), line),
        st.tuples(st.just("value"), line, st.sampled_from(VALUES)),
        st.tuples(st.just("key"), line, st.sampled_from(KEYS)),
        st.tuples(st.just("table"), line, st.sampled_from(TABLES)),
    )


def apply_toml(m: tuple, text: str) -> bytes:
    if m[0] in ("flip", "truncate", "overwrite"):
        return _apply_bytes(m, text.encode())
    lines = text.split("\n")
    i = m[1]
    if m[0] == "del-line":
        del lines[i]
    elif m[0] == "dup-line":
        lines.insert(i, lines[i])
    elif m[0] in ("value", "key") and "=" in lines[i]:
        key, _, value = lines[i].partition("=")
        lines[i] = f"{key}= {m[2]}" if m[0] == "value" else f"{m[2]} ={value}"
    else:
        lines[i] = m[2] if m[0] == "table" else lines[i] + f" {m[2]}"
    return "\n".join(lines).encode()
