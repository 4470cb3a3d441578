"""A small excitation problem shared by the tests (thesis-experiment grasp, few harmonics)."""

from __future__ import annotations

import pytest

from loadid_cli.excite import Limits, design, scenario_motion, setup_from_scenario
from loadid_cli.simulate.scenario import load_scenario


@pytest.fixture(scope="session")
def experiment():
    sc = load_scenario("thesis-experiment")
    setup = setup_from_scenario(sc, kind="net", offsets=True, rate=10.0)
    return sc, setup, Limits.reached(scenario_motion(sc, 10.0))


@pytest.fixture(scope="session")
def small_plan(experiment):
    _, setup, limits = experiment
    return design(setup, limits, duration=20.0, period=10.0, harmonics=3, starts=1, seed=3,
                  maxiter=40, grid=48)
