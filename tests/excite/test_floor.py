"""The Cramér–Rao floors of the inertia, the full-covariance prediction, and the optimiser's
criterion against the prediction it stands for."""

from __future__ import annotations

import numpy as np
import pytest

from loadid_cli.excite import Limits, motion_kinematics, plan_times, predict
from loadid_cli.excite.design import _Problem, balanced_basis
from loadid_cli.excite.fourier import FourierMotion
from loadid_cli.excite.predict import ExcitationError, inertia_floors

MOMENTS = ("I_xx", "I_yy", "I_zz")


def _random_motion(setup, limits, rng, harmonics=3, period=10.0):
    """A random rest-to-rest motion scaled into the limits (on a dense grid)."""
    z = balanced_basis(harmonics)
    amp = np.concatenate([limits.angle, limits.displacement])
    coef = amp[:, None] * (rng.standard_normal((6, z.shape[1])) @ z.T)
    m = FourierMotion(period, harmonics, coef, setup.position0, setup.rotation0)
    dense = m.evaluate(np.linspace(0.0, period, 4001))
    s = 0.99 / max(limits.usage(dense).values())
    return FourierMotion(period, harmonics, coef * s, setup.position0, setup.rotation0)


def test_no_motion_within_the_limits_beats_the_floor(experiment, rng):
    _, setup, limits = experiment
    idx = [setup.parameter_names.index(n) for n in MOMENTS]
    t = plan_times(20.0, setup.rate)
    for _ in range(5):
        m = _random_motion(setup, limits, rng)
        assert max(limits.usage(m.evaluate(np.linspace(0, 20, 8001))).values()) <= 1.0
        kin = motion_kinematics(m.evaluate(t), setup.gravity)
        fl = inertia_floors(setup, limits.omega, limits.alpha, t.size)
        for weighting in ("estimator", "full"):
            std = predict(setup, kin, weighting=weighting).std[idx]
            # the Cramér–Rao bound holds for any estimator, each moment alone and the largest
            assert np.all(std >= fl.best), (weighting, std, fl.best)
            assert np.max(std) >= fl.worst_best
        assert np.max(predict(setup, kin).std[idx]) >= fl.worst_estimator


def test_floor_of_one_axis_is_reached_by_a_one_axis_motion(experiment):
    """Rotation about x alone, ω² negligible: the estimator's I_xx with every other
    parameter known is σ_x / √(Σ ω̇ₓ²), which is the floor for a square wave of |ω̇| = α."""
    from loadid_cli.excite.predict import channel_noise_model, information

    _, setup, limits = experiment
    sigma, _ = channel_noise_model(setup)
    period, t = 10.0, plan_times(10.0, setup.rate)
    coef = np.zeros((6, 4))
    coef[0, 1] = 1e-3  # sin(2 w t), rad: ω ≈ 1.3e-3 rad/s, ω² negligible
    coef[0, 0] = -2e-3  # Σ l A_l = 0: at rest at both ends
    s = FourierMotion(period, 2, coef, setup.position0, setup.rotation0).evaluate(t)
    kin = motion_kinematics(s, setup.gravity)
    info, meat, _ = information(setup, kin)
    j = setup.parameter_names.index("I_xx")
    alone = np.sqrt(meat[j, j]) / info[j, j]
    expect = sigma[3] / np.sqrt(np.sum(kin.angular_acceleration[:, 0] ** 2))
    assert alone == pytest.approx(expect, rel=1e-3)
    rms = np.sqrt(np.mean(np.sum(s.angular_acceleration**2, axis=1)))
    fl = inertia_floors(setup, 0.0, rms, t.size)
    assert fl.estimator[0] == pytest.approx(alone, rel=1e-3)


def test_full_covariance_weighting_is_never_worse(experiment, rng):
    _, setup, limits = experiment
    t = plan_times(10.0, setup.rate)
    kin = motion_kinematics(_random_motion(setup, limits, rng).evaluate(t), setup.gravity)
    est, full = predict(setup, kin), predict(setup, kin, weighting="full")
    # generalised least squares is the best linear unbiased estimator (Gauss–Markov)
    assert np.all(full.std <= est.std * (1 + 1e-9))
    # the net torques carry the other arm's force noise: the gain is real on the inertia
    assert full.std[setup.parameter_names.index("I_xx")] < 0.9 * est.std[
        setup.parameter_names.index("I_xx")]
    with pytest.raises(ExcitationError, match="weighting must be one of"):
        predict(setup, kin, weighting="gls")


def test_optimiser_criterion_is_the_predicted_worst_se(experiment, rng):
    """On a grid at the log's sample times, the smoothed criterion is the prediction's
    worst-se (the sandwich for correlated channels, and the inertia about the com)."""
    _, setup, limits = experiment
    period = 10.0
    grid = int(period * setup.rate)
    prob = _Problem(setup, limits, period, 3, 1.0, "worst-se", grid)
    x = rng.standard_normal(prob.n) * 0.3
    motion = FourierMotion(period, 3, prob.coefficients(x), setup.position0, setup.rotation0)
    t = np.arange(grid) / setup.rate
    pred = predict(setup, motion_kinematics(motion.evaluate(t), setup.gravity))
    soft = float(np.exp(prob._evaluate(x[None, :])[0][0]))
    # a 24-norm over 22 entries is at most 22^(1/24) = 1.14 times their maximum
    assert pred.worst_se <= soft * (1 + 1e-6) <= pred.worst_se * 22 ** (1 / 24) * (1 + 1e-6)


def test_floors_order(experiment):
    _, setup, limits = experiment
    fl = inertia_floors(setup, limits.omega, limits.alpha, 1000)
    # the best weighting is never worse; sharing the budget never helps the largest
    assert np.all(fl.best > 0) and np.all(fl.estimator >= fl.best * (1 - 1e-12))
    assert fl.worst_best >= np.max(fl.best) * (1 - 1e-12)
    assert fl.worst_estimator >= max(fl.worst_best, np.max(fl.estimator)) * (1 - 1e-12)
    # n times the samples: √n lower
    assert inertia_floors(setup, limits.omega, limits.alpha, 4000).worst_best == \
        pytest.approx(fl.worst_best / 2)
    assert isinstance(limits, Limits)
