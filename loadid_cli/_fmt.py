"""Number formatting shared by the terminal tables and the HTML report."""

from __future__ import annotations

import math

__all__ = ["format_value", "output_unit"]

#: most decimals shown; a smaller standard error is written in exponent notation
_MAX_DIGITS = 10


def _unsigned_zero(text: str) -> str:
    """``-0.0000`` → ``0.0000``: a value that rounds to zero has no sign."""
    if text.startswith("-") and float(text) == 0.0:
        return text[1:]
    return text


def format_value(value: float | None, std: float | None = None) -> str:
    """``1.2345 ± 0.0012`` with the digits that the standard error supports.

    The standard error is rounded to two significant digits and the value to the same decimal
    place, so both show the same number of decimals (``-0.0012 ± 0.0010``); a value that
    rounds to zero is written without a sign.
    """
    if value is None or not math.isfinite(value):
        return "unobservable"
    if std is None or not math.isfinite(std) or std <= 0:
        return _unsigned_zero(f"{value:.6g}")
    std2 = float(f"{std:.2g}")  # two significant digits; may carry into the next decade
    digits = max(0, 1 - math.floor(math.log10(std2)))
    if digits > _MAX_DIGITS:
        return f"{_unsigned_zero(f'{value:.{_MAX_DIGITS}f}')} ± {std2:.2g}"
    return f"{_unsigned_zero(f'{value:.{digits}f}')} ± {std2:.{digits}f}"


def output_unit(name: str) -> str:
    """Unit of a measured output (``arm1.fx`` → N, ``net.tz`` → N·m)."""
    axis = name.rsplit(".", 1)[-1].rsplit("/", 1)[-1]
    return {"f": "N", "t": "N·m"}.get(axis[:1], "")
