"""Standard errors of the derived quantities against a Monte-Carlo propagation."""

from __future__ import annotations

import numpy as np

from loadid_cli.estimators.base import (
    QUANTITY_ROWS,
    _quantity_std,
    inertial_quantities,
    quantities_jacobian,
)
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


def test_a_stack_of_parameter_vectors_gives_each_vectors_quantities(rng):
    """inertial_quantities of a (B, 10) stack equals B separate calls, bit for bit, NaN and
    a zero mass included; the single-vector shapes are those of one row."""
    thetas = rng.normal(size=(6, 10))
    thetas[2, 5] = np.nan
    thetas[4, 0] = 0.0
    stacked = inertial_quantities(thetas)
    for k, th in enumerate(thetas):
        one = inertial_quantities(th)
        for name, value in one.items():
            assert value.shape == stacked[name].shape[1:], name
            np.testing.assert_array_equal(stacked[name][k], value, err_msg=name)
    io = stacked["inertia_origin"][0]
    assert io[0, 1] == io[1, 0] == thetas[0, 5] and io[1, 2] == io[2, 1] == thetas[0, 8]


def test_the_jacobian_of_the_quantities_is_the_analytic_one(rng):
    """∂c/∂(mc) = I₃/m, ∂c/∂m = −c/m, ∂I_o/∂θ[4:10] picks the six entries; a column of an
    unknown parameter is zero."""
    theta = np.r_[2.5, 0.1, -0.2, 0.3, rng.uniform(0.5, 1.0, size=6)]
    m, c = theta[0], theta[1:4] / theta[0]
    jac = quantities_jacobian(theta, 1e-6 * np.maximum(np.abs(theta), 1e-3))
    com = jac[QUANTITY_ROWS["com"]]
    np.testing.assert_allclose(com[:, 1:4], np.eye(3) / m, rtol=1e-8)
    np.testing.assert_allclose(com[:, 0], -c / m, rtol=1e-7)
    io = jac[QUANTITY_ROWS["inertia_origin"]][:, 4:10]
    expected = np.zeros((9, 6))
    for k, (i, j) in enumerate([(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]):
        expected[3 * i + j, k] = expected[3 * j + i, k] = 1.0
    np.testing.assert_allclose(io, expected, atol=1e-9)
    theta[7] = np.nan
    assert np.all(quantities_jacobian(theta, np.full(10, 1e-6))[:, 7] == 0.0)
