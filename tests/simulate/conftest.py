"""Short simulated runs shared by the simulator tests (each costs a few seconds)."""

from __future__ import annotations

import copy
import tomllib

import pytest

from loadid_cli.simulate.engine import simulate
from loadid_cli.simulate.scenario import preset_path, scenario_from_dict


def preset_dict(name: str = "thesis-sim") -> dict:
    with open(preset_path(name), "rb") as fh:
        return tomllib.load(fh)


def scenario(name: str = "thesis-sim", **changes):
    """A preset with ``section__key=value`` (or top-level ``key=value``) changes."""
    raw = copy.deepcopy(preset_dict(name))
    for key, value in changes.items():
        if "__" in key:
            section, sub = key.split("__", 1)
            raw.setdefault(section, {})[sub] = value
        else:
            raw[key] = value
    return scenario_from_dict(raw, source=f"<{name}>")


@pytest.fixture(scope="session")
def run_adaptive():
    """thesis-sim, 3 s, estimator on from 20 % off nominal parameters."""
    return simulate(scenario(duration=3.0))


@pytest.fixture(scope="session")
def run_fixed():
    """thesis-sim, 3 s, estimator off with 20 % off nominal parameters (figure 2.6 right)."""
    return simulate(scenario(duration=3.0, control__estimator=False))


@pytest.fixture(scope="session")
def run_exact():
    """thesis-sim, 1 s, estimator off with the true parameters and noise-free sensors."""
    raw = copy.deepcopy(preset_dict())
    raw["duration"] = 1.0
    raw["control"]["estimator"] = False
    raw["control"]["nominal_error"] = 0.0
    raw["arm_defaults"]["noise_variance"] = 0.0
    raw["arm_defaults"]["offset"] = 0.0
    return simulate(scenario_from_dict(raw, source="<exact>"))
