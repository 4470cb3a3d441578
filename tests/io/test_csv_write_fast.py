"""The compiled CSV table writer against Python's ``%.10g`` formatting, byte for byte."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from loadid_cli.io import csv_write
from loadid_cli.io.csv import read_csv
from loadid_cli.io.csv_write import write_csv, write_table

pytest.importorskip("numba")

#: values at the edges of %.10g: signed zeros, exact and near powers of ten, ties at the tenth
#: digit, the fixed/exponent switch, subnormals, the largest double, NaN (an empty field), inf
_SPECIAL = np.array([0.0, -0.0, 1.0, -1.0, 0.5, 1e-5, 1e-4, 9.9999999995e-5, 0.1, 2.5e-7,
                     99999.99999, 123456789.0, 1234567890.0, 9999999999.5, 1e9, 1e10, 1e16,
                     1e22, 1e23, 1e-300, 5e-324, 1.7976931348623157e308, 1.00000000005,
                     1.00000000015, 999999999.95, np.nan, np.inf, -np.inf])


def _both(tmp_path, columns):
    slow, fast = tmp_path / "python.csv", tmp_path / "compiled.csv"
    write_table(slow, columns, fast=False)
    write_table(fast, columns, fast=True)
    return slow.read_bytes(), fast.read_bytes()


def test_compiled_table_is_pythons_text(tmp_path, rng):
    k = 3000
    a = rng.normal(size=(k, 6)) * 10.0 ** rng.integers(-30, 30, size=(k, 6))
    a[100:400] = np.round(a[100:400], 3)  # short decimals and ties at the last digit
    a.flat[: _SPECIAL.size] = _SPECIAL
    a.flat[-_SPECIAL.size :] = -_SPECIAL
    cols = {f"c{j}": a[:, j] for j in range(6)}
    cols["weird,name"] = rng.normal(size=k)  # the header is quoted as csv does
    slow, fast = _both(tmp_path, cols)
    assert fast == slow


def test_compiled_table_across_blocks(tmp_path, rng, monkeypatch):
    monkeypatch.setattr(csv_write, "_BLOCK", 7)  # rows written in many pieces
    cols = {"t": np.arange(50) * 0.001, "x": rng.normal(size=50)}
    cols["x"][[0, 6, 7, 49]] = np.nan
    slow, fast = _both(tmp_path, cols)
    assert fast == slow


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (5, 3), elements=st.floats(allow_nan=True, allow_infinity=True)))
def test_compiled_table_on_any_float(tmp_path_factory, values):
    tmp = tmp_path_factory.mktemp("w")
    slow, fast = _both(tmp, {f"v{j}": values[:, j] for j in range(3)})
    assert fast == slow


def test_simulated_log_round_trips_through_the_compiled_writer(tmp_path):
    """A recording written compiled reads back to the same arrays (to the 10 digits)."""
    from dataclasses import replace

    from loadid_cli.simulate import load_scenario, simulate

    rec = simulate(replace(load_scenario("thesis-sim"), duration=0.2)).recording
    path = tmp_path / "sim.csv"
    write_csv(rec, path)
    back = read_csv(path)
    np.testing.assert_allclose(back.t, rec.t, rtol=1e-9)
    np.testing.assert_allclose(back.sensors[0].force, rec.sensors[0].force, rtol=1e-9,
                               atol=1e-12)
