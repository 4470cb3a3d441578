"""ROS bags: rosbag2 folders (MCAP or sqlite3 storage, split or not) and ROS 1 ``.bag`` files.

``ros2 bag record`` writes a folder with a ``metadata.yaml`` and one or more data files: MCAP
(``storage_identifier: mcap``, ``.mcap`` files) or sqlite3 (``.db3`` files). Such a folder is
recognised by its ``metadata.yaml`` and never taken for a folder of CSV exports.

- One MCAP file: read by loadid's own container scanner (:mod:`~loadid_cli.io.mcap_container`).
- Several MCAP files (a split bag): each is scanned, in split order, and the channels are
  joined into one log (:func:`~loadid_cli.io.mcap_container.merge_channels`).
- sqlite3 storage, and ROS 1 ``.bag`` files: read through the ``rosbags`` package (the optional
  extra ``loadid[bags]``), in time order; ROS 2 payloads are CDR and decoded by
  :func:`~loadid_cli.io.decode_cdr.decode_cdr`, ROS 1 messages are deserialised by rosbags.

Every route gives the same :class:`~loadid_cli.io.mcap_container.McapScan`, so the roles,
the alignment and the checks are those of an MCAP file.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataFormatError
from .decode_cdr import decode_cdr
from .decode_json import decode_dicts
from .mcap_container import ChannelData, McapScan, merge_channels, scan_mcap
from .messages import SUPPORTED_TYPES, normalise_type

__all__ = ["BAG_METADATA", "ROS1_MAGIC", "BagFolder", "bag_folder", "scan_bag_folder",
           "scan_ros1_bags"]

#: The first bytes of a ROS 1 bag file (format 2.0).
ROS1_MAGIC = b"#ROSBAG V2.0\n"
_INSTALL = "pip install 'loadid[bags]' (the rosbags package)"

#: The file that makes a folder a rosbag2 bag.
BAG_METADATA = "metadata.yaml"
_DATA_SUFFIXES = {".mcap": "mcap", ".db3": "sqlite3"}
_STORAGE = re.compile(r"^\s*storage_identifier:\s*['\"]?([A-Za-z0-9_]+)", re.MULTILINE)


@dataclass(frozen=True)
class BagFolder:
    """What a rosbag2 folder holds.

    Attributes
    ----------
    path : Path
        The folder.
    storage : str
        ``mcap``, ``sqlite3``, or what ``metadata.yaml`` names (``""`` if it names nothing).
    files : tuple of Path
        The data files present (``.mcap`` or ``.db3``), sorted by name (the split order).
    """

    path: Path
    storage: str
    files: tuple[Path, ...]

    def describe(self) -> str:
        """``rosbag2 sqlite3 bag, 2 files`` for messages."""
        n = len(self.files)
        return f"rosbag2 {self.storage or 'unknown-storage'} bag, {n} data file{'s' * (n != 1)}"


def bag_folder(path: str | Path) -> BagFolder | None:
    """The :class:`BagFolder` of ``path``, or None when it has no ``metadata.yaml``.

    A folder without ``metadata.yaml`` that holds ``.db3`` files is a bag whose metadata was
    lost, and is described too (its storage taken from the files).

    Raises
    ------
    DataFormatError
        ``metadata.yaml`` cannot be read.
    """
    path = Path(path)
    if not path.is_dir():
        return None
    meta = path / BAG_METADATA
    files = tuple(sorted(p for p in path.iterdir()
                         if p.is_file() and p.suffix.lower() in _DATA_SUFFIXES))
    if not meta.is_file():
        if any(p.suffix.lower() == ".db3" for p in files):
            return BagFolder(path=path, storage="sqlite3", files=files)
        return None
    try:
        text = meta.read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise DataFormatError(f"{meta}: cannot be read ({err})") from err
    m = _STORAGE.search(text)
    storage = m.group(1) if m else ""
    if not storage and files:
        storage = _DATA_SUFFIXES[files[0].suffix.lower()]
    return BagFolder(path=path, storage=storage, files=files)


def _split_order(path: Path) -> tuple[str, int]:
    """``run_0.mcap`` < ``run_2.mcap`` < ``run_10.mcap``: the trailing number, numerically."""
    m = re.match(r"^(.*?)(\d+)$", path.stem)
    return (m.group(1), int(m.group(2))) if m else (path.stem, -1)


def scan_bag_folder(bag: BagFolder, decode: Callable[[str, str], bool] | None = None
                    ) -> McapScan:
    """The channels of a rosbag2 folder, whatever its storage and however many files.

    Raises
    ------
    DataFormatError
        No data file; sqlite3 storage without the ``rosbags`` package; a damaged bag.
    """
    src = str(bag.path)
    if not bag.files:
        raise DataFormatError(
            f"{src}: a rosbag2 bag folder (metadata.yaml) with no .mcap or .db3 data file; "
            "copy the whole bag folder"
        )
    if all(p.suffix.lower() == ".mcap" for p in bag.files):
        files = sorted(bag.files, key=_split_order)
        scans = [scan_mcap(p, decode) for p in files]
        return scans[0] if len(scans) == 1 else merge_channels(scans, src)
    return _scan_with_rosbags([bag.path], src, decode, f"a {bag.describe()}")


def scan_ros1_bags(paths: Sequence[Path], decode: Callable[[str, str], bool] | None = None
                   ) -> McapScan:
    """The channels of one or several ROS 1 ``.bag`` files (one log, in time order)."""
    src = ", ".join(str(p) for p in paths)
    return _scan_with_rosbags(list(paths), src, decode, "a ROS 1 bag")


class _Topic:
    """What one topic of a bag gives while its messages are read."""

    def __init__(self, topic: str, schema: str, want: bool) -> None:
        self.topic, self.schema, self.want = topic, schema, want
        self.log: list[int] = []
        self.payloads: list[Any] = []


def _open_reader(paths: list[Path], src: str, what: str) -> Any:
    try:
        from rosbags.highlevel import AnyReader
    except ImportError as err:
        raise DataFormatError(f"{src}: reading {what} needs {_INSTALL}") from err
    return AnyReader(paths)


def _scan_with_rosbags(paths: list[Path], src: str, decode: Callable[[str, str], bool] | None,
                       what: str) -> McapScan:
    decode = decode or (lambda topic, schema: schema in SUPPORTED_TYPES)
    reader = _open_reader(paths, src, what)
    topics: dict[str, _Topic] = {}
    warnings: list[str] = []
    # rosbags raises its own errors, sqlite's, struct's or the deserialiser's on a damaged
    # bag: whatever it raises while reading is the bag's damage, said in one line
    try:
        with reader:
            ros2 = bool(getattr(reader, "is2", True))
            for conn, log, raw in reader.messages():
                t = topics.get(conn.topic)
                if t is None:
                    schema = normalise_type(conn.msgtype)
                    t = topics[conn.topic] = _Topic(conn.topic, schema,
                                                    decode(conn.topic, schema))
                elif normalise_type(conn.msgtype) != t.schema:
                    continue
                t.log.append(int(log))
                if t.want:
                    t.payloads.append(bytes(raw) if ros2 else
                                      _as_dict(reader.deserialize(raw, conn.msgtype)))
    except DataFormatError:
        raise
    except Exception as err:
        raise DataFormatError(f"{src}: {what} that cannot be read "
                              f"({type(err).__name__}: {' '.join(str(err).split())})") from err
    channels = {name: _channel(src, i, t, ros2) for i, (name, t) in enumerate(topics.items())}
    return McapScan(path=src, channels=channels, messages=sum(len(t.log) for t in
                                                              topics.values()),
                    warnings=warnings)


def _channel(src: str, cid: int, t: _Topic, ros2: bool) -> ChannelData:
    ch = ChannelData(id=cid, topic=t.topic, schema=t.schema, encoding="cdr", count=len(t.log),
                     log_time=np.asarray(t.log, dtype=np.int64))
    if not t.want or not t.payloads:
        return ch
    try:
        if ros2:
            lengths = np.array([len(p) for p in t.payloads], dtype=np.int64)
            offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
            u8 = np.frombuffer(b"".join(t.payloads), dtype=np.uint8)
            fields = decode_cdr(t.schema, u8, offsets, lengths)
        else:
            fields = decode_dicts(t.schema, t.payloads)
    except DataFormatError as err:
        raise DataFormatError(f"{src}: topic {t.topic}: messages cannot be decoded as "
                              f"{t.schema} ({err})") from err
    if "message" in fields:  # TFMessage: the log time of each transform's message
        fields["log_time"] = ch.log_time[fields.pop("message")]
    ch.fields = fields
    return ch


def _as_dict(msg: Any) -> Any:
    """A rosbags message object as nested dicts (the shape that ``decode_dicts`` reads)."""
    if hasattr(msg, "__dataclass_fields__"):
        return {k: _as_dict(getattr(msg, k)) for k in msg.__dataclass_fields__
                if k != "__msgtype__"}
    if isinstance(msg, list | tuple):
        return [_as_dict(v) for v in msg]
    return msg
