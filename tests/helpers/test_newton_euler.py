"""The tests' own Newton–Euler generator: its orientation integrates the angular velocity."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.helpers.newton_euler import _left_products, smooth_motion


@pytest.mark.parametrize("n", [0, 1, 2, 63, 64, 65, 64 * 64 + 3])
def test_left_products_are_the_products_in_time_order(rng, n):
    steps = Rotation.from_rotvec(rng.normal(scale=0.3, size=(n, 3)))
    got = Rotation.from_quat(_left_products(steps.as_quat().reshape(n, 4)))
    # the reference: one composition after the other (later step ⊗ the product before it)
    want = np.zeros((n + 1, 4))
    want[0] = (0.0, 0.0, 0.0, 1.0)
    acc = Rotation.identity()
    for k in range(n):
        acc = steps[k] * acc
        want[k + 1] = acc.as_quat()
    assert len(got) == n + 1
    assert np.max((Rotation.from_quat(want).inv() * got).magnitude()) < 1e-12


def test_smooth_motion_rotates_at_its_angular_velocity():
    t = np.arange(2001) * 0.002
    rot, w, dw, *_ = smooth_motion(t, amplitude=(0.6, 0.5, 0.4))
    # ω in world axes: R(t+h) ≈ exp(ω h) R(t), by central differences of the samples
    rel = (rot[2:] * rot[:-2].inv()).as_rotvec() / (t[2:] - t[:-2])[:, None]
    np.testing.assert_allclose(rel, w[1:-1], rtol=0, atol=2e-5)
    np.testing.assert_allclose(np.gradient(w, t, axis=0)[1:-1], dw[1:-1], rtol=0, atol=1e-4)
