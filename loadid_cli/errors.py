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
    "ValidationFailed",
    "OutputError",
    "ConfigError",
    "OptionError",
    "PriorError",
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


class ValidationFailed(LoadidError):
    """A held-out check failed a gate such as ``loadid validate --require-ratio`` (exit 3)."""

    exit_code = 3


class OutputError(LoadidError):
    """An output cannot be written: it would replace an input, it is read-only, or the write
    failed (missing permission, a parent that is a file, a full disk)."""


class ConfigError(LoadidError):
    """A setting is invalid: an unknown preset, reference sensor or option value, or a
    scenario file that does not describe a run."""


class OptionError(ConfigError, ValueError):
    """An estimator's or a parser's setting is out of range (a threshold, a forgetting factor,
    a reset rule, a sequence). Also a ``ValueError``, so that option parsers that catch
    ``ValueError`` keep working."""


class PriorError(DataFormatError):
    """A ``--prior`` cannot be used: an unreadable or malformed URDF or TOML file, a URDF
    without ``<inertial>``, a box side that is not positive, or a body that cannot exist."""
