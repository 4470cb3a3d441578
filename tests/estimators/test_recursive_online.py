"""OnlineRLS: the per-sample square-root information filter against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from loadid_cli.estimators.recursive import OnlineRLS, textbook_rls


def _closed_form(phi, y, lam, theta0, p0):
    """Minimiser of ‖θ − θ₀‖²_{P₀⁻¹} + Σ λ^{T−j} ‖y_j − Φ_j θ‖² by one dense solve."""
    t = phi.shape[0]
    w = lam ** np.arange(t - 1, -1, -1, dtype=float)
    a0 = np.diag(1.0 / p0)
    a = a0 + np.einsum("t,tri,trj->ij", w, phi, phi)
    b = a0 @ theta0 + np.einsum("t,tri,tr->i", w, phi, y)
    return np.linalg.solve(a, b), np.linalg.inv(a)


@pytest.mark.parametrize("lam", [1.0, 0.97])
def test_update_is_the_regularised_weighted_least_squares(rng, lam):
    p, r, t = 5, 3, 300
    phi = rng.normal(size=(t, r, p))
    y = rng.normal(size=(t, r))
    theta0 = rng.normal(size=p)
    p0 = rng.uniform(0.5, 5.0, size=p)
    est = OnlineRLS(p, forgetting=lam, theta0=theta0, p0=p0)
    for k in range(t):
        out = est.update(phi[k], y[k])
    ref, cov = _closed_form(phi, y, lam, theta0, p0)
    np.testing.assert_allclose(out, ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(est.theta, ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(est.covariance, cov, rtol=1e-9, atol=1e-13)
    assert est.n_updates == t


def test_update_many_equals_sequential_updates(rng):
    p, r, t = 4, 2, 120
    phi = rng.normal(size=(t, r, p))
    y = rng.normal(size=(t, r))
    one = OnlineRLS(p, forgetting=0.95, p0=3.0)
    for k in range(t):
        one.update(phi[k], y[k])
    many = OnlineRLS(p, forgetting=0.95, p0=3.0)
    many.update_many(phi[:50], y[:50])
    many.update_many(phi[50:], y[50:])
    np.testing.assert_allclose(many.theta, one.theta, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(many.covariance, one.covariance, rtol=1e-10, atol=1e-14)
    assert many.n_updates == t


def test_diffuse_start_ends_at_ordinary_least_squares(rng):
    p, r, t = 6, 4, 400
    phi = rng.normal(size=(t, r, p)) * np.array([10.0, 1.0, 0.1, 1.0, 3.0, 0.3])
    theta = rng.normal(size=p)
    y = np.einsum("trp,p->tr", phi, theta) + 0.01 * rng.normal(size=(t, r))
    est = OnlineRLS(p, p0=1e12)
    for k in range(t):
        est.update(phi[k], y[k])
    ols = np.linalg.lstsq(phi.reshape(-1, p), y.ravel(), rcond=None)[0]
    np.testing.assert_allclose(est.theta, ols, rtol=1e-9)


def _weak_excitation(rng, t, p=6, r=2):
    """Rows in a 2-d subspace (plus a 1e-6 leak): four directions are barely excited."""
    basis = rng.normal(size=(2, p))
    phi = np.einsum("tra,ap->trp", rng.normal(size=(t, r, 2)), basis)
    phi += 1e-6 * rng.normal(size=phi.shape)
    theta = rng.normal(size=p)
    y = np.einsum("trp,p->tr", phi, theta) + 0.01 * rng.normal(size=(t, r))
    return phi, y, basis, theta


@pytest.mark.parametrize("fast", [False, True], ids=["numpy", "compiled"])
def test_forgetting_with_weak_excitation_stays_spd_and_bounded(rng, fast):
    p0 = 1e2
    phi, y, basis, theta = _weak_excitation(rng, 5000)
    # the textbook covariance form is indefinite after 5 s at 1 kHz with λ = 0.99 …
    with np.errstate(all="ignore"):
        _, cov_tb = textbook_rls(phi, y, forgetting=0.99, p0=p0)
    bad = (not np.all(np.isfinite(cov_tb))) or np.linalg.eigvalsh(
        0.5 * (cov_tb + cov_tb.T))[0] < 0
    assert bad
    # … while the square-root form stays symmetric positive definite and below P₀ (no wind-up)
    est = OnlineRLS(6, forgetting=0.99, p0=p0, fast=_numba_or_skip(fast))
    for k in range(phi.shape[0]):
        est.update(phi[k], y[k])
        if k % 500 == 0:
            cov = est.covariance
            ev = np.linalg.eigvalsh(cov)
            assert ev[0] > 0 and ev[-1] <= p0 * (1 + 1e-9)
            np.testing.assert_array_equal(cov, cov.T)
    # the excited combinations are still estimated
    np.testing.assert_allclose(basis @ est.theta, basis @ theta, rtol=0, atol=0.05)


def _numba_or_skip(fast):
    if fast:
        pytest.importorskip("numba")
    return fast


@pytest.mark.slow
@pytest.mark.parametrize("fast", [False, True], ids=["numpy", "compiled"])
def test_ten_million_steps_stay_spd(rng, fast):
    """10⁷ samples (as blocks, which equal sequential steps) with λ < 1 and rank-1 rows."""
    p, p0, lam = 3, 10.0, 0.999
    direction = np.array([1.0, 2.0, -0.5])
    theta = np.array([0.3, -1.0, 2.0])
    est = OnlineRLS(p, forgetting=lam, p0=p0, fast=_numba_or_skip(fast))
    block = 20_000
    for _ in range(500):
        a = rng.normal(size=(block, 1, 1))
        phi = a * direction[None, None, :]
        y = phi @ theta + 1e-3 * rng.normal(size=(block, 1))
        est.update_many(phi, y)
    assert est.n_updates == 10_000_000
    ev = np.linalg.eigvalsh(est.covariance)
    assert ev[0] > 0 and ev[-1] <= p0 * (1 + 1e-9)
    # the two unexcited directions relaxed to the prior's variance; the excited one is tight
    assert ev[1] > 0.99 * p0 and ev[0] < 1e-2
    assert abs(direction @ est.theta - direction @ theta) < 1e-3


def test_reset_forgets_data_and_keeps_the_estimate(rng):
    est = OnlineRLS(3, p0=2.0)
    for _ in range(50):
        est.update(rng.normal(size=(2, 3)), rng.normal(size=2))
    before = est.theta
    est.reset()
    np.testing.assert_allclose(est.theta, before)
    np.testing.assert_allclose(est.covariance, 2.0 * np.eye(3), rtol=1e-12)
    est.reset(p0=np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(np.diag(est.covariance), [1.0, 2.0, 3.0], rtol=1e-12)


def test_full_prior_covariance(rng):
    a = rng.normal(size=(3, 3))
    p0 = a @ a.T + np.eye(3)
    est = OnlineRLS(3, p0=p0)
    np.testing.assert_allclose(est.covariance, p0, rtol=1e-10)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"forgetting": 0.0}, "forgetting"),
        ({"forgetting": 1.5}, "forgetting"),
        ({"p0": -1.0}, "p0"),
        ({"p0": np.ones(2)}, "p0"),
        ({"p0": -np.eye(3)}, "p0"),
        ({"theta0": np.ones(4)}, "theta0"),
    ],
)
def test_bad_hyperparameters_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OnlineRLS(3, **kwargs)


def test_bad_shapes_are_refused():
    est = OnlineRLS(3)
    with pytest.raises(ValueError, match="phi must be"):
        est.update(np.ones((2, 4)), np.ones(2))
    with pytest.raises(ValueError, match="phi must be"):
        est.update(np.ones((2, 3)), np.ones(3))
    with pytest.raises(ValueError, match="n_parameters"):
        OnlineRLS(0)


@pytest.mark.slow  # a fresh interpreter that loads numba's kernels: seconds
def test_an_unpickled_filter_updates_in_a_new_process():
    """LAPACK's routines are resolved by the first update of a process, also of a filter
    pickled elsewhere (no __init__ in this process)."""
    import json
    import pickle
    import subprocess
    import sys

    rng = np.random.default_rng(3)
    f = OnlineRLS(3, p0=10.0)
    phi, y = rng.normal(size=(4, 3)), rng.normal(size=4)
    f.update(phi, y)
    g = pickle.loads(pickle.dumps(f))
    g.update(phi, y)
    code = ("import json, pickle, sys; f, phi, y = pickle.loads(sys.stdin.buffer.read()); "
            "f.update(phi, y); sys.stdout.write(json.dumps(f.theta.tolist()))")
    out = subprocess.run([sys.executable, "-c", code], input=pickle.dumps((f, phi, y)),
                         capture_output=True, check=True)
    assert json.loads(out.stdout) == g.theta.tolist()
