"""Writing a simulated run: the log (CSV or MCAP) and its truth file."""

from __future__ import annotations

import json
from pathlib import Path

from .._atomic import write_text_atomic
from .._json import to_jsonable
from ..errors import OutputError
from ..io import write_csv
from .engine import SimulationResult, SimulationTruth
from .scenario import ScenarioError

__all__ = ["write_log", "write_truth", "check_log_path", "LOG_SUFFIXES"]

LOG_SUFFIXES = (".csv", ".mcap")


def check_log_path(path: str | Path) -> None:
    """Refuse a log path whose suffix is not a format that :func:`write_log` writes.

    Raises
    ------
    OutputError
        Naming the path, its suffix and the formats expected.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in LOG_SUFFIXES:
        raise OutputError(f"{path}: unknown output format {suffix or '(none)'!r}; expected "
                          f"{' or '.join(LOG_SUFFIXES)}")


def write_log(
    result: SimulationResult, path: str | Path, rates: dict[str, float] | None = None
) -> None:
    """Write the run's log, atomically; the format follows the suffix.

    Parameters
    ----------
    result : SimulationResult
    path : str or Path
        ``*.csv``: the canonical CSV format, one time base, extras as extra columns.
        ``*.mcap``: ROS 2 messages on ``/<arm>/wrench``, ``/<arm>/pose``, ``/<arm>/twist``
        (and ``/<arm>/accel``), extras on ``/extras/<name>``.
    rates : dict of str to float, optional
        MCAP only: publication rate per role (``wrench``, ``pose``, ``twist``, ``accel``) or
        per ``<arm>.<role>``, at most the log rate; streams at different rates, as real
        robots record them.

    Raises
    ------
    OutputError
        An unknown suffix (:func:`check_log_path`).
    ScenarioError
        Rates asked for a CSV file.
    """
    path = Path(path)
    check_log_path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        if rates:
            raise ScenarioError(f"{path}: per-stream rates need an .mcap output; a CSV log "
                                "has one time base (set output.rate instead)")
        write_csv(result.recording, path)
    else:
        from ..io.mcap_write import write_mcap

        try:
            write_mcap(result.recording, path, rates=rates)
        except ValueError as err:
            raise ScenarioError(f"{path}: {err}") from err


def write_truth(result: SimulationResult | SimulationTruth, path: str | Path) -> None:
    """Write the truth JSON (:meth:`SimulationTruth.to_dict`: the keys of ``loadid estimate
    --json``, the contacts and the scenario), atomically."""
    truth = result.truth if isinstance(result, SimulationResult) else result
    write_text_atomic(path, json.dumps(to_jsonable(truth.to_dict()), indent=2) + "\n")
