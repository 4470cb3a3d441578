"""loadid: identify rigid-payload inertial parameters and F/T sensor offsets from robot logs."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ._version import __version__
from .errors import (
    DataFormatError,
    EstimationError,
    LoadidError,
    MappingError,
    NotExcitingError,
    SyncError,
)

if TYPE_CHECKING:
    from .types import PARAMETER_NAMES, Recording, SensorStream

__all__ = [
    "__version__",
    "LoadidError",
    "DataFormatError",
    "MappingError",
    "SyncError",
    "EstimationError",
    "NotExcitingError",
    "PARAMETER_NAMES",
    "Recording",
    "SensorStream",
]

_TYPES = frozenset({"PARAMETER_NAMES", "Recording", "SensorStream"})


def __getattr__(name: str) -> Any:
    # the data types import numpy; importing them on first use lets the ``loadid`` program
    # choose its BLAS threads before numpy loads (loadid_cli.cli.run)
    if name in _TYPES:
        from . import types

        return getattr(types, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
