"""Changes across the logs of one robot: a jump between consecutive logs, or a slow drift.

For every robot, the logs are put in time order and every tracked quantity (mass, centre of
mass, inertia about the centre of mass, every offset) is followed with its standard error.

- A **change** at log k: ``|x_k − x_{k−1}| > Z · sqrt(σ_k² + σ_{k−1}²)`` — a tool or payload
  swap, a lost finger, a re-zeroed sensor.
- A **drift** at log k: the quantity has left its baseline — the inverse-variance weighted mean
  ``b`` of the first :data:`BASELINE_LOGS` logs since the start or since its last change —
  ``|x_j − b| > Z · sqrt(σ_j² + σ_b²)`` at log k and at the next log too. Only the first log of
  a drift is flagged. A change of any quantity is a new configuration of the robot (a new
  tool, a re-mounted sensor): every baseline of that robot restarts there.

With ``Z = 4`` a well-calibrated standard error gives a false flag with probability about
6e-5 per quantity and log. Unobservable quantities (null) are skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .table import QUANTITY_COLUMNS

__all__ = ["Flag", "detect_flags", "tracked_columns", "CHANGE_SIGMAS", "BASELINE_LOGS"]

#: Standard errors beyond which a jump or a departure is flagged (the issue's 4σ).
CHANGE_SIGMAS = 4.0
#: Logs averaged into the baseline that a drift is measured from.
BASELINE_LOGS = 5
# A drift must hold on this many consecutive logs, so one outlier log is not a drift.
_DRIFT_PERSISTENCE = 2


@dataclass(frozen=True)
class Flag:
    """One flagged log.

    Attributes
    ----------
    robot : str
    path : str
        The log at which the change or the drift is first seen.
    start_time : str
    kind : {'change', 'drift'}
    quantities : tuple of str
        The columns that changed, with their z-scores.
    z : tuple of float
    """

    robot: str
    path: str
    start_time: str
    kind: str
    quantities: tuple[str, ...]
    z: tuple[float, ...]


def tracked_columns(frame: pd.DataFrame) -> list[str]:
    """The quantity columns of ``frame`` that have a ``_std`` column: payload, then offsets."""
    offsets = sorted(c for c in frame.columns
                     if c.startswith("offset.") and not c.endswith("_std"))
    return [c for c in [*QUANTITY_COLUMNS, *offsets]
            if c in frame.columns and f"{c}_std" in frame.columns]


def _weighted_mean(x: np.ndarray, s: np.ndarray) -> tuple[float, float]:
    w = 1.0 / np.square(s)
    return float(np.sum(w * x) / np.sum(w)), float(1.0 / math.sqrt(np.sum(w)))


def _changes(x: np.ndarray, s: np.ndarray, z: float) -> dict[int, float]:
    """Index → z of the consecutive jumps beyond ``z`` (over the finite entries)."""
    out: dict[int, float] = {}
    idx = np.flatnonzero(np.isfinite(x) & np.isfinite(s) & (s > 0))
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        score = abs(x[b] - x[a]) / math.hypot(s[a], s[b])
        if score > z:
            out[int(b)] = float(score)
    return out


def _drifts(x: np.ndarray, s: np.ndarray, z: float, changes: dict[int, float]
            ) -> dict[int, float]:
    """Index → z of the first log of every drift away from the baseline."""
    out: dict[int, float] = {}
    idx = [int(i) for i in np.flatnonzero(np.isfinite(x) & np.isfinite(s) & (s > 0))]
    starts = [0, *sorted(changes)]
    for n, start in enumerate(starts):
        end = starts[n + 1] if n + 1 < len(starts) else len(x)
        run = [i for i in idx if start <= i < end]
        if len(run) < BASELINE_LOGS + _DRIFT_PERSISTENCE:
            continue
        base = run[:BASELINE_LOGS]
        b, sb = _weighted_mean(x[base], s[base])
        scores = [abs(x[i] - b) / math.hypot(s[i], sb) for i in run]
        for k in range(BASELINE_LOGS, len(run) - _DRIFT_PERSISTENCE + 1):
            if all(sc > z for sc in scores[k:k + _DRIFT_PERSISTENCE]):
                out[run[k]] = float(scores[k])
                break
    return out


def detect_flags(frame: pd.DataFrame, z: float = CHANGE_SIGMAS) -> list[Flag]:
    """The changes and drifts of every robot in a fleet table.

    Parameters
    ----------
    frame : DataFrame
        :func:`~loadid_cli.batch.table.results_frame`; only the whole-log rows of logs that
        did not fail are used.
    z : float
        The threshold in standard errors.

    Returns
    -------
    list of Flag
        One per (log, kind), in robot and time order.
    """
    if frame.empty or "mass" not in frame.columns:
        return []
    rows = frame[(frame["sequence"] == "") & (frame["error"] == "")]
    flags: list[Flag] = []
    columns = tracked_columns(rows)
    for robot, group in rows.groupby("robot", sort=True):
        group = group.sort_values(["start_unix", "path"], kind="stable").reset_index(drop=True)
        found: dict[tuple[int, str], list[tuple[str, float]]] = {}
        series = {c: (group[c].to_numpy(dtype=float), group[f"{c}_std"].to_numpy(dtype=float))
                  for c in columns}
        for col, (x, s) in series.items():
            for i, score in _changes(x, s, z).items():
                found.setdefault((i, "change"), []).append((col, score))
        # A change is a new configuration of the robot: every baseline restarts there.
        restarts = {i: 0.0 for i, _ in found}
        for col, (x, s) in series.items():
            for i, score in _drifts(x, s, z, restarts).items():
                found.setdefault((i, "drift"), []).append((col, score))
        for (i, kind), items in sorted(found.items()):
            flags.append(Flag(str(robot), str(group.loc[i, "path"]),
                              str(group.loc[i, "start_time"]), kind,
                              tuple(c for c, _ in items), tuple(round(v, 2) for _, v in items)))
    return flags
