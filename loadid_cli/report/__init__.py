"""Experiment reports: figures, a self-contained HTML page, ``results.json`` and a URDF snippet.

This package is the only one that imports matplotlib, and it draws on the Agg canvas without
pyplot, so no display is needed. :mod:`.browser` prints the page to PDF with a headless
Chromium, when one is installed.
"""

from __future__ import annotations

from .build import Report, ReportSettings, build_report
from .content import FigureRecord, ReportContent
from .urdf import urdf_inertial
from .write import MANIFEST, check_report_folder, write_report

__all__ = [
    "ReportSettings",
    "Report",
    "ReportContent",
    "FigureRecord",
    "MANIFEST",
    "build_report",
    "check_report_folder",
    "write_report",
    "urdf_inertial",
]
