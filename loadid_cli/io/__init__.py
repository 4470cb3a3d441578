"""Readers of robot logs into a :class:`~loadid_cli.types.Recording`.

:func:`load` picks the reader from the file's content: MCAP by its magic bytes, a folder of
per-topic CSV files (or a rosbag2 folder), a PlotJuggler CSV by its column names, else the
canonical CSV.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DataFormatError
from ..types import Recording
from .csv import read_csv, write_csv
from .mapping import Mapping, load_mapping

__all__ = ["load", "read_csv", "write_csv", "Mapping", "load_mapping", "MCAP_MAGIC"]

MCAP_MAGIC = b"\x89MCAP0\r\n"


def load(
    path: str | Path,
    mapping: Mapping | str | Path | None = None,
    reference: str | None = None,
    gravity: np.ndarray | None = None,
    drop_nan: bool = False,
) -> Recording:
    """Read any supported log.

    Parameters
    ----------
    path : str or Path
        A ``.csv`` log, an MCAP file, or a folder of per-topic CSV exports.
    mapping : Mapping or path, optional
        A parsed mapping, or the path of a TOML mapping file.
    reference, gravity, drop_nan
        As in :func:`loadid_cli.io.csv.read_csv`.
    """
    path = Path(path)
    if not isinstance(mapping, Mapping):
        mapping = load_mapping(mapping)
    if not path.exists():
        raise DataFormatError(f"{path}: no such file")
    if path.is_dir():
        try:
            from .ros_csv import read_folder
        except ImportError as err:  # pragma: no cover - depends on the installed version
            raise DataFormatError(f"{path}: is a folder; expected a log file") from err
        return read_folder(path, mapping, reference=reference, gravity=gravity,
                           drop_nan=drop_nan)
    with open(path, "rb") as fh:
        head = fh.read(len(MCAP_MAGIC))
    if head == MCAP_MAGIC:
        from .mcap import read_mcap

        return read_mcap(path, mapping, reference=reference, gravity=gravity,
                         drop_nan=drop_nan)
    if path.suffix.lower() == ".mcap":
        raise DataFormatError(
            f"{path}: not an MCAP file (its first bytes are not the MCAP magic "
            f"{MCAP_MAGIC!r}); expected a file from `ros2 bag record -s mcap`"
        )
    from .ros_csv import is_plotjuggler, read_header, read_plotjuggler

    if b"\x00" not in head and is_plotjuggler(read_header(path)):
        return read_plotjuggler(path, mapping, reference=reference, gravity=gravity,
                                drop_nan=drop_nan)
    return read_csv(path, mapping, reference=reference, gravity=gravity, drop_nan=drop_nan)
