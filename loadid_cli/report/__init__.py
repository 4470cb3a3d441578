"""Experiment reports: figures, a self-contained HTML page, ``results.json`` and a URDF snippet.

This package is the only one that imports matplotlib, and it draws on the Agg canvas without
pyplot, so no display is needed.
"""

from __future__ import annotations

from .build import FigureRecord, Report, ReportSettings, build_report, write_report
from .urdf import urdf_inertial

__all__ = [
    "ReportSettings",
    "Report",
    "FigureRecord",
    "build_report",
    "write_report",
    "urdf_inertial",
]
