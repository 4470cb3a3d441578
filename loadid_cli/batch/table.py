"""The fleet table: one row per log (and per sequence), written as Parquet and CSV.

Unobservable quantities are empty (null), never numbers, as in ``loadid estimate --json``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd

from .._atomic import atomic_path
from ..types import OFFSET_AXES
from .jobs import LogResult

__all__ = ["result_rows", "results_frame", "write_table", "QUANTITY_COLUMNS"]

_AXES = ("x", "y", "z")
_INERTIA = (("xx", 0, 0), ("xy", 0, 1), ("xz", 0, 2), ("yy", 1, 1), ("yz", 1, 2), ("zz", 2, 2))
# The columns the fleet view follows over time, with their units.
QUANTITY_COLUMNS: dict[str, str] = {
    "mass": "kg",
    **{f"com_{a}": "m" for a in _AXES},
    **{f"inertia_com_{k}": "kg·m²" for k, _, _ in _INERTIA},
}


def _num(x: Any) -> float:
    return math.nan if x is None else float(x)


def _estimate_columns(est: dict[str, Any]) -> dict[str, Any]:
    std = est["std"]
    row: dict[str, Any] = {
        "model": est["model"],
        "reference": est["reference"],
        "sensors": ";".join(est["sensors"]),
        "n_samples": est["n_samples"],
        "mass": _num(est["mass"]),
        "mass_std": _num(std["mass"]),
    }
    for i, a in enumerate(_AXES):
        row[f"com_{a}"] = _num(est["com"][i])
        row[f"com_{a}_std"] = _num(std["com"][i])
    for k, i, j in _INERTIA:
        row[f"inertia_com_{k}"] = _num(est["inertia_com"][i][j])
        row[f"inertia_com_{k}_std"] = _num(std["inertia_com"][i][j])
    for owner, values in est["offsets"].items():
        for n, axis in enumerate(OFFSET_AXES):
            row[f"offset.{owner}.{axis}"] = _num(values[n])
            row[f"offset.{owner}.{axis}_std"] = _num(std["offsets"][owner][n])
    row["unobservable"] = ";".join(est["unobservable"])
    row["physically_consistent"] = est["physical_consistency"]["ok"]
    row["warnings"] = " | ".join(est["warnings"])
    return row


def _iso(t: float | None) -> str:
    return "" if t is None else datetime.fromtimestamp(t, UTC).isoformat(timespec="seconds")


def result_rows(result: LogResult) -> list[dict[str, Any]]:
    """The rows of one log: the whole log first, then one per sequence."""
    base: dict[str, Any] = {
        "path": result.job.path,
        "content_hash": result.job.content_hash,
        "robot": result.job.robot,
        "sequence": "",
        "start_time": _iso(result.start_time),
        "start_unix": _num(result.start_time),
        "start_source": result.start_source,
        "duration": _num(result.duration),
        "elapsed": result.elapsed,
        "error": result.error or "",
    }
    if result.estimate is None:
        return [base]
    obs = result.observability or {}
    base.update(O=_num(obs.get("O")), sigma_min=_num(obs.get("sigma_min")),
                condition_number=_num(obs.get("condition_number")))
    rows = [{**base, **_estimate_columns(result.estimate)}]
    for name, seq in result.estimate.get("sequences", {}).items():
        rows.append({**base, "sequence": name, **_estimate_columns(seq)})
    return rows


def results_frame(results: Iterable[LogResult]) -> pd.DataFrame:
    """All rows, ordered by robot, start time and path (a stable order for any engine)."""
    rows = [r for res in results for r in result_rows(res)]
    frame = pd.DataFrame(rows)
    if frame.empty:
        return frame
    return frame.sort_values(["robot", "start_unix", "path", "sequence"],
                             kind="stable").reset_index(drop=True)


def write_table(frame: pd.DataFrame, folder: str | Path) -> list[Path]:
    """Write ``results.parquet`` and ``results.csv`` atomically; return their paths.

    Parquet needs ``pyarrow`` (a dependency of loadid); the CSV is written in any case.
    """
    folder = Path(folder)
    written = []
    with atomic_path(folder / "results.csv") as tmp:
        frame.to_csv(tmp, index=False)
    written.append(folder / "results.csv")
    with atomic_path(folder / "results.parquet") as tmp:
        frame.to_parquet(tmp, index=False, engine="pyarrow")
    written.append(folder / "results.parquet")
    return written
