"""The optimiser: limits on a dense grid, determinism, rest at the ends, better than the preset."""

from __future__ import annotations

import numpy as np
import pytest

from loadid_cli.excite import (
    ExcitationError,
    Limits,
    design,
    motion_kinematics,
    plan_times,
    predict,
    scenario_motion,
)


def test_every_limit_holds_on_a_dense_grid(small_plan):
    lim = small_plan.limits
    m = small_plan.motion
    # 50 000 points over the experiment, independent of the optimiser's grids
    s = m.evaluate(np.linspace(0.0, small_plan.duration, 50_001))
    assert np.all(np.abs(s.rotvec) <= lim.angle * (1 + 1e-9))
    assert np.all(np.abs(s.displacement) <= lim.displacement * (1 + 1e-9))
    assert np.linalg.norm(s.angular_velocity, axis=1).max() <= lim.omega * (1 + 1e-9)
    assert np.linalg.norm(s.angular_acceleration, axis=1).max() <= lim.alpha * (1 + 1e-9)
    assert np.linalg.norm(s.velocity, axis=1).max() <= lim.velocity * (1 + 1e-9)
    assert np.linalg.norm(s.acceleration, axis=1).max() <= lim.acceleration * (1 + 1e-9)
    # and the plan uses them: some limit is active
    assert max(small_plan.usage.values()) > 0.9


@pytest.mark.slow
def test_same_seed_same_plan(experiment, small_plan):
    _, setup, limits = experiment
    again = design(setup, limits, duration=20.0, period=10.0, harmonics=3, starts=1, seed=3,
                   maxiter=40, grid=48)
    assert np.array_equal(again.motion.coefficients, small_plan.motion.coefficients)
    other = design(setup, limits, duration=20.0, period=10.0, harmonics=3, starts=1, seed=4,
                   maxiter=40, grid=48)
    assert not np.array_equal(other.motion.coefficients, small_plan.motion.coefficients)


def test_starts_and_ends_at_rest(small_plan):
    s = small_plan.motion.evaluate(np.array([0.0, small_plan.duration]))
    for v in (s.velocity, s.acceleration, s.angular_velocity, s.angular_acceleration):
        assert np.abs(v).max() < 1e-12


def test_plan_beats_the_preset_motion_on_inertia(experiment, small_plan):
    sc, setup, _ = experiment
    ref = scenario_motion(sc, setup.rate)
    # the same duration as the plan: the preset's first 20 s are static, so take 50-70 s
    keep = (ref.t >= 50.0) & (ref.t <= 70.0)
    from dataclasses import replace

    seg = replace(ref, **{k: getattr(ref, k)[keep] for k in
                          ("t", "position", "rotation", "velocity", "acceleration",
                           "angular_velocity", "angular_acceleration", "rotvec")})
    ref_pred = predict(setup, motion_kinematics(seg, setup.gravity))
    plan_pred = small_plan.prediction
    assert plan_pred.n_samples == ref_pred.n_samples
    assert plan_pred.worst_inertia_std < 0.5 * ref_pred.worst_inertia_std
    assert plan_pred.worst_relative_std < ref_pred.worst_relative_std


def test_prediction_is_for_the_plan_samples(experiment, small_plan):
    _, setup, _ = experiment
    t = plan_times(small_plan.duration, setup.rate)
    pred = predict(setup, motion_kinematics(small_plan.motion.evaluate(t), setup.gravity))
    assert np.allclose(pred.std, small_plan.prediction.std)


@pytest.mark.parametrize("kw, match", [
    ({"duration": 25.0, "period": 10.0}, "whole number of base periods"),
    ({"criterion": "best"}, "criterion must be one of"),
    ({"harmonics": 1}, "harmonics must be at least 2"),
])
def test_bad_design_options(experiment, kw, match):
    _, setup, limits = experiment
    args = {"duration": 20.0, "period": 10.0, "harmonics": 3, "starts": 1, "maxiter": 2}
    args.update(kw)
    with pytest.raises(ExcitationError, match=match):
        design(setup, limits, **args)


def test_bad_limits():
    with pytest.raises(ExcitationError, match="nothing can move"):
        Limits(angle=0.0, omega=1.0, alpha=1.0, displacement=0.0, velocity=1.0,
               acceleration=1.0)
    with pytest.raises(ExcitationError, match="limit angle"):
        Limits(angle=[-1.0, 0, 0], omega=1.0, alpha=1.0, displacement=0.0, velocity=1.0,
               acceleration=1.0)


@pytest.mark.slow
@pytest.mark.parametrize("criterion", ["logdet", "O", "sigma-min", "worst-se"])
def test_every_criterion_improves_on_its_start(experiment, criterion):
    _, setup, limits = experiment
    kw = {"duration": 10.0, "period": 10.0, "harmonics": 2, "starts": 1, "seed": 1,
          "grid": 48, "criterion": criterion}
    start = design(setup, limits, maxiter=1, **kw)
    best = design(setup, limits, maxiter=60, **kw)
    if criterion == "worst-se":
        assert best.value < start.value
    else:
        assert best.value > start.value
    assert max(best.usage.values()) <= 1.0
