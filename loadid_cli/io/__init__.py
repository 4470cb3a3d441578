"""Readers of robot logs into a :class:`~loadid_cli.types.Recording`.

:func:`load` picks the reader from the file's content (:mod:`~loadid_cli.io.formats`): MCAP by
its magic bytes, a rosbag2 folder by its ``metadata.yaml``, a folder of per-topic CSV files, a
PlotJuggler CSV by its column names, else the canonical CSV.

Layout (imports run down this list, never up): ``messages``, ``mapping``, ``common``,
``align`` → ``decode_cdr``, ``decode_json`` → ``mcap_container`` → ``assemble`` → the
readers ``csv``, ``mcap``, ``ros_csv``, ``rosbag`` → ``formats`` (:func:`load`) →
``inspect``.
"""

from __future__ import annotations

from .csv import read_csv, write_csv
from .formats import detect_format, load
from .mapping import Mapping, load_mapping
from .mcap_container import MAGIC as MCAP_MAGIC

__all__ = ["load", "detect_format", "read_csv", "write_csv", "Mapping", "load_mapping",
           "MCAP_MAGIC"]
