"""The constrained multi-body dynamics, checked against independent physics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from loadid_cli.frames import skew
from loadid_cli.simulate.control import desired_motion
from loadid_cli.simulate.dynamics import (
    BodyState,
    ConstrainedDynamics,
    MultiBody,
    cross,
    orthonormalize,
)
from loadid_cli.simulate.scenario import MotionSpec, Sine

finite = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(arrays(float, (4, 3), elements=finite), arrays(float, (4, 3), elements=finite))
def test_cross_and_skew_match_numpy(a, b):
    np.testing.assert_allclose(cross(a, b), np.cross(a, b), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(cross(a[0], b), np.cross(a[0], b), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(skew(a) @ b[..., None], np.cross(a, b)[..., None],
                               rtol=1e-12, atol=1e-9)


def test_orthonormalize_is_the_nearest_rotation(rng):
    rot = Rotation.random(5, random_state=3).as_matrix()
    noisy = rot + 1e-6 * rng.normal(size=rot.shape)
    out = orthonormalize(noisy)
    np.testing.assert_allclose(out @ out.transpose(0, 2, 1), np.broadcast_to(np.eye(3), out.shape),
                               atol=1e-14)
    np.testing.assert_allclose(out, rot, atol=1e-5)


def _system(rng, n_arms=3, gravity=(0.0, 0.0, -9.81), baumgarte=0.0, isotropic=False):
    a = rng.normal(size=(3, 3))
    q, _ = np.linalg.qr(a)
    inertia = q @ np.diag([0.3, 0.4, 0.5]) @ q.T
    body = MultiBody(
        mass=2.5,
        inertia=inertia,
        grasp_positions=rng.normal(scale=0.4, size=(n_arms, 3)),
        grasp_rotations=Rotation.random(n_arms, random_state=5).as_matrix(),
        ee_mass=(np.repeat(rng.uniform(0.5, 3.0, size=(n_arms, 1)), 3, axis=1) if isotropic
                 else rng.uniform(0.5, 3.0, size=(n_arms, 3))),
        ee_inertia=rng.uniform(0.01, 0.1, size=(n_arms, 3)),
        gravity=np.asarray(gravity, dtype=float),
        baumgarte=baumgarte,
    )
    r0 = Rotation.random(random_state=9).as_matrix()
    p0 = rng.normal(size=3)
    v0, w0 = rng.normal(size=3), rng.normal(size=3)
    r = body.grasp_positions @ r0.T
    p = np.vstack([p0, p0 + r])
    rot = np.concatenate([r0[None], r0 @ body.grasp_rotations])
    v = np.vstack([v0, v0 + np.cross(w0, r)])
    w = np.tile(w0, (n_arms + 1, 1))
    return body, BodyState(p=p, R=rot, v=v, w=w)


def _world_inertias(body, state):
    rot = state.R
    j = [rot[0] @ body.inertia @ rot[0].T]
    j += [rot[i + 1] @ np.diag(body.ee_inertia[i]) @ rot[i + 1].T for i in range(body.n_arms)]
    m = [body.mass * np.eye(3)]
    m += [rot[i + 1] @ np.diag(body.ee_mass[i]) @ rot[i + 1].T for i in range(body.n_arms)]
    return m, j


def test_accelerations_satisfy_the_constraints_and_the_momentum_balance(rng):
    body, state = _system(rng)
    control = rng.normal(scale=5.0, size=(body.n_arms, 6))
    ev = ConstrainedDynamics(body).evaluate(state, control)
    a, dw = ev.linear_acceleration, ev.angular_acceleration
    # rigid grasp: (2.26) for every arm
    r = state.p[1:] - state.p[0]
    w0 = state.w[0]
    np.testing.assert_allclose(a[1:], a[0] + np.cross(dw[0], r) + np.cross(w0, np.cross(w0, r)),
                               atol=1e-9)
    np.testing.assert_allclose(dw[1:], np.broadcast_to(dw[0], dw[1:].shape), atol=1e-9)
    # the interaction wrenches are internal: total momentum changes by the applied wrenches
    m, j = _world_inertias(body, state)
    force = sum(mb @ ab for mb, ab in zip(m, a, strict=True))
    np.testing.assert_allclose(force, body.mass * body.gravity + control[:, :3].sum(axis=0),
                               atol=1e-9)
    moment = sum(np.cross(pb, mb @ ab) + jb @ db + np.cross(wb, jb @ wb)
                 for pb, mb, ab, jb, db, wb in zip(state.p, m, a, j, dw, state.w, strict=True))
    applied = (np.cross(state.p[0], body.mass * body.gravity)
               + sum(np.cross(p, u[:3]) + u[3:] for p, u in zip(state.p[1:], control,
                                                                 strict=True)))
    np.testing.assert_allclose(moment, applied, atol=1e-8)
    # the load obeys Newton–Euler with the wrenches that the arms apply to it
    f_load = ev.load_wrench[:, :3].sum(axis=0) + body.mass * body.gravity
    np.testing.assert_allclose(body.mass * a[0], f_load, atol=1e-9)
    n_load = sum(np.cross(ri, h[:3]) + h[3:] for ri, h in zip(r, ev.load_wrench, strict=True))
    np.testing.assert_allclose(j[0] @ dw[0] + np.cross(w0, j[0] @ w0), n_load, atol=1e-9)


def test_wrenches_equal_the_projection_formula_of_the_report(rng):
    """(2.34): h = M^½ (A M^-½)⁺ (b − A M⁻¹ h^Σ), built here from scratch."""
    from scipy.linalg import block_diag, sqrtm

    body, state = _system(rng, n_arms=2)
    control = rng.normal(size=(2, 6))
    ev = ConstrainedDynamics(body).evaluate(state, control)
    m, j = _world_inertias(body, state)
    mm = block_diag(*[block_diag(mb, jb) for mb, jb in zip(m, j, strict=True)])
    n = body.n_arms
    amat = np.zeros((6 * n, 6 * (n + 1)))
    b = np.zeros(6 * n)
    w0 = state.w[0]
    for i in range(n):
        r = state.p[i + 1] - state.p[0]
        amat[6 * i:6 * i + 3, 0:3] = -np.eye(3)
        amat[6 * i:6 * i + 3, 3:6] = skew(r)
        amat[6 * i + 3:6 * i + 6, 3:6] = -np.eye(3)
        amat[6 * i:6 * i + 6, 6 * (i + 1):6 * (i + 2)] = np.eye(6)
        b[6 * i:6 * i + 3] = np.cross(w0, np.cross(w0, r))
    hs = np.concatenate([body.mass * body.gravity, -np.cross(w0, j[0] @ w0)]
                        + [np.concatenate([u[:3], u[3:] - np.cross(wb, jb @ wb)])
                           for u, wb, jb in zip(control, state.w[1:], j[1:], strict=True)])
    half = np.real(sqrtm(mm))
    p = half @ np.linalg.pinv(amat @ np.linalg.inv(half))
    h = p @ (b - amat @ np.linalg.solve(mm, hs))
    # h on the end-effectors is the opposite of what they apply to the load
    np.testing.assert_allclose(-h[6:].reshape(n, 6), ev.load_wrench, rtol=1e-7, atol=1e-8)


def _free_motion(body, state, dt, t_end):
    dyn = ConstrainedDynamics(body)
    zero = np.zeros((body.n_arms, 6))
    for _ in range(int(round(t_end / dt))):
        state = dyn.rk4_step(state, zero, dt)
    return state


@pytest.mark.slow
def test_free_tumbling_conserves_energy_and_momentum(rng):
    # a translational mass is a point mass: isotropic (an anisotropic apparent mass of an
    # impedance controller is allowed, but does not conserve energy as it turns)
    body, state = _system(rng, gravity=(0.0, 0.0, 0.0), baumgarte=50.0, isotropic=True)

    def invariants(s):
        m, j = _world_inertias(body, s)
        energy = sum(0.5 * v @ mb @ v + 0.5 * w @ jb @ w
                     for v, w, mb, jb in zip(s.v, s.w, m, j, strict=True))
        momentum = sum(mb @ v for mb, v in zip(m, s.v, strict=True))
        angular = sum(np.cross(p, mb @ v) + jb @ w
                      for p, v, w, mb, jb in zip(s.p, s.v, s.w, m, j, strict=True))
        return energy, momentum, angular

    e0, p0, l0 = invariants(state)
    end = _free_motion(body, state, 1e-3, 1.0)
    e1, p1, l1 = invariants(end)
    assert abs(e1 - e0) < 1e-8 * e0
    np.testing.assert_allclose(p1, p0, atol=1e-8 * np.linalg.norm(p0))
    np.testing.assert_allclose(l1, l0, atol=1e-8 * np.linalg.norm(l0))
    # the grasps stay rigid
    ev = ConstrainedDynamics(body).evaluate(end, np.zeros((body.n_arms, 6)))
    assert ev.position_error.max() < 1e-9 and ev.angle_error.max() < 1e-9


@pytest.mark.slow
def test_plant_integrator_is_fourth_order(rng):
    body, state = _system(rng, n_arms=2, baumgarte=0.0)
    ref = _free_motion(body, state, 1.25e-3 / 4, 0.5)
    errs = [np.linalg.norm(_free_motion(body, state, dt, 0.5).w - ref.w)
            for dt in (1e-2, 5e-3)]
    order = np.log2(errs[0] / errs[1])
    assert 3.5 < order < 4.5


def test_desired_rotation_is_fourth_order_and_exact_for_constant_rate():
    w = np.array([0.3, -0.7, 1.1])
    motion = MotionSpec(start=0.0, point=np.zeros(3),
                        linear=(Sine(), Sine(), Sine()),
                        angular=tuple(Sine(amplitude=1.0, period=1e12, phase=np.pi / 2)
                                      for _ in range(3)))
    del w
    t = np.linspace(0.0, 2.0, 201)
    d = desired_motion(motion, t, np.zeros(3), np.eye(3))
    exact = Rotation.from_rotvec(np.outer(t, [1.0, 1.0, 1.0])).as_matrix()
    np.testing.assert_allclose(d.rotation, exact, atol=1e-9)
    # sinusoidal rates: the error falls by 2⁴ when the step halves
    motion = MotionSpec(start=0.0, point=np.zeros(3), linear=(Sine(), Sine(), Sine()),
                        angular=(Sine(1.0, 5.0), Sine(1.0, 3.0), Sine(1.0, 2.0)))
    fine = desired_motion(motion, np.linspace(0.0, 3.0, 24001), np.zeros(3), np.eye(3))
    errs = []
    for n in (151, 301):
        d = desired_motion(motion, np.linspace(0.0, 3.0, n), np.zeros(3), np.eye(3))
        errs.append(np.linalg.norm(d.rotation[-1] - fine.rotation[-1]))
    assert 3.5 < np.log2(errs[0] / errs[1]) < 4.5


@pytest.mark.parametrize("alpha", [20.0, 80.0])
def test_baumgarte_pulls_a_violated_grasp_back(rng, alpha):
    body, state = _system(rng, n_arms=2, gravity=(0.0, 0.0, 0.0), baumgarte=alpha)
    state.p[1] += 1e-4  # a 0.1 mm violation
    end = _free_motion(body, state, 1e-3, 0.2)
    ev = ConstrainedDynamics(body).evaluate(end, np.zeros((2, 6)))
    # critically damped decay (1 + αt) e^{-αt} of the initial error, within a factor 2
    assert ev.position_error.max() < 2 * 1e-4 * (1 + alpha * 0.2) * np.exp(-alpha * 0.2)
