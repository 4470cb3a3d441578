"""Number formatting shared by the terminal tables and the HTML report."""

from __future__ import annotations

import math

__all__ = ["format_value"]


def format_value(value: float | None, std: float | None = None) -> str:
    """``1.2345 ± 0.0012`` with the digits that the standard error supports."""
    if value is None or not math.isfinite(value):
        return "unobservable"
    if std is None or not math.isfinite(std) or std <= 0:
        return f"{value:.6g}"
    digits = max(0, min(10, 1 - int(math.floor(math.log10(std)))))
    return f"{value:.{digits}f} ± {std:.2g}"
