"""Readers of robot logs into a :class:`~loadid_cli.types.Recording`.

:func:`load` picks the reader from the file's content (:mod:`~loadid_cli.io.formats`): MCAP by
its magic bytes, a rosbag2 folder by its ``metadata.yaml``, a folder of per-topic CSV files, a
PlotJuggler CSV by its column names, else the canonical CSV.

Layout (imports run down this list, never up): ``messages``, ``mapping``, ``common``,
``align`` → ``decode_cdr``, ``decode_json`` → ``mcap_container`` → ``assemble`` → the
readers ``csv``, ``mcap``, ``ros_csv``, ``rosbag`` → ``formats`` (:func:`load`) →
``inspect``.

The public names are imported on first use (PEP 562), so that importing one module of this
package (``io.mapping`` for the CLI's options, ``io.csv_write`` for ``loadid simulate``) does not
import every reader and pandas.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .csv import read_csv
    from .csv_write import write_csv
    from .formats import detect_format, load
    from .mapping import Mapping, load_mapping
    from .mcap_container import MAGIC as MCAP_MAGIC

__all__ = ["load", "detect_format", "read_csv", "write_csv", "Mapping", "load_mapping",
           "MCAP_MAGIC"]


def __getattr__(name: str) -> Any:
    # static imports (tests/io/test_layout.py reads them): one reader module per name
    if name in ("load", "detect_format"):
        from . import formats as module
    elif name == "read_csv":
        from . import csv as module
    elif name == "write_csv":
        from . import csv_write as module
    elif name in ("Mapping", "load_mapping"):
        from . import mapping as module
    elif name == "MCAP_MAGIC":
        from .mcap_container import MAGIC

        globals()[name] = MAGIC
        return MAGIC
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(module, name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
