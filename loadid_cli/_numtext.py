"""Numbers as CSV text, compiled with numba: Python's ``%.6f`` and ``%.10g``, byte for byte.

Used where a long table is written while numba is loaded (or worth loading): the trajectory of
:mod:`loadid_cli.estimators.recursive` (``Trajectory.to_csv``) and the tables of
:func:`loadid_cli.io.csv_write.write_table` (``loadid simulate``, ``loadid compensate``). Both
keep Python's formatting as the reference, which the tests compare with
(``tests/estimators/test_recursive_fast.py``, ``tests/io/test_csv_write_fast.py``).

This module imports numba: import it only where numba is wanted.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["fallbacks", "fallback_bytes", "put_int", "put_g10", "put_f6", "rows_pieces",
           "rows_text", "write_rows"]

#: rows of a piece of :func:`rows_text` (below this, a table is written as one piece)
PIECE_ROWS = 4096


def _jit(func):
    return numba.njit(cache=True, fastmath=False)(func)


def _jit_nogil(func):
    # runs long on arrays alone: without the GIL, so that pieces of a table are written by
    # several threads at once (rows_text)
    return numba.njit(cache=True, fastmath=False, nogil=True)(func)


# Python formats about 4·10⁶ numbers a second; a 10-minute log with rows every 10 ms has
# 2.8·10⁶ of them. The kernels below write the same text as ``"%.6f" % t`` and ``"%.10g" % v``:
# the decimal mantissa is ``rint(|v| · 10^k)`` with an exact power of ten, whose one rounding
# error (below 1.2e-6 of a unit in the last digit) can decide the last digit only when the
# scaled value lies within 1e-5 of a half-integer; those values (a few in 10⁴), and what lies
# beyond the exact powers of ten, are formatted by Python (:func:`fallbacks`).

_POW10 = np.array([10.0**k for k in range(23)])
_AMBIGUOUS = 1e-5
_LOG10_2 = 0.30102999566398120
#: "00", "01", … "99": two digits of a mantissa at a time
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode("ascii"),
                       dtype=np.uint8).copy()


@_jit
def _scaled(ax, k):
    """``ax · 10^k`` rounded once, or −1 when ``10^|k|`` is not exact in double."""
    if 0 <= k <= 22:
        return ax * _POW10[k]
    if -22 <= k < 0:
        return ax / _POW10[-k]
    return -1.0


@_jit
def _g10_parts(v):
    """``(mantissa, exponent, ok)``: ``|v| ≈ m · 10^(e−9)`` with ``10⁹ ≤ m < 10¹⁰``."""
    ax = abs(v)
    if not (ax > 0.0 and ax < np.inf):
        return 0, 0, ax == 0.0
    # the decimal exponent from the binary one, at most one below floor(log10 |v|) (a
    # logarithm costs more); the loop raises it. Never above: from above, a mantissa within
    # 5e-10 of 10¹⁰ would be taken one decade too high. Below 1e-13 the estimate could be
    # one decade past the exact powers of ten: there, the logarithm, as before.
    e = int(np.floor((math.frexp(ax)[1] - 1) * _LOG10_2))
    if e < -13:
        e = int(np.floor(np.log10(ax)))
    for _ in range(3):  # log10 can be off by one next to a power of ten
        mf = _scaled(ax, 9 - e)
        if mf < 0.0:
            return 0, 0, False
        if mf < 999999999.5:
            e -= 1
        elif mf >= 9999999999.5:
            if mf - 9999999999.5 < _AMBIGUOUS:
                # the rounded product decides the decade here: a mantissa of 9999999999.49…
                # would be written one decade up, as 1 (9.9999999995e-13 as 1e-12)
                return 0, 0, False
            e += 1
        else:
            frac = mf - np.floor(mf)
            if abs(frac - 0.5) < _AMBIGUOUS:
                return 0, 0, False
            m = int(np.rint(mf))
            if m >= 10000000000:  # pragma: no cover - excluded by the range test above
                m //= 10
                e += 1
            return m, e, True
    return 0, 0, False  # pragma: no cover


@_jit
def _f6_parts(v):
    """``(units, ok)`` with ``|v| ≈ units · 10⁻⁶``."""
    ax = abs(v)
    if not ax < 1e8:  # NaN, inf, or where the product's rounding reaches the digits
        return 0, False
    mf = ax * 1e6
    frac = mf - np.floor(mf)
    if abs(frac - 0.5) < _AMBIGUOUS:
        return 0, False
    return int(np.rint(mf)), True


@_jit_nogil
def fallbacks(values, first_f6=True):
    """Which entries of ``values`` Python must format: column 0 as ``%.6f`` when ``first_f6``,
    the others as ``%.10g`` (NaN and ±inf never: the kernels write them)."""
    rows, cols = values.shape
    out = np.zeros((rows, cols), dtype=np.bool_)
    for i in range(rows):
        start = 0
        if first_f6:
            out[i, 0] = not _f6_parts(values[i, 0])[1]
            start = 1
        for j in range(start, cols):
            v = values[i, j]
            out[i, j] = np.isfinite(v) and not _g10_parts(v)[2]
    return out


@_jit
def put_int(buf, at, m, width):
    """Write the non-negative ``m`` with at least ``width`` digits; return the new end."""
    n = 1
    top = 10
    while m >= top and n < 19:
        n += 1
        top *= 10
    if n < width:
        n = width
    for q in range(n - 1, -1, -1):
        buf[at + q] = 48 + m % 10
        m //= 10
    return at + n


@_jit
def _put_special(buf, at, v):
    """``nan``, ``inf`` or ``-inf``, as Python writes them (``nan`` for a negative NaN too)."""
    if v < 0.0:
        buf[at] = 45
        at += 1
    if np.isnan(v):
        buf[at], buf[at + 1], buf[at + 2] = 110, 97, 110
    else:
        buf[at], buf[at + 1], buf[at + 2] = 105, 110, 102
    return at + 3


@_jit
def _put_fixed(buf, at, digits, nd, e):
    """The digits of ``%g``'s fixed notation, ``-4 ≤ e < 10`` (trailing zeros stripped)."""
    if e >= 0:
        for q in range(e + 1):
            buf[at] = digits[q]
            at += 1
        if nd > e + 1:
            buf[at] = 46  # '.'
            at += 1
            for q in range(e + 1, nd):
                buf[at] = digits[q]
                at += 1
        return at
    buf[at] = 48
    buf[at + 1] = 46
    at += 2
    for _ in range(-e - 1):
        buf[at] = 48
        at += 1
    for q in range(nd):
        buf[at] = digits[q]
        at += 1
    return at


@_jit
def put_g10(buf, at, v, digits):
    if not np.isfinite(v):
        return _put_special(buf, at, v)
    m, e, _ = _g10_parts(v)
    if v < 0.0 or (v == 0.0 and np.signbit(v)):
        buf[at] = 45  # '-'
        at += 1
    if m == 0:
        buf[at] = 48
        return at + 1
    # two digits at a time, in unsigned arithmetic (no sign corrections of // and %)
    u = np.uint64(m)
    hundred = np.uint64(100)
    one = np.uint64(1)
    for q in range(8, 0, -2):
        r = u % hundred
        u = u // hundred
        digits[q] = _PAIRS[2 * r]
        digits[q + 1] = _PAIRS[2 * r + one]
    digits[0] = _PAIRS[2 * u]
    digits[1] = _PAIRS[2 * u + one]
    nd = 10
    while nd > 1 and digits[nd - 1] == 48:
        nd -= 1
    if -4 <= e < 10:
        return _put_fixed(buf, at, digits, nd, e)
    buf[at] = digits[0]
    at += 1
    if nd > 1:
        buf[at] = 46
        at += 1
        for q in range(1, nd):
            buf[at] = digits[q]
            at += 1
    buf[at] = 101  # 'e'
    buf[at + 1] = 45 if e < 0 else 43
    return put_int(buf, at + 2, abs(e), 2)


@_jit
def put_f6(buf, at, v):
    units, _ = _f6_parts(v)
    if v < 0.0 or (v == 0.0 and np.signbit(v)):
        buf[at] = 45
        at += 1
    at = put_int(buf, at, units // 1000000, 1)
    buf[at] = 46
    return put_int(buf, at + 1, units % 1000000, 6)


@_jit_nogil
def write_rows(values, mask, fb_bytes, fb_offsets, first_f6, nan_empty, counts,  # noqa: PLR0913
               newline, buf):
    """CSV rows of ``values`` into ``buf``; returns the number of bytes written.

    Column 0 as ``%.6f`` when ``first_f6``, the others as ``%.10g``; NaN as an empty field when
    ``nan_empty`` (pandas' ``na_rep``), else ``nan``; ±inf as ``inf``/``-inf``. Entries flagged
    in ``mask`` (:func:`fallbacks`) are copied, in row-major order, from
    ``fb_bytes[fb_offsets[k]:fb_offsets[k+1]]``. When ``counts`` is not empty, each row ends
    with ``,%d`` of its count; every row then ends with the bytes ``newline``.
    """
    rows, cols = values.shape
    digits = np.empty(10, dtype=np.uint8)
    at = 0
    k = 0
    for i in range(rows):
        for j in range(cols):
            if j:
                buf[at] = 44  # ','
                at += 1
            v = values[i, j]
            if mask[i, j]:
                for q in range(fb_offsets[k], fb_offsets[k + 1]):
                    buf[at] = fb_bytes[q]
                    at += 1
                k += 1
            elif first_f6 and j == 0:
                at = put_f6(buf, at, v)
            elif not (nan_empty and np.isnan(v)):
                at = put_g10(buf, at, v, digits)
        if counts.size:
            buf[at] = 44
            at += 1
            c = counts[i]
            if c < 0:
                buf[at] = 45
                at += 1
                c = -c
            at = put_int(buf, at, c, 1)
        for q in range(newline.size):
            buf[at] = newline[q]
            at += 1
    return at


def fallback_bytes(values: np.ndarray, first_f6: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The entries that Python formats (:func:`fallbacks`), as the kernels take them.

    Returns ``mask``, the bytes of those entries' text in row-major order (``%.6f`` in column
    0 when ``first_f6``, else ``%.10g``) and their offsets (one more than the entries).
    """
    mask = fallbacks(values, first_f6)
    rows, cols = np.nonzero(mask)
    text = [("%.6f" if first_f6 and c == 0 else "%.10g") % values[r, c]
            for r, c in zip(rows, cols, strict=True)]
    data = np.frombuffer("".join(text).encode("ascii"), dtype=np.uint8)
    offsets = np.zeros(len(text) + 1, dtype=np.int64)
    np.cumsum([len(x) for x in text], out=offsets[1:])
    return mask, data, offsets


def rows_pieces(values: np.ndarray, first_f6: bool, nan_empty: bool, counts: np.ndarray,  # noqa: PLR0913
                newline: bytes, pieces: int = 1, map_fn=map) -> list[np.ndarray]:
    """The CSV rows of ``values`` (and ``counts``) by :func:`write_rows`, in pieces of rows.

    Parameters
    ----------
    values : (rows, cols) ndarray
    first_f6, nan_empty, counts
        As for :func:`write_rows` (``counts`` empty for none).
    newline : bytes
        The end of every row.
    pieces : int
        Pieces to write apart (at most one per :data:`PIECE_ROWS` rows), each into its own
        buffer.
    map_fn : callable
        ``map`` or an order-keeping parallel map (:func:`loadid_cli._parallel.ordered_map`):
        the pieces are independent and :func:`write_rows` runs without the GIL.

    Returns
    -------
    list of ndarray
        The pieces' texts in order, as uint8 arrays (buffers that a binary file writes
        without a copy); joined, the same bytes for any ``pieces``.
    """
    rows = values.shape[0]
    pieces = max(1, min(int(pieces), rows // PIECE_ROWS))
    bounds = np.linspace(0, rows, pieces + 1).astype(np.int64)
    end = np.frombuffer(newline, dtype=np.uint8)

    def piece(k: int) -> np.ndarray:
        lo, hi = int(bounds[k]), int(bounds[k + 1])
        block = np.ascontiguousarray(values[lo:hi], dtype=float)
        mask, fb_bytes, fb_offsets = fallback_bytes(block, first_f6)
        # at most 24 bytes a number (a sign, 10 digits, a point, e±NNN, a comma), and a count
        buf = np.empty(block.size * 24 + (hi - lo) * (24 + end.size) + 16, dtype=np.uint8)
        n = write_rows(block, mask, fb_bytes, fb_offsets, first_f6, nan_empty,
                       counts[lo:hi] if counts.size else counts, end, buf)
        return buf[:n]

    return list(map_fn(piece, range(pieces)))


def rows_text(values: np.ndarray, first_f6: bool, nan_empty: bool, counts: np.ndarray,  # noqa: PLR0913
              newline: bytes, pieces: int = 1, map_fn=map, head: bytes = b"") -> bytes:
    """:func:`rows_pieces` joined, after ``head`` (a header): the table's text as bytes."""
    return b"".join([head, *rows_pieces(values, first_f6, nan_empty, counts, newline,
                                         pieces=pieces, map_fn=map_fn)])
