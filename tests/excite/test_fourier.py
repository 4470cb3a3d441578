"""Kinematics of the Fourier motions against finite differences of scipy rotations."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from loadid_cli.excite.fourier import FourierMotion, constraint_basis


def _motion(rng, harmonics=4, scale=0.5, period=6.0):
    z = constraint_basis(harmonics)
    coef = np.vstack([z @ rng.standard_normal(z.shape[1]) * scale for _ in range(6)])
    r0 = Rotation.from_rotvec(rng.standard_normal(3)).as_matrix()
    return FourierMotion(period, harmonics, coef, rng.standard_normal(3), r0)


def test_rest_at_both_ends(rng):
    m = _motion(rng)
    s = m.evaluate(np.array([0.0, m.period, 3 * m.period]))
    for v in (s.velocity, s.acceleration, s.angular_velocity, s.angular_acceleration,
              s.rotvec, s.displacement):
        assert np.max(np.abs(v)) < 1e-12
    assert np.allclose(s.rotation, m.rotation0, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), t=st.floats(0.0, 6.0), scale=st.floats(0.01, 1.0))
def test_twist_is_the_derivative_of_the_pose(seed, t, scale):
    m = _motion(np.random.default_rng(seed), scale=scale)
    h = 1e-5
    s = m.evaluate(np.array([t - h, t, t + h]))
    # ω from Ṙ Rᵀ = S(ω), by central differences of the rotation matrices
    dr = (s.rotation[2] - s.rotation[0]) / (2 * h) @ s.rotation[1].T
    w_fd = np.array([dr[2, 1], dr[0, 2], dr[1, 0]])
    tol = 1e-6 * (1 + np.abs(s.angular_velocity[1]).max())
    assert np.allclose(w_fd, s.angular_velocity[1], atol=tol)
    dw_fd = (s.angular_velocity[2] - s.angular_velocity[0]) / (2 * h)
    assert np.allclose(dw_fd, s.angular_acceleration[1],
                       atol=1e-5 * (1 + np.abs(dw_fd).max()))
    v_fd = (s.position[2] - s.position[0]) / (2 * h)
    assert np.allclose(v_fd, s.velocity[1], atol=1e-6 * (1 + np.abs(v_fd).max()))
    a_fd = (s.velocity[2] - s.velocity[0]) / (2 * h)
    assert np.allclose(a_fd, s.acceleration[1], atol=1e-5 * (1 + np.abs(a_fd).max()))


def test_attached_frame_is_rigid(rng):
    m = _motion(rng)
    off = np.array([0.3, -0.2, 0.1])
    rot = Rotation.from_rotvec([0.0, 0.0, np.pi]).as_matrix()
    t = np.linspace(0.0, m.period, 7)
    s = m.evaluate(t)
    p = s.point(off, rot)
    h = 1e-5
    sp, sm = m.evaluate(t + h).point(off, rot), m.evaluate(t - h).point(off, rot)
    assert np.allclose((sp.position - sm.position) / (2 * h), p.velocity, atol=1e-6)
    assert np.allclose((sp.velocity - sm.velocity) / (2 * h), p.acceleration, atol=1e-5)
    assert np.allclose(np.linalg.norm(p.position - s.position, axis=1), np.linalg.norm(off))
    assert np.allclose(p.rotation, s.rotation @ rot)
