"""Standard errors of the derived quantities against a Monte-Carlo propagation."""

from __future__ import annotations

import numpy as np

from loadid_cli.estimators.base import _quantity_std, inertial_quantities
from loadid_cli.models import inertial_vector


def test_principal_moment_errors_match_monte_carlo(rng):
    # a box-like load with distinct principal moments, rotated off the axes
    axes = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    inertia = axes @ np.diag([0.05, 0.09, 0.12]) @ axes.T
    theta = inertial_vector(2.5, np.array([0.03, -0.02, 0.1]), inertia)
    a = rng.normal(size=(10, 10))
    cov = 1e-8 * (a @ a.T + 10 * np.eye(10))
    std = _quantity_std(theta, cov)["principal_moments"]
    draws = rng.multivariate_normal(theta, cov, size=4000)
    moments = np.array([np.linalg.eigvalsh(inertial_quantities(d)["inertia_com"])
                        for d in draws])
    np.testing.assert_allclose(std, moments.std(axis=0), rtol=0.08)


def test_principal_moment_errors_are_nan_when_the_inertia_is_unknown():
    theta = np.array([2.0, 0.1, 0.0, 0.0, np.nan, 0, 0, 1, 0, 1])
    std = _quantity_std(theta, np.eye(10) * 1e-6)["principal_moments"]
    assert np.all(np.isnan(std))
