"""The regressors against independent Newton–Euler computations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from loadid_cli.frames import reference_kinematics
from loadid_cli.models import build_model, regressor
from tests.helpers.newton_euler import make_recording, random_load, random_states, truth


def _theta(m, c, ic):
    io = ic + m * (c @ c * np.eye(3) - np.outer(c, c))
    return np.r_[m, m * c, io[0, 0], io[0, 1], io[0, 2], io[1, 1], io[1, 2], io[2, 2]]


@settings(max_examples=100)
@given(st.integers(0, 2**31 - 1))
def test_regressor_matches_newton_euler_at_com(seed):
    rng = np.random.default_rng(seed)
    m = rng.uniform(0.1, 10)
    c = rng.normal(scale=0.5, size=3)
    a = rng.normal(size=(3, 3))
    ic = a @ a.T + 0.1 * np.eye(3)
    p_dd, w, dw, g = rng.normal(size=(4, 3))
    # Newton–Euler written at the centre of mass, then moved to the sensor origin by hand
    a_c = p_dd + np.cross(dw, c) + np.cross(w, np.cross(w, c))
    f = m * (a_c - g)
    n = ic @ dw + np.cross(w, ic @ w) + np.cross(c, f)
    phi = regressor(p_dd[None], w[None], dw[None], g[None])[0]
    np.testing.assert_allclose(phi @ _theta(m, c, ic), np.r_[f, n], rtol=1e-10, atol=1e-10)


def test_regressor_matches_finite_difference_of_momentum(rng):
    """Second formulation: h = d/dt (linear, angular momentum) - gravity, by differences."""
    m, c = 2.0, np.array([0.1, -0.2, 0.05])
    a = rng.normal(size=(3, 3))
    ic = a @ a.T + 0.1 * np.eye(3)
    w0, dw = rng.normal(size=3), rng.normal(size=3)
    v0, acc = rng.normal(size=3), rng.normal(size=3)
    g = np.array([0.0, 0.0, -9.81])
    from scipy.spatial.transform import Rotation

    def momentum(t):
        # body rotating with ω(t) = w0 + dw t, frame aligned with world at t=0
        rot = Rotation.from_rotvec(w0 * t + 0.5 * dw * t**2)
        w = w0 + dw * t
        cw = rot.apply(c)
        v_origin = v0 + acc * t
        vc = v_origin + np.cross(w, cw)
        iw = rot.as_matrix() @ ic @ rot.as_matrix().T
        lin = m * vc
        ang = iw @ w + np.cross(cw, lin)  # about the (moving) origin, corrected below
        return lin, ang, cw, v_origin

    h = 1e-5
    lp, ap, _, _ = momentum(h)
    lm, am, _, _ = momentum(-h)
    l0, a0, cw, vo = momentum(0.0)
    f = (lp - lm) / (2 * h) - m * g
    # moment about a moving point: n = dL_o/dt + v_o × p
    n = (ap - am) / (2 * h) + np.cross(vo, l0) - np.cross(cw, m * g)
    phi = regressor(acc[None], w0[None], dw[None], g[None])[0]
    np.testing.assert_allclose(phi @ _theta(m, c, ic), np.r_[f, n], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("n_sensors", [1, 2, 3])
@pytest.mark.parametrize("offsets", [True, False])
def test_models_reproduce_measurements_exactly(rng, n_sensors, offsets):
    load = random_load(rng, n_sensors)
    t = np.arange(30) * 0.01
    rot0, w, dw, acc = random_states(rng, t)
    off = rng.normal(size=(n_sensors, 6)) if offsets else None
    rec = make_recording(load, t, rot0, w, dw, acc, offsets=off, distribution="pinv")
    kin = reference_kinematics(rec)
    tr = truth(load)
    kinds = ["single"] if n_sensors == 1 else ["stacked", "net"]
    for kind in kinds:
        model = build_model(rec, kind, offsets=offsets)
        phi, y = model.system(rec, kin)
        theta = [tr["theta10"]]
        if offsets:
            if kind == "net":
                xs = model.grasp.transforms
                theta.append(sum(x @ o for x, o in zip(xs, off, strict=True)))
            else:
                theta.append(off.ravel())
        np.testing.assert_allclose(phi @ np.concatenate(theta), y, atol=1e-9)


def test_net_model_is_blind_to_internal_wrenches(rng):
    load = random_load(rng, 3)
    t = np.arange(40) * 0.01
    rot0, w, dw, acc = random_states(rng, t)
    rec = make_recording(load, t, rot0, w, dw, acc, internal_scale=20.0)
    model = build_model(rec, "net", offsets=False)
    phi, y = model.system(rec, reference_kinematics(rec))
    np.testing.assert_allclose(phi @ truth(load)["theta10"], y, atol=1e-9)
    stacked = build_model(rec, "stacked", offsets=False)
    assert np.abs(stacked.internal_wrench(rec)).max() > 1.0


def test_internal_projection_removes_what_the_net_wrench_explains(rng):
    """``I − G₁⁺G₁``: the grasp matrix maps its image to zero (no net wrench), it is a
    projection, and a wrench distributed by ``G₁⁺`` has no internal part."""
    load = random_load(rng, 3)
    t = np.arange(10) * 0.01
    rec = make_recording(load, t, *random_states(rng, t))
    model = build_model(rec, "stacked", offsets=False)
    g, proj = model.grasp.grasp_matrix, model.internal_projection()
    np.testing.assert_allclose(g @ proj, 0.0, atol=1e-12)
    np.testing.assert_allclose(proj @ proj, proj, atol=1e-12)
    np.testing.assert_allclose(proj @ (np.linalg.pinv(g) @ rng.normal(size=6)), 0.0, atol=1e-12)


def test_parameter_names():
    from loadid_cli.types import PARAMETER_NAMES

    assert PARAMETER_NAMES == ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_xz", "I_yy",
                               "I_yz", "I_zz")


@pytest.mark.parametrize("n_sensors", [1, 2, 3])
@pytest.mark.parametrize("offsets", [True, False])
def test_regressor_rows_are_the_explicit_per_sample_products(rng, n_sensors, offsets):
    """``regressor_rows`` (one product on the kinematic basis) against φ of (2.5) per sample,
    ``G₁⁺ φ`` for the stacked model (2.11) and identity blocks for the offsets."""
    load = random_load(rng, n_sensors)
    t = np.arange(25) * 0.01
    rot0, w, dw, acc = random_states(rng, t)
    rec = make_recording(load, t, rot0, w, dw, acc)
    kin = reference_kinematics(rec)
    phi0 = regressor(kin.acceleration, kin.angular_velocity, kin.angular_acceleration,
                     kin.gravity)
    for kind in (["single"] if n_sensors == 1 else ["stacked", "net"]):
        model = build_model(rec, kind, offsets=offsets)
        got = model.regressor_rows(kin, slice(3, 20))
        want = phi0[3:20]
        if kind == "stacked":
            pinv = np.linalg.pinv(model.grasp.grasp_matrix)
            want = np.stack([pinv @ p for p in want])
        if offsets:
            m = model.n_outputs
            eye = np.broadcast_to(np.eye(m), (want.shape[0], m, m))
            want = np.concatenate([want, eye], axis=2)
        assert got.shape == (17, model.n_outputs, model.n_parameters)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * (1 + np.abs(want).max()))


@pytest.mark.parametrize("kind", ["stacked", "net"])
def test_predict_and_whitened_rows_agree_with_the_regressor(rng, kind):
    """``predict`` (no Φ formed) is Φ θ; ``sigma=`` divides Φ's rows, offsets included."""
    load = random_load(rng, 2)
    t = np.arange(20) * 0.01
    rot0, w, dw, acc = random_states(rng, t)
    rec = make_recording(load, t, rot0, w, dw, acc)
    kin = reference_kinematics(rec)
    model = build_model(rec, kind)
    theta = rng.normal(size=model.n_parameters)
    phi = model.regressor_rows(kin)
    np.testing.assert_allclose(model.predict(kin, theta), phi @ theta, rtol=0,
                               atol=1e-12 * np.abs(phi).max() * np.abs(theta).sum())
    sigma = rng.uniform(0.5, 2.0, size=model.n_outputs)
    np.testing.assert_allclose(model.regressor_rows(kin, slice(2, 9), sigma=sigma),
                               phi[2:9] / sigma[None, :, None], rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("n_sensors", [1, 2, 3])
def test_channel_major_measurements_are_the_same_numbers(rng, n_sensors):
    """``channel_major``: each channel contiguous (what the noise estimate reads), the same
    numbers for every model, on a slice and on a gathered index."""
    load = random_load(rng, n_sensors)
    t = np.arange(25) * 0.01
    rot0, w, dw, acc = random_states(rng, t)
    rec = make_recording(load, t, rot0, w, dw, acc, offsets=rng.normal(size=(n_sensors, 6)))
    kinds = ["single"] if n_sensors == 1 else ["stacked", "net"]
    for kind in kinds:
        model = build_model(rec, kind, offsets=True)
        for index in (slice(None), slice(3, 17), np.array([0, 4, 5, 20])):
            rows = model.measurements(rec, index)
            cols = model.measurements(rec, index, channel_major=True)
            np.testing.assert_array_equal(cols, rows)
            if kind != "net":
                assert cols.flags.f_contiguous and cols.shape == rows.shape
