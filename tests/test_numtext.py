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
