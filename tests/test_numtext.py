"""The CSV text kernel written in pieces: the same bytes as in one piece, and as Python's."""

from __future__ import annotations

import numpy as np
import pytest

from loadid_cli._parallel import ordered_map

pytest.importorskip("numba")

from loadid_cli import _numtext  # noqa: E402 - imports numba

#: values whose last digit the kernel leaves to Python, NaN and infinities
_SPECIAL = np.array([9.9999999995e-5, 1.00000000005, 999999999.95, 1e23, 5e-324, np.nan,
                     np.inf, -np.inf, -0.0])


@pytest.mark.parametrize("first_f6, nan_empty, with_counts", [(True, False, True),
                                                              (False, True, False)])
def test_pieces_give_the_bytes_of_one_piece_and_of_python(rng, monkeypatch, first_f6,
                                                           nan_empty, with_counts):
    monkeypatch.setenv("LOADID_NUM_THREADS", "3")
    rows = 3 * _numtext.PIECE_ROWS + 17
    values = rng.normal(size=(rows, 5)) * 10.0 ** rng.integers(-8, 12, size=(rows, 5))
    # fallback entries in every piece, so that each piece finds its own
    for at in (5, _numtext.PIECE_ROWS + 3, 2 * _numtext.PIECE_ROWS + 1, rows - 1):
        values[at, 1:] = _SPECIAL[at % 5 : at % 5 + 4]
    counts = rng.integers(0, 40, size=rows) if with_counts else np.zeros(0, dtype=np.int64)
    one = _numtext.rows_text(values, first_f6, nan_empty, counts, b"\r\n")
    for pieces in (2, 3, 50):
        assert _numtext.rows_text(values, first_f6, nan_empty, counts, b"\r\n", pieces=pieces,
                                  map_fn=ordered_map) == one

    def python(v: float, first: bool) -> str:
        if nan_empty and np.isnan(v):
            return ""
        return ("%.6f" if first and first_f6 else "%.10g") % v

    lines = one.decode("ascii").split("\r\n")
    assert lines[-1] == "" and len(lines) == rows + 1
    for i in (0, 5, _numtext.PIECE_ROWS + 3, 2 * _numtext.PIECE_ROWS + 1, rows - 1):
        want = [python(v, j == 0) for j, v in enumerate(values[i])]
        if with_counts:
            want.append(str(counts[i]))
        assert lines[i] == ",".join(want)


def _decade_edges() -> np.ndarray:
    """Values next to every power of ten the kernels write (and beyond): where the decimal
    exponent estimated from the binary one is one decade low, and where a mantissa of ten
    digits rounds up to the next decade."""
    k = np.arange(-26, 40, dtype=float)
    base = 10.0**k
    factors = [1.0, 1.0 - 2e-16, 1.0 + 2e-16, 0.99999999995, 0.999999999949, 0.999999999951,
               0.9999999996, 0.99999999996, 1.0000000004, 2.0**0.5, 3.16227766, 5.0, 8.0]
    v = np.concatenate([base * f for f in factors])
    # numbers just below and above each power of two (a new binary exponent) near 1e-13
    two = 2.0 ** np.arange(-60, 120, dtype=float)
    v = np.concatenate([v, two, np.nextafter(two, 0.0), np.nextafter(two, np.inf)])
    return np.concatenate([v, -v])


def test_ten_digit_text_at_the_decade_edges_is_pythons():
    """``%.10g`` next to the powers of ten and two: the exponent from ``frexp`` (at most one
    decade low, raised by the loop) and the two-digit writes give Python's text."""
    v = _decade_edges()
    text = _numtext.rows_text(v[:, None], False, False, np.zeros(0, dtype=np.int64), b"\n")
    assert text.decode("ascii").split("\n")[:-1] == [f"{x:.10g}" for x in v]


def test_ten_digit_parts_take_the_exponent_of_the_logarithm():
    """Where the kernel writes a number itself, its decimal exponent is ``floor(log10|v|)``
    or, when the mantissa rounds up to 10¹⁰, one more: never one decade too many."""
    v = np.abs(_decade_edges())
    for x in v:
        m, e, ok = _numtext._g10_parts(x)
        if not ok or x == 0.0:
            continue
        e_log = int(np.floor(np.log10(x)))
        assert e in (e_log, e_log + 1), x
        assert 10**9 <= m < 10**10
        assert float(f"{x:.10g}") == float(f"{m}e{e - 9}")


def test_pieces_are_the_joined_text(rng):
    values = rng.normal(size=(3 * _numtext.PIECE_ROWS, 3))
    counts = rng.integers(0, 5, size=values.shape[0])
    parts = _numtext.rows_pieces(values, True, False, counts, b"\n", pieces=3,
                                 map_fn=ordered_map)
    assert len(parts) == 3 and all(p.dtype == np.uint8 for p in parts)
    assert b"".join(parts) == _numtext.rows_text(values, True, False, counts, b"\n")
