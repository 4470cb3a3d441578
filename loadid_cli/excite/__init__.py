"""Optimal excitation of a held load: design the motion that makes every parameter observable.

``design`` optimises finite Fourier series of the load frame's orientation and position
(Swevers et al. 1997) against a criterion on the predicted information matrix, within limits
on the angles, displacements, velocities and accelerations; ``predict`` gives the standard
errors that any motion (a plan, a scenario's, a recorded log's) would give.
"""

from __future__ import annotations

from .design import CRITERIA, Plan, dense_check, design, plan_times
from .fourier import FourierMotion, MotionSamples
from .output import TRAJECTORY_COLUMNS, arm_motions, plan_dict, trajectory_csv, write_plan
from .predict import (
    ExcitationError,
    ExcitationSetup,
    InertiaFloor,
    Prediction,
    box_inertia,
    inertia_floors,
    make_setup,
    motion_kinematics,
    predict,
    theta_from_load,
)
from .sources import (
    LIMIT_NAMES,
    Limits,
    recording_motion,
    recording_noise,
    scenario_motion,
    setup_from_recording,
    setup_from_scenario,
)

__all__ = [
    "CRITERIA",
    "LIMIT_NAMES",
    "TRAJECTORY_COLUMNS",
    "ExcitationError",
    "ExcitationSetup",
    "FourierMotion",
    "InertiaFloor",
    "Limits",
    "MotionSamples",
    "Plan",
    "Prediction",
    "arm_motions",
    "box_inertia",
    "dense_check",
    "design",
    "inertia_floors",
    "make_setup",
    "motion_kinematics",
    "plan_dict",
    "plan_times",
    "predict",
    "recording_motion",
    "recording_noise",
    "scenario_motion",
    "setup_from_recording",
    "setup_from_scenario",
    "theta_from_load",
    "trajectory_csv",
    "write_plan",
]
