"""loadid: identify rigid-payload inertial parameters and F/T sensor offsets from robot logs."""

from __future__ import annotations

from ._version import __version__
from .errors import (
    DataFormatError,
    EstimationError,
    LoadidError,
    MappingError,
    NotExcitingError,
    SyncError,
)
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
