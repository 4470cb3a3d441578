"""The files of a plan: ``trajectory.csv``, one per arm, and ``plan.json``."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .._atomic import write_text_atomic
from .._json import dumps
from .design import Plan
from .fourier import MotionSamples
from .predict import ExcitationSetup, Prediction, inertia_floors

__all__ = ["TRAJECTORY_COLUMNS", "trajectory_csv", "arm_motions", "plan_dict", "write_plan"]

#: Columns of ``trajectory.csv`` (and of ``loadid simulate --trajectory``).
TRAJECTORY_COLUMNS = ("t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz",
                      "wx", "wy", "wz", "ax", "ay", "az", "dwx", "dwy", "dwz")


def trajectory_csv(motion: MotionSamples) -> str:
    """CSV text of a sampled motion: pose (quaternion frame → world), twist, accelerations."""
    q = Rotation.from_matrix(motion.rotation).as_quat()[:, [3, 0, 1, 2]]  # scalar first
    q = q * np.where(q[:, :1] < 0, -1.0, 1.0)  # one hemisphere: no sign flips between rows
    data = np.column_stack([motion.t, motion.position, q, motion.velocity,
                            motion.angular_velocity, motion.acceleration,
                            motion.angular_acceleration])
    buf = io.StringIO()
    buf.write(",".join(TRAJECTORY_COLUMNS) + "\n")
    np.savetxt(buf, data, delimiter=",", fmt="%.10g")
    return buf.getvalue()


def arm_motions(setup: ExcitationSetup, motion: MotionSamples) -> dict[str, MotionSamples]:
    """The motion of every sensor frame, through the grasp's relative poses."""
    grasp = setup.model.grasp
    out = {}
    for name, pos, rot in zip(grasp.names, grasp.positions, grasp.rotations, strict=True):
        out[name] = motion.point(pos, rot)
    return out


def plan_dict(plan: Plan, setup: ExcitationSetup, *, seed: int, rate: float,
              reference: Prediction | None = None, reference_label: str | None = None
              ) -> dict:
    """The content of ``plan.json``."""
    m = plan.motion
    n = m.harmonics
    pred = plan.prediction
    coef = {
        "basis": "q(t) = sum_l A_l sin(l w t) + B_l (cos(l w t) - 1), w = 2 pi / period",
        "rotvec": {"A": m.coefficients[:3, :n], "B": m.coefficients[:3, n:]},
        "displacement": {"A": m.coefficients[3:, :n], "B": m.coefficients[3:, n:]},
    }
    out = {
        "criterion": plan.criterion,
        "criterion_value": plan.value,
        "O": pred.O,
        "sigma_min": pred.sigma_min,
        "worst_relative_std": pred.worst_relative_std,
        "worst_inertia_com_std": pred.worst_inertia_std,
        "largest_principal_moment": pred.largest_moment,
        "inertia_floor": inertia_floors(setup, plan.limits.omega, plan.limits.alpha,
                                        pred.n_samples).to_dict(),
        "duration": plan.duration,
        "period": m.period,
        "harmonics": n,
        "seed": seed,
        "trajectory_rate": rate,
        "sample_rate": setup.rate,
        "source": setup.source,
        "model": setup.model.kind,
        "offsets": setup.model.offsets,
        "reference": setup.model.reference,
        "sensors": list(setup.all_sensors),
        "noise_std": dict(zip(setup.all_sensors, setup.all_noise_std, strict=True)),
        "nominal_theta": dict(zip(setup.parameter_names[:10], setup.theta, strict=True)),
        "start_pose": {"position": m.position0,
                       "quaternion_wxyz": Rotation.from_matrix(m.rotation0).as_quat()[
                           [3, 0, 1, 2]]},
        "coefficients": coef,
        "limits": plan.limits.to_dict(),
        "limit_usage": plan.usage,
        "shrink": plan.shrink,
        "starts": list(plan.starts),
        "iterations": plan.iterations,
        "prediction": pred.to_dict(),
    }
    if plan.prediction_full is not None:
        out["prediction_full_covariance_weighting"] = plan.prediction_full.to_dict()
    if reference is not None:
        out["reference_motion"] = {"label": reference_label, "prediction": reference.to_dict()}
    return out


def write_plan(folder: str | Path, trajectory: MotionSamples, arms: dict[str, MotionSamples],
               plan: dict) -> list[Path]:
    """Write ``trajectory.csv``, ``trajectory.<arm>.csv`` and ``plan.json``, each atomically.

    Returns the paths written.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / "trajectory.csv"]
    write_text_atomic(paths[0], trajectory_csv(trajectory))
    for name, motion in arms.items():
        paths.append(folder / f"trajectory.{name}.csv")
        write_text_atomic(paths[-1], trajectory_csv(motion))
    paths.append(folder / "plan.json")
    write_text_atomic(paths[-1], dumps(plan) + "\n")
    return paths
