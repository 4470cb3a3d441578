"""Round trips of the outputs: JSON (NaN and inf → null) and the CSV files (issue 17)."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pandas as pd
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from loadid_cli._json import dumps, to_jsonable
from loadid_cli.estimators.recursive import Trajectory
from loadid_cli.observability import ExcitationSeries

FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)
SCALARS = st.one_of(
    FLOATS, st.integers(-(2**53), 2**53), st.booleans(), st.none(), st.text(max_size=8),
    FLOATS.map(np.float64), st.integers(-1000, 1000).map(np.int64),
)
ARRAYS = hnp.arrays(np.float64, hnp.array_shapes(max_dims=2, max_side=4), elements=FLOATS)
VALUES = st.recursive(
    st.one_of(SCALARS, ARRAYS),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.tuples(inner, inner),
                            st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=20,
)


def _expected(x):
    """What a JSON reader must get back: lists for arrays and tuples, null for NaN and inf."""
    if isinstance(x, dict):
        return {str(k): _expected(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_expected(v) for v in x]
    if isinstance(x, np.ndarray):
        return _expected(x.tolist())
    if isinstance(x, np.generic):
        return _expected(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _no_constant(name):
    raise AssertionError(f"{name} is not JSON")


@given(VALUES)
def test_json_round_trip(value):
    text = dumps(value)
    back = json.loads(text, parse_constant=_no_constant)  # no NaN/Infinity literals
    assert back == _expected(value)
    assert json.loads(json.dumps(to_jsonable(value))) == back  # compact and indented agree


@given(st.data())
def test_trajectory_csv_round_trip(data):
    p = data.draw(st.integers(1, 4))
    k = data.draw(st.integers(1, 6))
    names = tuple(f"p{i}" for i in range(p))
    t = np.cumsum(data.draw(hnp.arrays(np.float64, k, elements=st.floats(1e-3, 10.0))))
    values = st.one_of(st.floats(-1e6, 1e6), st.just(float("nan")))
    theta = data.draw(hnp.arrays(np.float64, (k, p), elements=values))
    std = data.draw(hnp.arrays(np.float64, (k, p), elements=values.map(abs)))
    resets = np.sort(data.draw(hnp.arrays(np.int64, k, elements=st.integers(0, 5))))
    traj = Trajectory(names=names, t=t, theta=theta, std=std, resets=resets)
    df = pd.read_csv(io.StringIO(traj.to_csv()))
    assert list(df.columns) == ["t", *names, *(f"{n}_std" for n in names), "resets"]
    np.testing.assert_allclose(df["t"], t, rtol=0, atol=5e-7)  # %.6f seconds
    # %.10g: ten significant digits; NaN (unobservable) stays NaN
    np.testing.assert_allclose(df[list(names)].to_numpy(), theta, rtol=1e-9, atol=1e-300)
    np.testing.assert_allclose(df[[f"{n}_std" for n in names]].to_numpy(), std, rtol=1e-9,
                               atol=1e-300)
    assert df["resets"].tolist() == resets.tolist()


@given(st.data())
def test_excitation_series_csv_round_trip(data):
    k = data.draw(st.integers(0, 5))
    f = st.floats(allow_nan=True, allow_infinity=True)
    cols = {c: data.draw(hnp.arrays(np.float64, k, elements=f))
            for c in ("t_start", "t_end", "lambda_min", "sigma_min", "sigma_max", "O")}
    ints = {c: data.draw(hnp.arrays(np.int64, k, elements=st.integers(0, 10**6)))
            for c in ("n_samples", "rank")}
    es = ExcitationSeries(**cols, **ints, scaling="raw", window=1.0, step=0.5)
    df = pd.read_csv(io.StringIO(es.to_csv()))
    assert tuple(df.columns) == ExcitationSeries.COLUMNS
    for c, v in cols.items():  # repr(float) round-trips exactly, also inf and nan
        np.testing.assert_array_equal(df[c].to_numpy(dtype=float), v)
    for c, v in ints.items():
        assert df[c].tolist() == v.tolist()
