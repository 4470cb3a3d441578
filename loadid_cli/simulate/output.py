"""Writing a simulated run: the log (CSV or MCAP) and its truth file."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..io import write_csv
from .engine import SimulationResult
from .scenario import ScenarioError

__all__ = ["write_log", "write_truth", "LOG_SUFFIXES"]

LOG_SUFFIXES = (".csv", ".mcap")


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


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
    ScenarioError
        An unknown suffix, or rates asked for a CSV file.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in LOG_SUFFIXES:
        raise ScenarioError(f"{path}: unknown output format {suffix or '(none)'!r}; expected "
                            f"{' or '.join(LOG_SUFFIXES)}")
    if suffix == ".csv":
        if rates:
            raise ScenarioError(f"{path}: per-stream rates need an .mcap output; a CSV log "
                                "has one time base (set output.rate instead)")
        write_csv(result.recording, path)
        return
    from ..io.mcap_write import write_mcap

    try:
        write_mcap(result.recording, path, rates=rates)
    except ValueError as err:
        raise ScenarioError(f"{path}: {err}") from err


def write_truth(result: SimulationResult, path: str | Path) -> None:
    """Write the truth JSON (keys of ``loadid estimate --json`` and the scenario), atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(_jsonable(result.truth), indent=2) + "\n"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        # mkstemp creates the file 0600; give it the permissions of a normally created file
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
