"""The numbers of the terminal tables: significant digits, signs, units (issue 12)."""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from loadid_cli._fmt import format_value, output_unit
from loadid_cli.cli._format import format_estimate
from tests.cli.conftest import invoke


@pytest.mark.parametrize("value, std, text", [
    (-0.0012, 0.001, "-0.0012 ± 0.0010"),      # the trailing zero is a significant digit
    (-0.00004, 0.002, "0.0000 ± 0.0020"),      # rounds to zero: no sign
    (-0.0, None, "0"),
    (2.99953, 0.00032, "2.99953 ± 0.00032"),
    (0.31, 0.000996, "0.3100 ± 0.0010"),       # 0.000996 rounds up into the next decade
    (12345.6, 123.0, "12346 ± 120"),
    (1.5, float("nan"), "1.5"),
    (None, 0.1, "unobservable"),
])
def test_format_value_cases(value, std, text):
    assert format_value(value, std) == text


@given(
    value=st.floats(-1e6, 1e6, allow_nan=False),
    std=st.floats(1e-9, 1e5, allow_nan=False),
)
def test_format_value_shows_two_significant_digits_of_the_error(value, std):
    text = format_value(value, std)
    a, sep, b = text.partition(" ± ")
    assert sep, text
    # the value and the error end at the same decimal place …
    da = len(a.split(".")[1]) if "." in a else 0
    db = len(b.split(".")[1]) if "." in b else 0
    assert da == db or "e" in b, text
    # … the error keeps two significant digits (trailing zeros included) …
    if "e" not in b:
        digits = b.replace(".", "").lstrip("0")
        assert len(digits) >= 2, text
        assert math.isclose(float(b), float(f"{std:.2g}"), rel_tol=1e-9), text
    # … the value is rounded, not truncated, and a zero has no sign
    assert abs(float(a) - value) <= 0.5 * 10.0 ** (-da) * (1 + 1e-9) + 1e-12 * abs(value)
    assert not (a.startswith("-") and float(a) == 0.0), text


def test_output_units():
    assert output_unit("net.fx") == "N" and output_unit("arm1.tz") == "N·m"


def test_table_has_units_and_principal_moments(log200):
    r = invoke("estimate", log200, "--model", "stacked")
    assert r.exit_code == 0, r.output
    rms = next(line for line in r.stdout.splitlines() if "residual RMS" in line)
    assert re.search(r"arm1\.fx [0-9.e+-]+ N,", rms) and re.search(r"tz [0-9.e+-]+ N·m", rms)
    moments = [line for line in r.stdout.splitlines() if "principal moment" in line]
    assert len(moments) == 3 and all(line.rstrip().endswith("kg·m²") for line in moments)


def test_principal_moments_show_their_error_when_given():
    d = {
        "t_span": [0.0, 1.0], "method": "batch", "model": "net", "reference": "arm1",
        "n_samples": 10, "mass": 1.0, "com": [0.1, 0.2, 0.3],
        "inertia_com": [[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0]],
        "principal_moments": [1.0, 2.0, 3.0],
        "std": {"mass": 0.01, "com": [0.001] * 3, "inertia_com": [[0.01] * 3] * 3,
                "offsets": {}, "principal_moments": [0.0012, 0.02, 0.03]},
        "offsets": {}, "theta": {}, "theta_std": {}, "unobservable": [],
        "identifiable_combinations": [], "residual_rms": {"net.fx": 0.1},
        "physical_consistency": {"ok": True},
    }
    text = format_estimate(d, "x.csv")
    assert "principal moment 1" in text and "1.0000 ± 0.0012" in text
    assert "net.fx 0.1 N" in text
