"""Kinematics: skew matrices, wrench transforms, grasp geometry, derivatives."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from loadid_cli.frames import (
    DerivativeSettings,
    _rotate_back_into,
    derivative,
    grasp_geometry,
    reference_kinematics,
    rotate,
    savgol_derivative,
    savgol_derivative_matrix,
    skew,
    wrench_transform,
)
from tests.helpers.newton_euler import make_recording, random_load, random_states

vec3 = arrays(np.float64, 3, elements=st.floats(-1e3, 1e3))


def _swung(rng, n_sensors: int, samples: int):
    """A random load held by ``n_sensors`` sensors and swung by ``random_states`` at 100 Hz:
    ``(load, t, recording)``."""
    load = random_load(rng, n_sensors)
    t = np.arange(samples) * 0.01
    rot0, w, dw, acc = random_states(rng, t)
    return load, t, make_recording(load, t, rot0, w, dw, acc)


@given(vec3, vec3)
def test_skew_is_cross_product(a, b):
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-9 * (1 + abs(a).max()
                                                                          * abs(b).max()))
    np.testing.assert_allclose(skew(a), -skew(a).T)


@settings(max_examples=50)
@given(st.integers(0, 2**31 - 1), vec3, vec3, vec3)
def test_wrench_transform_preserves_power(seed, r, f, n):
    """The wrench transform is the dual of the twist transform: power is frame-invariant."""
    rot = Rotation.random(random_state=seed).as_matrix()
    rng = np.random.default_rng(seed)
    v1, w1 = rng.normal(size=3), rng.normal(size=3)  # twist of frame {1} origin, {1} axes
    # the same rigid motion seen at the origin of {i}, in {i} axes
    vi = rot.T @ (v1 + np.cross(w1, r))
    wi = rot.T @ w1
    h1 = wrench_transform(rot, r) @ np.r_[f, n]
    scale = 1 + np.abs(np.r_[f, n]).max() * (1 + np.abs(r).max())
    assert np.isclose(h1 @ np.r_[v1, w1], np.r_[f, n] @ np.r_[vi, wi], atol=1e-9 * scale * 10)


@settings(max_examples=30)
@given(st.integers(0, 2**31 - 1))
def test_wrench_transform_composes(seed):
    rng = np.random.default_rng(seed)
    ra, rb = Rotation.random(2, random_state=seed).as_matrix()
    pa, pb = rng.normal(size=(2, 3))
    xab = wrench_transform(ra, pa)  # {b} -> {a}
    xbc = wrench_transform(rb, pb)  # {c} -> {b}
    xac = wrench_transform(ra @ rb, pa + ra @ pb)
    np.testing.assert_allclose(xab @ xbc, xac, atol=1e-12)


def test_grasp_geometry_measures_relative_pose(rng):
    load, t, rec = _swung(rng, 3, 50)
    g = grasp_geometry(rec)
    r1 = load.sensor_rotations[0].as_matrix()
    for i in range(3):
        ri = load.sensor_rotations[i].as_matrix()
        np.testing.assert_allclose(g.rotations[i], r1.T @ ri, atol=1e-9)
        np.testing.assert_allclose(
            g.positions[i], r1.T @ (load.sensor_positions[i] - load.sensor_positions[0]),
            atol=1e-9)
    assert g.slips() == []


def test_grasp_slip_is_reported(rng):
    load, t, rec = _swung(rng, 2, 100)
    s2 = rec.sensors[1]
    moved = s2.position + np.linspace(0, 0.05, t.size)[:, None] * np.array([1.0, 0, 0])
    from dataclasses import replace

    rec = replace(rec, sensors=(rec.sensors[0], replace(s2, position=moved)))
    msgs = grasp_geometry(rec).slips()
    assert len(msgs) == 1 and "arm2" in msgs[0] and "arm1" in msgs[0]


def test_savitzky_golay_derivative_matches_analytic():
    t = np.arange(0, 10, 0.001)
    x = np.column_stack([np.sin(2 * np.pi * t / 3), np.cos(np.pi * t)])
    dx = np.column_stack([2 * np.pi / 3 * np.cos(2 * np.pi * t / 3), -np.pi * np.sin(np.pi * t)])
    d = derivative(t, x, DerivativeSettings())
    np.testing.assert_allclose(d[100:-100], dx[100:-100], atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), half=st.integers(0, 30), order=st.integers(0, 8),
       extra=st.integers(0, 200), dt=st.floats(1e-4, 10.0))
def test_savgol_derivative_is_scipys_filter(seed, half, order, extra, dt):
    # the operator built in frames against scipy.signal's savgol_filter (mode='interp'), the
    # reference it replaces only because scipy.signal is slow to import
    from scipy.signal import savgol_filter

    window = 2 * half + 1
    order = min(order, window - 1)
    if window <= order or window < 1:
        return
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(window + extra, 3)).cumsum(axis=0)
    want = savgol_filter(x, window, order, deriv=1, delta=dt, axis=0, mode="interp")
    got = savgol_derivative(x, window, order, dt)
    # scipy builds its coefficients from unscaled positions: for wide windows of high order
    # they are off by up to ~1e-9 (relative; test_savgol_derivative_matrix_is_exact_rationally
    # checks ours to 1e-13 against exact fractions), hence the tolerance
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-7 * np.max(np.abs(x)) / dt + 1e-300)


def _exact_savgol_rows(window: int, order: int) -> np.ndarray:
    """The derivative operator in exact rational arithmetic: ``V' (VᵀV)⁻¹ Vᵀ`` on the
    positions ``j − h`` (Gauss–Jordan on fractions), as floats."""
    from fractions import Fraction

    h = window // 2
    v = [[Fraction(j - h) ** k for k in range(order + 1)] for j in range(window)]
    n = order + 1
    g = [[sum(r[a] * r[b] for r in v) for b in range(n)] + [Fraction(int(a == c))
         for c in range(n)] for a in range(n)]
    for c in range(n):  # g ← [I | (VᵀV)⁻¹]
        piv = next(r for r in range(c, n) if g[r][c] != 0)
        g[c], g[piv] = g[piv], g[c]
        g[c] = [x / g[c][c] for x in g[c]]
        for r in range(n):
            if r != c and g[r][c] != 0:
                g[r] = [a - g[r][c] * b for a, b in zip(g[r], g[c], strict=True)]
    inv = [row[n:] for row in g]
    coef = [[sum(inv[a][k] * v[j][k] for k in range(n)) for j in range(window)]
            for a in range(n)]  # (VᵀV)⁻¹ Vᵀ
    rows = [[sum(k * Fraction(i - h) ** (k - 1) * coef[k][j] for k in range(1, n))
             for j in range(window)] for i in range(window)]
    return np.array([[float(x) for x in r] for r in rows])


@pytest.mark.parametrize(("window", "order"), [(5, 2), (21, 3), (57, 5), (61, 8)])
def test_savgol_derivative_matrix_is_exact_rationally(window, order):
    want = _exact_savgol_rows(window, order)
    got = savgol_derivative_matrix(window, order)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())


def test_savgol_derivative_matrix_is_exact_on_polynomials():
    # every row differentiates a polynomial of the filter's order exactly, at its own sample
    m = savgol_derivative_matrix(11, 3)
    j = np.arange(11.0)
    np.testing.assert_allclose(m @ (2 - j + 0.5 * j**2 - 0.1 * j**3),
                               -1 + j - 0.3 * j**2, atol=1e-10)


def test_reference_kinematics_rotates_into_sensor_axes(rng):
    # against the composition the other way round: Rotation.apply of the inverse rotations
    load, t, rec = _swung(rng, 2, 200)
    kin = reference_kinematics(rec)
    ref = rec.reference_stream
    inv = ref.rotation.inv()
    np.testing.assert_allclose(kin.acceleration, inv.apply(ref.linear_acceleration), atol=1e-12)
    np.testing.assert_allclose(kin.angular_velocity, inv.apply(ref.angular_velocity),
                               atol=1e-12)
    np.testing.assert_allclose(kin.angular_acceleration, inv.apply(ref.angular_acceleration),
                               atol=1e-12)
    np.testing.assert_allclose(kin.gravity, inv.apply(np.tile(rec.gravity, (t.size, 1))),
                               atol=1e-12)


def test_derivative_handles_jittered_stamps(rng):
    t = np.arange(0, 10, 0.01) + rng.uniform(-2e-3, 2e-3, size=1000)
    t.sort()
    x = np.sin(t)[:, None]
    d = derivative(t, x, DerivativeSettings(window=0.1))
    np.testing.assert_allclose(d[20:-20, 0], np.cos(t[20:-20]), atol=2e-3)


def test_derivative_grid_stays_bounded_across_a_huge_gap():
    # 2,000 samples at 1 kHz, then a gap of 10⁶ s: a grid at the median step would hold 10⁹
    # points; the bounded grid holds at most 4·T and a linear signal still differentiates
    # exactly (interpolating a line is exact)
    t = np.r_[np.arange(1000) * 1e-3, 1e6 + np.arange(1000) * 1e-3]
    x = np.column_stack([3.0 * t - 1.0, -0.5 * t])
    d = derivative(t, x, DerivativeSettings(window=0.05))
    np.testing.assert_allclose(d, np.tile([3.0, -0.5], (t.size, 1)), rtol=1e-6)


def test_derivative_noise_falls_with_window(rng):
    t = np.arange(0, 20, 0.001)
    x = rng.normal(scale=0.01, size=(t.size, 1))
    short = derivative(t, x, DerivativeSettings(window=0.02)).std()
    long = derivative(t, x, DerivativeSettings(window=0.08)).std()
    # noise of an SG derivative falls as window^(-3/2): a 4x window gives 8x less noise
    assert 5 < short / long < 11


def test_grasp_deviations_are_the_angles_and_distances_from_the_mean(rng):
    """A sensor that turns and slides in its grasp: the largest angle and distance from the
    mean relative pose, against scipy's composition of the rotations sample by sample."""
    load, t, rec = _swung(rng, 2, 80)
    s1, s2 = rec.sensors
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    turn = Rotation.from_rotvec(np.linspace(-0.01, 0.03, t.size)[:, None] * axis)
    from dataclasses import replace

    s2 = replace(s2, rotation=s2.rotation * turn,
                 position=s2.position + np.linspace(0, 0.004, t.size)[:, None] * axis)
    rec = replace(rec, sensors=(s1, s2))
    g = grasp_geometry(rec)
    rel = s1.rotation.inv() * s2.rotation
    pos = s1.rotation.apply(s2.position - s1.position, inverse=True)
    np.testing.assert_allclose(g.positions[1], pos.mean(axis=0), atol=1e-12)
    angles = (Rotation.from_matrix(g.rotations[1]).inv() * rel).magnitude()
    assert g.max_angle_deviation[1] == pytest.approx(angles.max(), rel=1e-6)
    assert g.max_position_deviation[1] == pytest.approx(
        np.linalg.norm(pos - pos.mean(axis=0), axis=1).max(), rel=1e-9)
    # the chordal mean: the rotation nearest the mean matrix, by scipy's own mean
    np.testing.assert_allclose(g.rotations[1], rel.mean().as_matrix(), atol=1e-9)


def _read_only(rec):
    """``rec`` with every array of its streams read-only, as pandas' blocks of a large CSV
    and ``numpy.frombuffer`` of decoded messages are."""
    from dataclasses import fields, replace

    sensors = []
    for s in rec.sensors:
        kw = {}
        for f in fields(s):
            v = getattr(s, f.name)
            if isinstance(v, np.ndarray):
                v = v.copy()
                v.flags.writeable = False
                kw[f.name] = v
        sensors.append(replace(s, **kw))
    return replace(rec, sensors=tuple(sensors))


def test_rotate_takes_read_only_vectors(rng):
    """frames.rotate is Rotation.apply, also for the read-only arrays that scipy refuses."""
    rot = Rotation.from_rotvec(rng.normal(size=(50, 3)))
    v = rng.normal(size=(50, 3))
    frozen = v.copy()
    frozen.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        rot.apply(frozen)  # what the helper is for; if scipy lifts this, the helper may go
    for inverse in (False, True):
        np.testing.assert_array_equal(rotate(rot, frozen, inverse=inverse),
                                      rot.apply(v, inverse=inverse))
    np.testing.assert_array_equal(rotate(rot, [0.0, 0.0, -9.81]), rot.apply([0.0, 0.0, -9.81]))


@pytest.mark.parametrize("rotations", [None, 1, 40])
@pytest.mark.parametrize("vectors", [None, 1, 40])
def test_rotate_agrees_with_scipy_apply(rng, rotations, vectors):
    """One or N rotations (or their matrices) on one or N vectors, as Rotation.apply."""
    rot = Rotation.from_rotvec(rng.normal(size=3 if rotations is None else (rotations, 3)))
    v = rng.normal(size=3 if vectors is None else (vectors, 3))
    for inverse in (False, True):
        want = rot.apply(v, inverse=inverse)
        for rotation in (rot, rot.as_matrix()):
            got = rotate(rotation, v, inverse=inverse)
            assert got.shape == want.shape
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    if rotations == vectors == 40:
        with pytest.raises(ValueError):
            rotate(rot, v[:-1])


@pytest.mark.parametrize("n", [1, 7, 1000])
def test_blocked_inverse_rotation_is_rotate_bit_for_bit(rng, n):
    """reference_kinematics' products of a block are rotate(m, v, inverse=True), to the bit
    (the same sums, in the same order), for series of vectors and for one vector."""
    m = Rotation.from_rotvec(rng.normal(size=(n, 3))).as_matrix()
    m[: n // 2] *= rng.uniform(0.5, 2.0, size=(n // 2, 3, 3))  # any matrices, not only rotations
    scratch = np.empty(n)
    for v in (rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-8, 8, size=(n, 1)),
              np.array([0.0, 0.0, -9.81])):
        out = np.full((n, 3), np.nan)
        _rotate_back_into(m, v, out, scratch)
        np.testing.assert_array_equal(out, rotate(m, v, inverse=True))


def test_reference_kinematics_of_read_only_columns(rng):
    """A recording whose columns are read-only views gives the same kinematics."""
    load, t, rec = _swung(rng, 2, 200)
    kin, frozen = reference_kinematics(rec), reference_kinematics(_read_only(rec))
    for name in ("acceleration", "angular_velocity", "angular_acceleration", "gravity"):
        np.testing.assert_array_equal(getattr(frozen, name), getattr(kin, name))
