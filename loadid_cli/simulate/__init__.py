"""Simulator of N arms cooperatively holding one rigid load under adaptive impedance control.

The public names are imported lazily, so that importing one module of this package never
imports the others (``prescribed.py`` is independent of the closed-loop simulator).
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

__all__ = [
    "Scenario",
    "ScenarioError",
    "Overrides",
    "Contact",
    "SCENARIO_PRESETS",
    "EXCITATIONS",
    "load_scenario",
    "with_seed",
    "SimulationResult",
    "SimulationTruth",
    "simulate",
    "simulate_seeds",
    "truth",
    "Trajectory",
    "TRAJECTORY_COLUMNS",
    "read_trajectory",
    "write_log",
    "write_truth",
]

_WHERE = {
    "Scenario": "scenario",
    "ScenarioError": "scenario",
    "Overrides": "scenario",
    "Contact": "scenario",
    "SCENARIO_PRESETS": "scenario",
    "EXCITATIONS": "scenario",
    "load_scenario": "scenario",
    "with_seed": "scenario",
    "SimulationResult": "engine",
    "SimulationTruth": "engine",
    "simulate": "engine",
    "simulate_seeds": "engine",
    "truth": "engine",
    "Trajectory": "trajectory",
    "TRAJECTORY_COLUMNS": "trajectory",
    "read_trajectory": "trajectory",
    "write_log": "output",
    "write_truth": "output",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
