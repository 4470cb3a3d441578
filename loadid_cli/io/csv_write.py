"""Writer of the canonical CSV log format (the format that :func:`~loadid_cli.io.csv.read_csv`
reads).

Kept apart from the reader so that writing a log (``loadid simulate``) does not import pandas:
the rows are formatted by one ``%``-format per row over a float table, which gives the same bytes
as ``pandas.DataFrame.to_csv(float_format="%.10g")`` (NaN as an empty field) about eight times
faster. Columns that are not floating point (integers, booleans, text) are written by pandas.
When numba is loaded already (``loadid simulate`` runs compiled), or the table is long enough
to pay for loading it, the rows are written by the compiled formatter of
:mod:`loadid_cli._numtext`, the same bytes (``tests/io/test_csv_write_fast.py``) without a
Python string per row; Python's ``%`` formatting stays the reference.
"""

from __future__ import annotations

import csv as _csv
import importlib.util
import io as _io
import os
import sys
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from .._parallel import ordered_map, thread_count
from ..errors import OptionError
from ..types import Recording

__all__ = ["write_csv", "recording_columns", "write_table", "FLOAT_FORMAT"]

#: Format of every floating-point value: ten significant digits, as pandas' ``float_format``.
FLOAT_FORMAT = "%.10g"
_BLOCK = 20_000  # rows formatted per write: bounds the memory of the text of a long log
#: Below this many numbers a table is formatted by Python unless numba is loaded already:
#: importing numba and loading its cached kernels (``benchmarks/bench_rls.py`` prints that
#: time) would cost more than it saves.
_COMPILED_MIN_VALUES = 5_000_000


def recording_columns(recording: Recording, extras: bool = True) -> dict[str, np.ndarray]:
    """The columns of the canonical CSV of ``recording``, by name, in file order.

    ``t``, then per sensor ``<name>.fx … tz, px … pz, qw … qz, vx … vz, wx … wz`` and, when the
    recording has them, ``ax … az, dwx … dwz``; then the extras (when ``extras``).
    """
    cols: dict[str, np.ndarray] = {"t": recording.t}
    for s in recording.sensors:
        q = s.rotation.as_quat()
        parts = {
            "fx": s.force[:, 0], "fy": s.force[:, 1], "fz": s.force[:, 2],
            "tx": s.torque[:, 0], "ty": s.torque[:, 1], "tz": s.torque[:, 2],
            "px": s.position[:, 0], "py": s.position[:, 1], "pz": s.position[:, 2],
            "qw": q[:, 3], "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2],
            "vx": s.linear_velocity[:, 0], "vy": s.linear_velocity[:, 1],
            "vz": s.linear_velocity[:, 2],
            "wx": s.angular_velocity[:, 0], "wy": s.angular_velocity[:, 1],
            "wz": s.angular_velocity[:, 2],
        }
        if s.linear_acceleration is not None:
            parts.update(ax=s.linear_acceleration[:, 0], ay=s.linear_acceleration[:, 1],
                         az=s.linear_acceleration[:, 2])
        if s.angular_acceleration is not None:
            parts.update(dwx=s.angular_acceleration[:, 0], dwy=s.angular_acceleration[:, 1],
                         dwz=s.angular_acceleration[:, 2])
        cols.update({f"{s.name}.{k}": v for k, v in parts.items()})
    if extras:
        cols.update(recording.extras)
    return cols


def _row(values: list[float]) -> str:
    """One row with NaN as an empty field (pandas' ``na_rep``)."""
    return ",".join("" if v != v else FLOAT_FORMAT % v for v in values)


def write_table(path: str | Path, columns: dict[str, np.ndarray],
                fast: bool | None = None) -> None:
    """Write ``columns`` (name → 1-D array, all of one length) as CSV to ``path`` (not atomic).

    Parameters
    ----------
    path : str or Path
    columns : dict of str to ndarray
    fast : bool, optional
        Format the numbers by the compiled kernel (numba) or by Python; the same bytes.
        Default: compiled when numba is loaded already, or installed and the table holds at
        least :data:`_COMPILED_MIN_VALUES` numbers.

    Notes
    -----
    The header is written by :mod:`csv` (minimal quoting, as pandas does); every value by
    ``FLOAT_FORMAT % value``, NaN as an empty field, line ends ``os.linesep``.
    """
    names = list(columns)
    arrays = [np.asarray(v) for v in columns.values()]
    if not all(a.ndim == 1 and a.dtype.kind == "f" for a in arrays):
        import pandas as pd  # integers, booleans or text: pandas' own rules

        pd.DataFrame(dict(zip(names, arrays, strict=True))).to_csv(
            path, index=False, float_format=FLOAT_FORMAT)
        return
    sizes = {a.size for a in arrays}
    if len(sizes) > 1:
        raise ValueError(f"columns of different lengths {sorted(sizes)}")
    rows = sizes.pop() if sizes else 0
    table = np.empty((rows, len(arrays)))
    for j, a in enumerate(arrays):
        table[:, j] = a
    if _compiled(fast, table.size):
        _write_compiled(path, names, table)
        return
    line = ",".join([FLOAT_FORMAT] * len(names)) + os.linesep
    with open(path, "w", encoding="utf-8", newline="") as fh:
        _csv.writer(fh, lineterminator=os.linesep).writerow(names)
        for start in range(0, rows, _BLOCK):
            block = table[start:start + _BLOCK]
            gaps = np.isnan(block).any(axis=1)
            values = block.tolist()
            if not gaps.any():
                fh.write("".join([line % tuple(r) for r in values]))
                continue
            fh.write("".join([_row(r) + os.linesep if gap else line % tuple(r)
                              for r, gap in zip(values, gaps.tolist(), strict=True)]))


def _compiled(fast: bool | None, size: int) -> bool:
    installed = "numba" in sys.modules or importlib.util.find_spec("numba") is not None
    if fast:
        if not installed:
            raise OptionError("fast=True needs numba (pip install 'loadid[fast]')")
        return True
    if fast is not None:
        return False
    return "numba" in sys.modules or (size >= _COMPILED_MIN_VALUES and installed)


def _write_compiled(path: str | Path, names: list[str], table: np.ndarray) -> None:
    """:func:`write_table`'s rows by :func:`loadid_cli._numtext.write_rows`."""
    from .. import _numtext

    head = _io.StringIO()
    _csv.writer(head, lineterminator=os.linesep).writerow(names)
    newline = os.linesep.encode("ascii")
    no_counts = np.zeros(0, dtype=np.int64)
    with open(path, "wb") as fh:
        fh.write(head.getvalue().encode("utf-8"))
        for start in range(0, table.shape[0], _BLOCK):
            # pieces of the block on the worker threads (the kernel runs without the GIL),
            # written from the kernel's buffers (no joined copy)
            for part in _numtext.rows_pieces(table[start:start + _BLOCK], False, True,
                                             no_counts, newline, pieces=2 * thread_count(),
                                             map_fn=ordered_map):
                fh.write(part)


def write_csv(recording: Recording, path: str | Path, extras: bool = True) -> None:
    """Write ``recording`` in the canonical format (world-frame twist, wrench on the load).

    The file is written to a temporary name in the same folder and renamed into place.
    """
    cols = recording_columns(recording, extras)
    with atomic_path(path) as tmp:
        write_table(tmp, cols)
