"""The fleet page of ``loadid batch``: parameters over time per robot, flags, failures.

One self-contained HTML file (figures inlined as PNG data URIs) and the figures as PNG and SVG
files beside it. Each robot gets one figure: mass, centre of mass, inertia about the centre of
mass and the offsets over the logs' start times, every point with a ±2σ bar; the logs flagged
as a change (red) or the start of a drift (orange) are marked.
"""

from __future__ import annotations

import base64
import html
import math
import os
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from .._atomic import atomic_path, write_text_atomic
from ..batch.fleet import Flag, tracked_columns
from ..batch.table import QUANTITY_COLUMNS
from ._style import AXIS_COLORS, encode_figure, new_figure, style

__all__ = ["write_fleet_page", "fleet_figure", "SLOWEST"]

#: The slowest logs listed on the page.
SLOWEST = 10
_FLAG_COLORS = {"change": "#d62728", "drift": "#ff7f0e"}
_PANELS = (
    ("mass (kg)", ("mass",)),
    ("centre of mass (m)", ("com_x", "com_y", "com_z")),
    ("inertia about the com (kg·m²)", ("inertia_com_xx", "inertia_com_yy", "inertia_com_zz")),
)


def _offset_panels(columns: list[str]) -> list[tuple[str, tuple[str, ...]]]:
    owners = sorted({c.split(".")[1] for c in columns if c.startswith("offset.")})
    out = []
    for owner in owners:
        out.append((f"{owner} force offsets (N)",
                    tuple(f"offset.{owner}.{a}" for a in ("f_x", "f_y", "f_z"))))
        out.append((f"{owner} torque offsets (N·m)",
                    tuple(f"offset.{owner}.{a}" for a in ("t_x", "t_y", "t_z"))))
    return out


def _times(group: pd.DataFrame) -> np.ndarray:
    return np.array([datetime.fromtimestamp(t, UTC) if math.isfinite(t) else None
                     for t in group["start_unix"]], dtype=object)


def fleet_figure(robot: str, group: pd.DataFrame, flags: list[Flag]):
    """One robot's quantities over time with ±2σ bars and the flagged logs marked."""
    columns = tracked_columns(group)
    panels = [p for p in [*_PANELS, *_offset_panels(columns)] if any(c in columns for c in p[1])]
    with style():
        fig, axes = new_figure(len(panels), 1, height=1.55 * len(panels) + 0.6)
        when = _times(group)
        for ax, (label, cols) in zip(axes[:, 0], panels, strict=True):
            for color, col in zip(AXIS_COLORS, cols, strict=False):
                if col not in group.columns:
                    continue
                y = group[col].to_numpy(dtype=float)
                s = group[f"{col}_std"].to_numpy(dtype=float)
                ok = np.isfinite(y)
                ax.errorbar(when[ok], y[ok], yerr=2 * np.nan_to_num(s[ok]), fmt=".",
                            ms=3, lw=0.8, color=color, label=col.split(".")[-1])
            ax.set_ylabel(label, fontsize=7.5)
            if len(cols) > 1:
                ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7)
            for f in flags:
                t = group.loc[group["path"] == f.path, "start_unix"]
                if len(t) and math.isfinite(float(t.iloc[0])):
                    ax.axvline(datetime.fromtimestamp(float(t.iloc[0]), UTC),
                               color=_FLAG_COLORS[f.kind], lw=1.4, ls=(0, (4, 2)))
        axes[0, 0].set_title(f"{robot}: estimates per log, ±2σ; dashed: flagged "
                             "(red change, orange drift)")
        axes[-1, 0].set_xlabel("log start time (UTC)")
        fig.autofmt_xdate()
    return fig


def _common_root(paths: list[str]) -> str:
    """The folder that every log lies in, so that the tables show short paths."""
    folders = [os.path.dirname(os.path.abspath(p)) for p in paths]
    try:
        return os.path.commonpath(folders) if folders else ""
    except ValueError:  # paths on different drives
        return ""


def _rel(path: str, root: str) -> str:
    return os.path.relpath(os.path.abspath(path), root) if root else path


def _table(headers: list[str], rows: list[list[str]], caption: str) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>"
                   for r in rows)
    if not rows:
        body = f'<tr><td colspan="{len(headers)}">none</td></tr>'
    return (f"<table><caption>{html.escape(caption)}</caption><thead><tr>{head}</tr></thead>"
            f"<tbody>{body}</tbody></table>")


def _fmt(x: float, std: float) -> str:
    if not math.isfinite(x):
        return "unobservable"
    return f"{x:.4g} ± {std:.2g}" if math.isfinite(std) else f"{x:.4g}"


_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.85em; }
caption { text-align: left; font-weight: 600; padding: 0.3em 0; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; text-align: left;
         white-space: nowrap; }
td:last-child { white-space: normal; overflow-wrap: anywhere; }
figure { margin: 1.5em 0; break-inside: avoid; }
img { max-width: 100%; height: auto; }
.flag-change { color: #d62728; } .flag-drift { color: #ff7f0e; }
"""


def write_fleet_page(frame: pd.DataFrame, flags: list[Flag] | tuple[Flag, ...],
                     folder: str | Path, *, title: str = "loadid fleet") -> list[Path]:
    """Write ``index.html`` and ``figures/<robot>.png|svg`` into ``folder``; return the paths.

    Parameters
    ----------
    frame : DataFrame
        :func:`~loadid_cli.batch.table.results_frame`.
    flags : list of Flag
        :func:`~loadid_cli.batch.fleet.detect_flags`.
    folder : path
    title : str
    """
    folder = Path(folder)
    written: list[Path] = []
    whole = frame[frame["sequence"] == ""] if not frame.empty else frame
    root = _common_root(list(whole["path"])) if not whole.empty else ""
    good = whole[whole["error"] == ""] if not whole.empty else whole
    sections = []
    for robot, group in (good.groupby("robot", sort=True) if not good.empty else []):
        group = group.sort_values(["start_unix", "path"], kind="stable")
        mine = [f for f in flags if f.robot == robot]
        fig = fleet_figure(str(robot), group, mine)
        files = encode_figure(fig, f"fleet_{robot}")
        for name, data in files.items():
            with atomic_path(folder / "figures" / name) as tmp:
                tmp.write_bytes(data)
            written.append(folder / "figures" / name)
        png = base64.b64encode(files[f"fleet_{robot}.png"]).decode()
        last = group.iloc[-1]
        latest = [[q, _fmt(float(last[q]), float(last[f"{q}_std"])), unit]
                  for q, unit in QUANTITY_COLUMNS.items() if q in group.columns]
        sections.append(
            f"<h2>{html.escape(str(robot))}</h2>"
            f'<figure><img src="data:image/png;base64,{png}" '
            f'alt="{html.escape(str(robot))}: mass, centre of mass, inertia and offsets per '
            f'log over time with 2-sigma bars; flagged logs marked by dashed lines">'
            f"<figcaption>{len(group)} logs of {html.escape(str(robot))}.</figcaption></figure>"
            + _table(["quantity", "latest log", "unit"], latest,
                     f"{robot}: the latest log, {_rel(last['path'], root)}"))
    flag_rows = [[f.robot, f.kind, f.start_time, _rel(f.path, root),
                  ", ".join(f"{q} ({z:g}σ)" for q, z in zip(f.quantities, f.z, strict=True))]
                 for f in flags]
    failed = whole[whole["error"] != ""] if not whole.empty else whole
    failed_rows = [[r.robot, _rel(r.path, root), r.error] for r in failed.itertuples()]
    slow = whole.sort_values("elapsed", ascending=False).head(SLOWEST) if not whole.empty \
        else whole
    slow_rows = [[r.robot, _rel(r.path, root), f"{r.elapsed:.2f}"] for r in slow.itertuples()]
    n_logs = len(whole)
    page = (
        f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>"
        f"<p>{n_logs} logs under <code>{html.escape(root or '.')}</code>, {len(failed)} failed, "
        f"{len(flags)} flagged. A change is a jump "
        f"between consecutive logs of one robot beyond 4 combined standard errors; a drift is "
        f"a departure from the mean of the robot's first logs since its last change beyond "
        f"4 standard errors on two logs in a row.</p>"
        + _table(["robot", "kind", "start", "log", "quantities (z)"], flag_rows,
                 "Flagged logs")
        + "".join(sections)
        + _table(["robot", "log", "reason"], failed_rows, "Logs that failed")
        + _table(["robot", "log", "seconds"], slow_rows, f"The {SLOWEST} slowest logs")
        + "</body></html>\n"
    )
    write_text_atomic(folder / "index.html", page)
    written.append(folder / "index.html")
    return written
