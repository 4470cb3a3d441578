"""A plan followed by the simulator, then estimated: achieved against predicted precision."""

from __future__ import annotations

import numpy as np
import pytest

from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.excite import Limits, arm_motions, design, plan_times, setup_from_scenario
from loadid_cli.excite.output import write_plan
from loadid_cli.simulate.engine import simulate
from loadid_cli.simulate.scenario import load_scenario


@pytest.mark.slow
def test_simulated_plan_gives_the_predicted_standard_errors(tmp_path):
    sc = load_scenario("thesis-sim")
    setup = setup_from_scenario(sc, kind="net", offsets=True)
    limits = Limits(angle=np.deg2rad(30.0), omega=1.0, alpha=3.0, displacement=0.05,
                    velocity=0.1, acceleration=0.5)
    plan = design(setup, limits, duration=4.0, period=4.0, harmonics=3, starts=1, seed=0,
                  maxiter=40, grid=48)
    t = plan_times(plan.duration, sc.output.rate)
    traj = plan.motion.evaluate(t)
    write_plan(tmp_path, traj, arm_motions(setup, traj), {"note": "test"})
    run = simulate(load_scenario("thesis-sim", trajectory=tmp_path / "trajectory.csv",
                                 nominal_error=0.0, estimator=False))
    est = BatchLeastSquares().fit(make_problem(run.recording, model="net", offsets=True))
    assert est.unobservable == ()
    ratio = est.std / plan.prediction.std
    assert np.all((ratio > 0.7) & (ratio < 1.3)), ratio
    truth = run.truth.to_dict()["theta"]
    z = (est.theta - np.array([truth[n] for n in est.parameter_names])) / est.std
    assert np.max(np.abs(z)) < 4.5  # 16 parameters: |z| > 4.5 has odds below 1e-4
