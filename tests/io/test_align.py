"""Multi-rate alignment: linear for vectors, slerp for rotations, no extrapolation, gaps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from loadid_cli.io.align import Series, align_series, find_gaps, interpolate, slerp, support_mask


@settings(max_examples=50, deadline=None)
@given(st.integers(2, 40), st.integers(1, 60), st.integers(0, 2**32 - 1))
def test_linear_interpolation_is_exact_on_affine_signals(n_src, n_q, seed):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 10, n_src))
    t = np.unique(t)
    if t.size < 2:
        return
    a, b = rng.normal(size=3), rng.normal(size=3)
    x = a + np.outer(t, b)
    q = np.sort(rng.uniform(t[0], t[-1], n_q))
    np.testing.assert_allclose(interpolate(t, x, q), a + np.outer(q, b), atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_slerp_follows_a_constant_rate_rotation(seed):
    # R(t) = R0 exp(t ω̂): slerp between any two samples is exact on it
    rng = np.random.default_rng(seed)
    r0 = Rotation.random(random_state=seed)
    w = rng.normal(size=3)
    w *= 1.0 / max(np.linalg.norm(w), 1e-3)  # < pi rad between samples
    t = np.sort(rng.uniform(0, 3, 8))
    t = np.unique(t)
    rot = r0 * Rotation.from_rotvec(np.outer(t, w))
    q = np.sort(rng.uniform(t[0], t[-1], 20))
    got = slerp(t, rot, q)
    expect = r0 * Rotation.from_rotvec(np.outer(q, w))
    assert np.max((expect.inv() * got).magnitude()) < 1e-9


def test_no_extrapolation():
    t = np.array([0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="never extrapolates"):
        interpolate(t, t, np.array([2.5]))
    with pytest.raises(ValueError, match="never extrapolates"):
        slerp(t, Rotation.identity(3), np.array([-0.1]))


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 0.5), st.floats(0.5, 1.0))
def test_aligned_times_lie_inside_every_stream(seed, start, end):
    rng = np.random.default_rng(seed)
    base = np.arange(0, 1, 1e-3)
    s1 = np.unique(np.sort(rng.uniform(start, end, 50)))
    s2 = np.arange(0.1, 0.9, 2e-3)
    if s1.size < 2:
        return
    out = align_series(base, [Series("a", s1, {"x": s1}), Series("b", s2, {"x": 2 * s2})],
                       max_gap=1.0)
    assert np.all(out.t >= max(s1[0], s2[0])) and np.all(out.t <= min(s1[-1], s2[-1]))
    np.testing.assert_allclose(out.values["a"]["x"], out.t, atol=1e-12)
    np.testing.assert_allclose(out.values["b"]["x"], 2 * out.t, atol=1e-12)
    # every base sample inside the common span is kept
    inside = (base >= max(s1[0], s2[0])) & (base <= min(s1[-1], s2[-1]))
    assert out.t.size == int(inside.sum())


def test_gaps_found_and_base_samples_inside_dropped():
    t = np.concatenate([np.arange(0, 0.5, 0.01), np.arange(0.8, 1.0001, 0.01)])
    gaps = find_gaps(t)
    assert gaps.shape == (1, 2) and gaps[0] == pytest.approx([0.49, 0.8])
    base = np.arange(0, 1.0001, 0.001)
    mask, _ = support_mask(t, base)
    assert not np.any(mask[(base > 0.49 + 1e-9) & (base < 0.8 - 1e-9)])
    assert np.all(mask[(base <= 0.49) | (base >= 0.8)])
    out = align_series(base, [Series("s", t, {"x": t})])
    assert any("1 gap(s)" in w for w in out.warnings)
    assert any("inside gaps of s" in w for w in out.warnings)
    assert out.gaps == ({"stream": "s", "start": pytest.approx(0.49),
                         "end": pytest.approx(0.8)},)
    # a settable limit: 0.5 s tolerates this gap
    assert align_series(base, [Series("s", t, {"x": t})], max_gap=0.5).t.size == base.size


def test_identical_stamps_are_copied_bit_for_bit():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 100))
    x = rng.normal(size=(100, 3))
    r = Rotation.random(100, random_state=1)
    out = align_series(t, [Series("s", t.copy(), {"x": x}, {"r": r})])
    assert np.array_equal(out.values["s"]["x"], x)
    assert np.array_equal(out.rotations["s"]["r"].as_quat(), r.as_quat())


def test_extras_keep_the_base_and_are_nan_outside():
    base = np.linspace(0, 1, 11)
    out = align_series(base, [Series("e", np.array([0.2, 0.6]), {"x": np.array([1.0, 3.0])})],
                       drop_outside=False)
    assert out.t.size == 11
    x = out.values["e"]["x"]
    assert np.isnan(x[0]) and np.isnan(x[-1])
    assert x[4] == pytest.approx(2.0)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 30))
def test_slerp_equals_scipy_slerp(seed, n):
    from scipy.spatial.transform import Slerp

    rng = np.random.default_rng(seed)
    t = np.unique(np.sort(rng.uniform(0, 5, n)))
    if t.size < 2:
        return
    rot = Rotation.random(t.size, random_state=seed)
    q = np.concatenate([np.sort(rng.uniform(t[0], t[-1], 40)), t])
    got = slerp(t, rot, q)
    ref = Slerp(t, rot)(q)
    assert np.max((ref.inv() * got).magnitude()) < 1e-12
    # at the samples, the samples themselves (to the rounding of scipy's normalisation)
    np.testing.assert_allclose(slerp(t, rot, t).as_quat(), rot.as_quat(), rtol=0, atol=4e-16)
