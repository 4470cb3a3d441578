"""Reader of the canonical CSV log format.

One row per sample, a time column ``t`` in seconds, and per sensor the columns
``<name>.fx fy fz tx ty tz px py pz qw qx qy qz vx vy vz wx wy wz`` and optionally
``ax ay az dwx dwy dwz``. Other columns are kept as extras.
"""

from __future__ import annotations

import csv as _csv
import warnings as _warnings
from pathlib import Path

import numpy as np
import pandas as pd

from .._parallel import background, ordered_map
from ..errors import DataFormatError, MappingError
from ..types import STANDARD_GRAVITY, Recording, SensorStream
from .assemble import check_mapping_names
from .common import (
    MAX_ABS_VALUE,
    check_magnitude,
    check_span,
    check_time,
    describe_rows,
    import_rotations,
    one_line,
    quaternion_rotation,
    sensor_stream,
)
from .csv_write import write_csv  # the writer needs no pandas (loadid simulate)
from .mapping import Mapping
from .messages import printable

__all__ = ["REQUIRED_FIELDS", "OPTIONAL_FIELDS", "read_csv", "find_sensors", "write_csv"]

REQUIRED_FIELDS = (
    "fx", "fy", "fz", "tx", "ty", "tz", "px", "py", "pz", "qw", "qx", "qy", "qz",
    "vx", "vy", "vz", "wx", "wy", "wz",
)
OPTIONAL_FIELDS = ("ax", "ay", "az", "dwx", "dwy", "dwz")
_KNOWN = set(REQUIRED_FIELDS) | set(OPTIONAL_FIELDS)
_HEADER_LINES = 2  # a data row's 0-based index + 2 is its line number in the file


#: Column prefixes of the simulator's extra columns, never sensors: ``contact.fx … contact.tz``
#: is the external wrench on the load, not a sensor (``loadid simulate --contact``).
EXTRA_PREFIXES = ("obj", "est", "internal", "contact")


def find_sensors(columns: list[str]) -> list[str]:
    """Sensor prefixes in order of first appearance (``arm1`` from ``arm1.fx``)."""
    seen: list[str] = []
    for c in columns:
        if "." in c:
            prefix, fieldname = c.rsplit(".", 1)
            if fieldname in _KNOWN and prefix not in seen and prefix not in EXTRA_PREFIXES:
                seen.append(prefix)
    return seen


def _header(path: Path, src: str) -> list[str]:
    """The stripped column names of the header line, rejecting duplicates."""
    with open(path, encoding="utf-8", errors="replace", newline="") as fh:
        try:
            header = next(_csv.reader(fh), [])
        except _csv.Error as err:
            raise DataFormatError(f"{src}: not a readable CSV header ({one_line(err)})") from err
    names = [printable(c.strip()) for c in header]
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise DataFormatError(
            f"{src}: duplicate column name(s) {', '.join(dup[:5])}; each column must appear "
            "once"
        )
    return names


def _parse(path: Path, quotes: bool, names: list[str]) -> pd.DataFrame:
    """The file parsed by pandas' C reader, fast when every column is numeric.

    The first read uses pandas' defaults but for the search for missing-value markers
    (``na_filter=False``, 5–8 % of the read): its chunked tokenizer yields one consolidated
    float64 block (columns are then views, not copies), and its number parser skips spaces
    around a number by itself. When the start of the file holds no quote character
    (``quotes`` False), that read also tokenizes without quoting (``csv.QUOTE_NONE``: a few
    per cent of the tokenizer's time); a quote further down then makes a column text (a
    quoted field), a row too long (a quoted separator) or a column name other than the
    header's as the ``csv`` module reads it (``names``: a quote in a long header), and each
    leads to the careful read below. When a column is not numeric (a text column, a quoted
    number, a number after a space and a quote, a bad value, or an empty field or a ``NaN``
    marker, which this read keeps as text), the file is read again with
    ``skipinitialspace``, the quoting of a CSV and the markers in one piece, so that every
    value and message is that of the careful read.
    """
    fast: dict = {"na_filter": False}
    if not quotes:
        fast["quoting"] = _csv.QUOTE_NONE
    df = None
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore", pd.errors.DtypeWarning)
        try:
            df = pd.read_csv(path, **fast)
        except pd.errors.ParserError:
            if quotes:
                raise
            # a quoted separator or line break further down: the careful read below
    if (df is not None and all(pd.api.types.is_numeric_dtype(d) for d in df.dtypes)
            and (quotes or [printable(str(c).strip()) for c in df.columns] == names)):
        return df
    return pd.read_csv(path, skipinitialspace=True, low_memory=False)


def _read_frame(path: Path) -> pd.DataFrame:
    """The parsed file, with scipy imported beside the parse (:func:`.common.import_rotations`
    says why): pandas' C reader parses without the GIL."""
    src = str(path)
    # started first: the checks and the parse below never wait for it, and what follows
    # the read (quaternion_rotation) finds scipy loaded
    scipy_loaded = background(import_rotations)
    try:
        if path.stat().st_size == 0:
            raise DataFormatError(f"{src}: empty file; expected a CSV log with a header row")
        with open(path, "rb") as fh:
            head = fh.read(4096)
        if b"\x00" in head:
            raise DataFormatError(f"{src}: binary data; expected a CSV text file")
        names = _header(path, src)
        df = _parse(path, quotes=b'"' in head, names=names)
    except FileNotFoundError as err:
        raise DataFormatError(f"{src}: no such file") from err
    except pd.errors.EmptyDataError as err:
        raise DataFormatError(f"{src}: empty file; expected a CSV log with a header row") from err
    except (pd.errors.ParserError, UnicodeDecodeError, _csv.Error, OverflowError) as err:
        raise DataFormatError(f"{src}: not a readable CSV file ({one_line(err)})") from err
    scipy_loaded.result()
    if df.shape[1] < 2:
        raise DataFormatError(
            f"{src}: found {df.shape[1]} column; expected a comma-separated header with t and "
            "sensor columns such as arm1.fx"
        )
    df.columns = [printable(str(c).strip()) for c in df.columns]
    return df


def _numeric(df: pd.DataFrame, column: str, src: str) -> np.ndarray:
    s = df[column]
    if not pd.api.types.is_numeric_dtype(s):
        num = pd.to_numeric(s, errors="coerce")
        bad = np.flatnonzero(num.isna().to_numpy() & s.notna().to_numpy())
        if bad.size:
            raise DataFormatError(
                f"{src}: column {column} has non-numeric value {s.iloc[bad[0]]!r} at "
                f"{describe_rows(bad + _HEADER_LINES)}; expected numbers"
            )
        s = num
    return s.to_numpy(dtype=float)


def _check_column_names(mapping: Mapping) -> None:
    """``[columns]`` keys must be loadid's names: ``t``, ``<sensor>.<field>`` or an extra."""
    for key in mapping.columns:
        if "." in key and key.rsplit(".", 1)[1] not in _KNOWN:
            raise MappingError(
                f"{mapping.source}: [columns] {key!r} is not a loadid column; expected t or "
                f"<sensor>.<field> with field one of {', '.join(REQUIRED_FIELDS + OPTIONAL_FIELDS)}"
            )


def _renamed(df: pd.DataFrame, mapping: Mapping, src: str) -> pd.DataFrame:
    """The frame with the ``[columns]`` renames applied, and checked."""
    if not mapping.columns:
        return df
    _check_column_names(mapping)
    missing = [v for v in mapping.columns.values() if v not in df.columns]
    if missing:
        raise MappingError(
            f"{src}: column(s) {missing} named in mapping {mapping.source} are not in the "
            f"file; columns present: {', '.join(df.columns[:30])}"
        )
    df = df.rename(columns={v: k for k, v in mapping.columns.items()})
    cols = list(df.columns)
    dup = sorted({c for c in cols if cols.count(c) > 1})
    if dup:
        raise MappingError(
            f"{mapping.source}: [columns] gives the name(s) {', '.join(dup[:5])} to a column "
            f"while {src} already has a column of that name"
        )
    return df


def _sensors(df: pd.DataFrame, src: str) -> list[str]:
    """The sensors of the columns, each with all of its required and grouped columns."""
    if "t" not in df.columns:
        raise DataFormatError(
            f"{src}: missing time column 't'; columns present: {', '.join(df.columns[:30])}"
        )
    sensors = find_sensors(list(df.columns))
    if not sensors:
        raise DataFormatError(
            f"{src}: no sensor columns found; expected columns such as arm1.fx ... arm1.wz"
        )
    for s in sensors:
        missing = [f"{s}.{f}" for f in REQUIRED_FIELDS if f"{s}.{f}" not in df.columns]
        for group in (("ax", "ay", "az"), ("dwx", "dwy", "dwz")):
            have = [f"{s}.{f}" in df.columns for f in group]
            if any(have) and not all(have):
                missing += [f"{s}.{f}" for f, h in zip(group, have, strict=True) if not h]
        if missing:
            raise DataFormatError(f"{src}: sensor {s} is missing column(s) {', '.join(missing)}")
    return sensors


def _finite_rows(data: dict[str, np.ndarray], used: list[str], src: str, drop_nan: bool,
                 warnings: list[str]) -> np.ndarray | None:
    """The rows to keep (None: all), rejecting NaN/inf unless ``drop_nan``, and huge values.

    A column whose sum of squares is finite, and at most
    :data:`~loadid_cli.io.common.MAX_ABS_VALUE` squared (then so is every value's square), is
    sound: one pass (a dot product), no copy. Only the other columns (NaN and inf propagate
    into the sum, a huge value makes it large) are examined row by row, in column order, so
    the messages are those of a full check.
    """
    suspect = []
    for c in used:
        v = data[c]
        if v.size == 0:
            continue
        with np.errstate(over="ignore", invalid="ignore"):  # a huge value: inf, suspect
            squares = float(np.dot(v, v))
        if not np.isfinite(squares) or (c != "t" and squares > MAX_ABS_VALUE**2):
            suspect.append(c)
    for c in suspect:
        if c != "t":
            check_magnitude(data[c], src, f"column {c}", "row", _HEADER_LINES)
    bad = np.zeros(data[used[0]].shape[0], dtype=bool)
    bad_cols = []
    for c in suspect:
        nonfinite = ~np.isfinite(data[c])
        if np.any(nonfinite):
            bad |= nonfinite
            bad_cols.append(c)
    bad_rows = np.flatnonzero(bad)
    if not bad_rows.size:
        return None
    if not drop_nan:
        raise DataFormatError(
            f"{src}: NaN or inf in column(s) {', '.join(bad_cols[:6])} at "
            f"{describe_rows(bad_rows + _HEADER_LINES)}; fix the log or pass --drop-nan"
        )
    keep = ~bad
    if not np.any(keep):
        raise DataFormatError(f"{src}: every row has NaN or inf")
    warnings.append(f"{src}: dropped {bad_rows.size} row(s) with NaN or inf")
    return keep


def _table(df: pd.DataFrame) -> tuple[np.ndarray, dict[str, int]] | None:
    """The frame as one (rows, columns) float64 array and the columns' positions, or None.

    pandas' parallel reader of a large file yields one consolidated block: the array is then
    a view of it, and a sensor's vectors are views of adjacent columns instead of copies.
    """
    if not all(d == np.float64 for d in df.dtypes):
        return None
    return df.to_numpy(), {c: i for i, c in enumerate(df.columns)}


def _sensor_stream(s: str, data: dict[str, np.ndarray], mapping: Mapping, src: str,
                   table: tuple[np.ndarray, dict[str, int]] | None = None) -> SensorStream:
    def vec(names: tuple[str, ...]) -> np.ndarray:
        if table is not None:
            values, pos = table
            cols = [pos[f"{s}.{n}"] for n in names]
            if cols == list(range(cols[0], cols[0] + len(cols))):
                return values[:, cols[0] : cols[0] + len(cols)]
        return np.column_stack([data[f"{s}.{n}"] for n in names])

    rot = quaternion_rotation(vec(("qx", "qy", "qz", "qw")), src, f"columns {s}.qw..{s}.qz",
                              row_offset=_HEADER_LINES)
    return sensor_stream(SensorStream(
        s, force=vec(("fx", "fy", "fz")), torque=vec(("tx", "ty", "tz")),
        position=vec(("px", "py", "pz")), rotation=rot,
        linear_velocity=vec(("vx", "vy", "vz")), angular_velocity=vec(("wx", "wy", "wz")),
        linear_acceleration=vec(("ax", "ay", "az")) if f"{s}.ax" in data else None,
        angular_acceleration=vec(("dwx", "dwy", "dwz")) if f"{s}.dwx" in data else None,
    ), mapping.conventions(s))


def _extras(df: pd.DataFrame, used: dict[str, np.ndarray], keep: np.ndarray | None
            ) -> dict[str, np.ndarray]:
    extras = {}
    for c in df.columns:
        if c not in used and pd.api.types.is_numeric_dtype(df[c]):
            v = df[c].to_numpy(dtype=float)
            extras[c] = v if keep is None else v[keep]
    return extras


def read_csv(
    path: str | Path,
    mapping: Mapping | None = None,
    reference: str | None = None,
    gravity: np.ndarray | None = None,
    drop_nan: bool = False,
) -> Recording:
    """Read a canonical CSV log (see the README for the format).

    Parameters
    ----------
    path : str or Path
    mapping : Mapping, optional
        Column renames and conventions.
    reference : str, optional
        Reference sensor; default the mapping's, else the first sensor in column order.
    gravity : ndarray, optional
        World gravity; default the mapping's, else (0, 0, -9.81).
    drop_nan : bool
        Skip rows with NaN or inf in a used column instead of failing.

    Raises
    ------
    DataFormatError
        With the file, the column and the rows at fault: a missing or duplicate column, a
        non-numeric value, NaN or inf, a magnitude beyond
        :data:`~loadid_cli.io.common.MAX_ABS_VALUE`, bad time stamps or a time span too
        sparse to differentiate, a bad quaternion.
    MappingError
        The mapping names a column or a sensor that the file does not have.
    """
    path = Path(path)
    src = str(path)
    mapping = mapping or Mapping()
    df = _renamed(_read_frame(path), mapping, src)
    sensors = _sensors(df, src)
    check_mapping_names(mapping, sensors, src)
    ref = reference or mapping.reference or sensors[0]
    if ref not in sensors:
        raise DataFormatError(f"{src}: reference sensor {ref!r} not found; sensors: {sensors}")
    used = ["t"] + [c for c in df.columns if "." in c and c.rsplit(".", 1)[0] in sensors
                    and c.rsplit(".", 1)[1] in _KNOWN]
    data = {c: _numeric(df, c, src) for c in used}
    warnings: list[str] = []
    keep = _finite_rows(data, used, src, drop_nan, warnings)
    if keep is not None:
        data = {c: v[keep] for c, v in data.items()}
    t = data["t"] * mapping.time_scale
    check_time(t, src, "column t", row_offset=_HEADER_LINES)
    accelerations = all(f"{s}.ax" in data and f"{s}.dwx" in data for s in sensors)
    span = check_span(t, accelerations, src, "column t", row_offset=_HEADER_LINES)
    if span:
        warnings.append(span)
    table = _table(df) if keep is None else None
    # a sensor per worker thread (the quaternions' checks and rotations release the GIL)
    streams = tuple(ordered_map(lambda s: _sensor_stream(s, data, mapping, src, table),
                                sensors))
    g = gravity if gravity is not None else mapping.gravity
    return Recording(
        t=t,
        sensors=streams,
        reference=ref,
        gravity=STANDARD_GRAVITY.copy() if g is None else np.asarray(g, dtype=float),
        source=src,
        extras=_extras(df, data, keep),
        warnings=tuple(warnings),
        streams=tuple(
            {"name": s, "type": "csv columns", "count": int(t.size)} for s in sensors
        ),
    )
