"""The gradient estimator: a baseline that converges, more slowly than RLS."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.gradient import GradientEstimator
from loadid_cli.estimators.recursive import RecursiveLeastSquares
from tests.helpers.payload_change import euler_motion, generate


@pytest.fixture(scope="module")
def one_arm():
    t = np.arange(10_000) / 500.0
    rec, truth, _ = generate(
        euler_motion(t, rates=(1.5, 1.2, 1.0)), mass=2.0, inertia_com=np.diag([0.3, 0.2, 0.25]),
        sensor_positions=np.array([[0.05, -0.02, 0.15]]),
        sensor_rotations=Rotation.from_euler("xyz", [[0.3, -0.2, 0.5]]),
        noise_std=0.01, rng=np.random.default_rng(3),
    )
    return make_problem(rec, model="single", offsets=False), truth


def test_gradient_converges_and_is_slower_than_rls(one_arm):
    prob, truth = one_arm
    g = GradientEstimator(gain=1.0).replay(prob)
    r = RecursiveLeastSquares().replay(prob)
    m_g, m_r = g.trajectory.column("m"), r.trajectory.column("m")
    err_g = np.abs(m_g - truth["mass"]) / truth["mass"]
    err_r = np.abs(m_r - truth["mass"]) / truth["mass"]
    assert err_g[-1] < 0.02  # it gets there …
    assert np.mean(err_g[: len(err_g) // 4]) > np.mean(err_r[: len(err_r) // 4])  # … later
    d = g.estimate.to_dict()
    assert d["method"] == "gradient"
    assert all(v is None or np.isnan(v) for v in d["theta_std"].values())
    assert g.resets == ()


def test_gradient_fit_leaves_its_initial_estimate_alone(one_arm):
    prob, _ = one_arm
    theta0 = np.full(prob.model.n_parameters, 0.1)
    est = GradientEstimator(gain=0.3, theta0=theta0)
    sub = prob.restrict(0.0, 1.0)
    first = est.fit(sub)
    np.testing.assert_array_equal(theta0, np.full(prob.model.n_parameters, 0.1))
    np.testing.assert_array_equal(first.theta, est.fit(sub).theta)
    assert not np.allclose(first.theta_free, theta0)  # it moved: the test can fail


@pytest.mark.parametrize("kwargs", [{"gain": 0.0}, {"gain": 2.0}, {"every": 0.0},
                                    {"weighting": "x"}, {"threshold": -1.0}])
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(ValueError):
        GradientEstimator(**kwargs)
