"""Which reader a path needs, from its content, and :func:`load`, which calls that reader.

An MCAP file and a ROS 1 bag are known by their magic bytes; a folder with a
``metadata.yaml`` is a rosbag2 bag (MCAP or sqlite3, split or not); another folder holds
``ros2 topic echo --csv`` files; a CSV file is PlotJuggler's export when its column names are
topic paths, else the canonical format.

The CSV readers (:mod:`~loadid_cli.io.csv`, :mod:`~loadid_cli.io.ros_csv`) are imported
where a CSV is read, not with this module: they import pandas, about 0.5 s that an MCAP or
bag log never needs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DataFormatError
from ..types import Recording
from .mapping import Mapping, load_mapping
from .mcap_container import MAGIC
from .rosbag import ROS1_MAGIC, BagFolder, bag_folder, scan_bag_folder, scan_ros1_bags

__all__ = ["FORMATS", "detect_format", "csv_file", "bag_data_file", "load"]

#: What :func:`detect_format` returns.
FORMATS = ("mcap", "rosbag2", "ros1 bag", "echo folder", "plotjuggler csv", "csv")


def detect_format(path: str | Path) -> str:
    """One of :data:`FORMATS` for an existing path.

    Raises
    ------
    DataFormatError
        No such file, or an ``.mcap`` file without the MCAP magic bytes.
    """
    path = Path(path)
    fmt, head = _container_format(path)
    if fmt is not None:
        return fmt
    from .ros_csv import is_plotjuggler, read_header

    if b"\x00" not in head and is_plotjuggler(read_header(path)):
        return "plotjuggler csv"
    return "csv"


def csv_file(path: str | Path) -> bool:
    """Whether :func:`detect_format` takes ``path`` for a CSV file (canonical or PlotJuggler),
    decided without importing pandas; False for a path that it rejects.

    For work that should start before a CSV reader's import (``loadid estimate`` writes memory
    for the parse beside it: :func:`loadid_cli.cli._common.warm_for_read`).
    """
    try:
        return _container_format(Path(path))[0] is None
    except DataFormatError:
        return False


def _container_format(path: Path) -> tuple[str | None, bytes]:
    """The format of a folder or of a file with magic bytes, else None (a CSV file), and the
    first bytes of a file.

    Raises
    ------
    DataFormatError
        As :func:`detect_format`.
    """
    if not path.exists():
        raise DataFormatError(f"{path}: no such file")
    if path.is_dir():
        return ("rosbag2" if bag_folder(path) is not None else "echo folder"), b""
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(ROS1_MAGIC))
    except OSError as err:
        raise DataFormatError(f"{path}: cannot be read ({err})") from err
    if head.startswith(MAGIC):
        return "mcap", head
    if head == ROS1_MAGIC:
        return "ros1 bag", head
    if path.suffix.lower() == ".mcap":
        raise DataFormatError(
            f"{path}: not an MCAP file (its first bytes are not the MCAP magic "
            f"{MAGIC!r}); expected a file from `ros2 bag record -s mcap`"
        )
    if path.suffix.lower() == ".bag":
        raise DataFormatError(f"{path}: not a ROS 1 bag (its first bytes are not "
                              f"{ROS1_MAGIC!r}); expected a file from `rosbag record`")
    return None, head


def bag_data_file(bag: BagFolder) -> Path:
    """The one MCAP file of a rosbag2 folder, for a tool that copies its records.

    Raises
    ------
    DataFormatError
        No data file, sqlite3 storage, or several files (a split bag), each with what to do.
    """
    src = str(bag.path)
    if not bag.files:
        raise DataFormatError(
            f"{src}: a rosbag2 bag folder (metadata.yaml) with no .mcap or .db3 data file; "
            "copy the whole bag folder"
        )
    if bag.storage != "mcap" or any(p.suffix.lower() != ".mcap" for p in bag.files):
        raise DataFormatError(
            f"{src}: a {bag.describe()}; this needs a rosbag2 bag in MCAP storage: convert "
            "it with `ros2 bag convert` (storage_id: mcap) or record with `-s mcap`"
        )
    if len(bag.files) > 1:
        raise DataFormatError(
            f"{src}: a split {bag.describe()} ({', '.join(p.name for p in bag.files[:5])}); "
            "give one of its files, or merge them with `ros2 bag convert`"
        )
    return bag.files[0]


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
        A ``.csv`` log, an MCAP file, a rosbag2 folder (MCAP or sqlite3, split or not), a ROS 1
        ``.bag`` file, or a folder of per-topic CSV exports.
    mapping : Mapping or path, optional
        A parsed mapping, or the path of a TOML mapping file.
    reference, gravity, drop_nan
        As in :func:`loadid_cli.io.csv.read_csv`.

    Raises
    ------
    DataFormatError
        The path cannot be read by any reader (the message says why).
    """
    path = Path(path)
    if not isinstance(mapping, Mapping):
        mapping = load_mapping(mapping)
    kind = detect_format(path)
    options = {"reference": reference, "gravity": gravity, "drop_nan": drop_nan}
    if kind in ("mcap", "rosbag2", "ros1 bag"):
        # the message readers load with the first log that needs them (with scipy: a CSV
        # log's reader loads scipy beside its parse, io.csv)
        from .mcap import read_mcap, recording_from_scan, wanted_channel

        if kind == "mcap":
            return read_mcap(path, mapping, **options)
        if kind == "rosbag2":
            scan = scan_bag_folder(bag_folder(path), wanted_channel(mapping))
            return recording_from_scan(str(path), scan, mapping, **options)
        return recording_from_scan(str(path), scan_ros1_bags([path], wanted_channel(mapping)),
                                   mapping, **options)
    from .csv import read_csv
    from .ros_csv import read_folder, read_plotjuggler

    if kind == "echo folder":
        mcaps = sorted(path.glob("*.mcap"))
        if len(mcaps) == 1:  # a bag folder whose metadata.yaml was not copied
            from .mcap import read_mcap

            return read_mcap(mcaps[0], mapping, **options)
        return read_folder(path, mapping, **options)
    if kind == "plotjuggler csv":
        return read_plotjuggler(path, mapping, **options)
    return read_csv(path, mapping, **options)
