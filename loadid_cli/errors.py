"""The error hierarchy of loadid.

Every error that a user can cause derives from :class:`LoadidError`; the CLI turns it into one
line on stderr and exit code 2. Anything else escaping the library is an internal failure
(exit code 1).
"""

from __future__ import annotations

__all__ = [
    "LoadidError",
    "DataFormatError",
    "MappingError",
    "SyncError",
    "EstimationError",
    "NotExcitingError",
]


class LoadidError(Exception):
    """Root of every error raised by loadid for a user's mistake or unusable input."""

    exit_code = 2


class DataFormatError(LoadidError):
    """An input log cannot be read: missing column or topic, bad value, not the expected format."""


class MappingError(DataFormatError):
    """A ``--map`` TOML file is malformed or names something that does not exist."""


class SyncError(DataFormatError):
    """Streams cannot be put on one time base (no overlap, non-increasing stamps, gaps)."""


class EstimationError(LoadidError):
    """The data cannot support the requested estimate (too few samples, empty segment)."""


class NotExcitingError(LoadidError):
    """A log failed an excitation gate such as ``--require-O`` (exit code 3)."""

    exit_code = 3
