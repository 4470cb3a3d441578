"""``loadid excite``: design an optimal excitation motion, or predict a recorded one's precision."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
import numpy as np

from ..models import MODEL_KINDS
from ..simulate.scenario import SCENARIO_PRESETS
from ._common import (
    POSITIVE,
    check_output,
    dumps,
    echo_warnings,
    load_options,
    read_truth,
    run_guarded,
)

__all__ = ["excite"]


class _Numbers(click.ParamType):
    """Comma-separated finite numbers; ``sizes`` lists the accepted counts."""

    name = "LIST"

    def __init__(self, *sizes: int) -> None:
        self.sizes = sizes

    def convert(self, value: Any, param: Any, ctx: Any) -> np.ndarray:
        if isinstance(value, np.ndarray):
            return value
        try:
            arr = np.array([float(v) for v in str(value).split(",")])
        except ValueError:
            self.fail(f"{value!r} is not comma-separated numbers", param, ctx)
        if arr.size not in self.sizes or not np.all(np.isfinite(arr)):
            counts = " or ".join(str(s) for s in self.sizes)
            self.fail(f"{value!r}: expected {counts} finite comma-separated numbers", param, ctx)
        return arr


def _check_nominal(path, m, c, i, mass, com, inertia, box) -> None:
    """The values of a ``--nominal`` file that are used must be numbers (an estimate writes
    null for what its log did not determine) and the mass positive."""
    from ..errors import DataFormatError

    hint = "; give it with --mass, --com, --inertia or --box instead"
    if mass is None and not (np.isfinite(m) and m > 0):
        what = "unobservable (null)" if np.isnan(m) else f"{m:g} kg"
        raise DataFormatError(f"{path}: key mass is {what}; expected a positive mass{hint}")
    if com is None and not np.all(np.isfinite(c)):
        raise DataFormatError(f"{path}: key com has unobservable (null) entries{hint}")
    if inertia is None and box is None and i is not None and not np.all(np.isfinite(i)):
        raise DataFormatError(f"{path}: key inertia_com has unobservable (null) entries{hint}")


def _load(nominal, mass, com, inertia, box, scenario):
    """θ of the nominal load from the options (None: the scenario's load)."""
    from ..errors import DataFormatError
    from ..excite import box_inertia, theta_from_load

    base_m = base_c = base_i = None
    if scenario is not None:
        base_m, base_c, base_i = scenario.load.mass, scenario.load.com, scenario.load.inertia_com
    if nominal is not None and Path(nominal).suffix.lower() in (".urdf", ".xml", ".toml"):
        from ..priors import read_prior

        # a CAD model's URDF <inertial> or a prior TOML file: the same reader as --prior
        body = read_prior(nominal)
        base_m, base_c, base_i = body.mass, body.com, body.inertia_com
    elif nominal is not None:
        data = read_truth(nominal, required=("mass",))
        try:
            base_m = float("nan") if data["mass"] is None else float(data["mass"])
            base_c = np.asarray(data.get("com", [0.0, 0.0, 0.0]), dtype=float).reshape(3)
            base_i = (None if data.get("inertia_com") is None
                      else np.asarray(data["inertia_com"], dtype=float).reshape(3, 3))
        except (TypeError, ValueError) as err:
            raise DataFormatError(f"{nominal}: mass, com or inertia_com is not a number, "
                                  "3 numbers and a 3×3 matrix") from err
        _check_nominal(nominal, base_m, base_c, base_i, mass, com, inertia, box)
    m = mass if mass is not None else base_m
    if m is None:
        raise click.UsageError("give the nominal load: --mass (with --com, --inertia or "
                               "--box) or --nominal estimate.json")
    c = com if com is not None else (base_c if base_c is not None else np.zeros(3))
    if inertia is not None:
        i = np.diag(inertia[:3])
        if inertia.size == 6:
            i[0, 1] = i[1, 0] = inertia[3]
            i[0, 2] = i[2, 0] = inertia[4]
            i[1, 2] = i[2, 1] = inertia[5]
    elif box is not None:
        i = box_inertia(m, box)
    elif base_i is not None:
        i = base_i
    else:
        raise click.UsageError("give the nominal inertia: --inertia IXX,IYY,IZZ or --box "
                               "LX,LY,LZ")
    _check_body(float(m), np.asarray(c, dtype=float), np.asarray(i, dtype=float))
    return theta_from_load(float(m), np.asarray(c, dtype=float), i)


#: A nominal load beyond these (kg, m) under- or overflows the design's information matrix.
_MAX_MASS, _MAX_LENGTH = 1e6, 1e3


def _check_body(m: float, c: np.ndarray, i: np.ndarray) -> None:
    """The nominal load must be a rigid body that can exist, of a size that can be held."""
    from ..excite import ExcitationError

    if not 0 < m <= _MAX_MASS:
        raise ExcitationError(f"nominal mass {m:g} kg; expected 0 < m ≤ {_MAX_MASS:g} kg")
    if not np.max(np.abs(c)) <= _MAX_LENGTH:
        raise ExcitationError(f"nominal centre of mass {c.tolist()} m; expected within "
                              f"{_MAX_LENGTH:g} m of the reference sensor")
    sym = 0.5 * (i + i.T)
    if not np.all(np.abs(sym) <= m * _MAX_LENGTH ** 2):
        raise ExcitationError(f"nominal inertia {sym.tolist()} kg·m²; expected finite moments "
                              f"of a body at most {_MAX_LENGTH:g} m across")
    moments = np.linalg.eigvalsh(sym)
    tol = 1e-9 * max(float(np.max(np.abs(moments))), 1e-300)
    exists = np.all(moments >= -tol) and moments[0] + moments[1] >= moments[2] - tol
    if not exists:
        listed = ", ".join(f"{x:.4g}" for x in moments)
        raise ExcitationError(f"nominal inertia with principal moments {listed} kg·m² is not "
                              "that of a body that can exist; expected moments ≥ 0 that "
                              "satisfy the triangle inequalities (I1 + I2 ≥ I3)")


def _limits(base, max_angle, max_omega, max_alpha, max_disp, max_vel, max_acc):
    from ..excite import Limits

    changes = {
        "angle": None if max_angle is None else np.deg2rad(np.broadcast_to(max_angle, (3,))),
        "omega": max_omega, "alpha": max_alpha,
        "displacement": None if max_disp is None else np.broadcast_to(max_disp, (3,)),
        "velocity": max_vel, "acceleration": max_acc,
    }
    if base is None:
        missing = [k for k, v in changes.items() if v is None]
        if missing:
            raise click.UsageError("without a reference motion, give every limit: "
                                   "--max-angle, --max-omega, --max-alpha, --max-displacement, "
                                   "--max-velocity, --max-acceleration")
        return Limits(**changes)
    return base.replace(**changes)


def _table(names, plan_pred, ref_pred, ref_label) -> str:
    lines = [f"  {'parameter':<14}{'plan std':>12}{'/ scale':>9}"
             + (f"{ref_label + ' std':>24}{'/ scale':>9}" if ref_pred is not None else "")]
    for j, n in enumerate(names):
        row = f"  {n:<14}{plan_pred.std[j]:>12.4g}{plan_pred.relative_std[j]:>9.3g}"
        if ref_pred is not None:
            row += f"{ref_pred.std[j]:>24.4g}{ref_pred.relative_std[j]:>9.3g}"
        lines.append(row)
    return "\n".join(lines)


def _summary(label: str, pred) -> str:
    unobs = ", ".join(pred.unobservable) or "none"
    pct = 100 * pred.worst_inertia_std / pred.largest_moment
    return (f"{label}: worst relative std {pred.worst_relative_std:.3g}, worst inertia std "
            f"{pred.worst_inertia_std:.3g} kg·m² ({pct:.3g} % "
            f"of the largest principal moment {pred.largest_moment:.4g}), sigma_min "
            f"{pred.sigma_min:.3g}, O {pred.O:.3g}; unobservable: {unobs}")


@click.command()
@click.argument("scenario", required=False, type=click.Path(dir_okay=False))
@click.option("--preset", type=click.Choice(SCENARIO_PRESETS), default=None,
              help="A built-in simulator scenario for the grasp, noise and load.")
@click.option("--from-log", "from_log", type=click.Path(), default=None,
              help="Take the grasp (relative poses), noise and rate from a log.")
@click.option("-o", "--output", type=click.Path(file_okay=False), default=None,
              help="Folder for trajectory.csv, trajectory.<arm>.csv, plan.json, excite.png.")
@click.option("--compare", type=click.Path(), default=None,
              help="Predict the standard errors of this log's motion (the reference).")
@load_options
@click.option("--nominal", type=click.Path(dir_okay=False), default=None,
              help="Nominal load: JSON (loadid estimate --json or a truth file), a URDF "
                   "<inertial> or a TOML file (mass, com, inertia), as for --prior.")
@click.option("--mass", type=POSITIVE, default=None, help="Nominal mass (kg).")
@click.option("--com", type=_Numbers(3), default=None, help="Nominal com in {1} (m): X,Y,Z.")
@click.option("--inertia", type=_Numbers(3, 6), default=None,
              help="Inertia about the com, {1} axes: IXX,IYY,IZZ[,IXY,IXZ,IYZ] (kg·m²).")
@click.option("--box", type=_Numbers(3), default=None,
              help="Nominal inertia of a uniform box LX,LY,LZ (m) in {1} axes.")
@click.option("--model", type=click.Choice(MODEL_KINDS), default=None,
              help="Measurement model [default: single for one sensor, net for several].")
@click.option("--offsets/--no-offsets", default=True, show_default=True,
              help="Identify the sensor offsets too.")
@click.option("--max-angle", type=_Numbers(1, 3), default=None,
              help="Largest angle about each world axis (deg): one or three values.")
@click.option("--max-omega", type=POSITIVE, default=None, help="Largest |ω| (rad/s).")
@click.option("--max-alpha", type=POSITIVE, default=None, help="Largest |ω̇| (rad/s²).")
@click.option("--max-displacement", type=_Numbers(1, 3), default=None,
              help="Largest displacement of {1} per world axis (m): one or three values.")
@click.option("--max-velocity", type=POSITIVE, default=None, help="Largest |v| (m/s).")
@click.option("--max-acceleration", type=POSITIVE, default=None, help="Largest |a| (m/s²).")
@click.option("--duration", type=POSITIVE, default=None,
              help="Experiment length (s) [default: the reference motion's].")
@click.option("--period", type=POSITIVE, default=None,
              help="Base period (s), dividing the duration [default: at most 10 s].")
@click.option("--harmonics", type=click.IntRange(2, 20), default=5, show_default=True)
@click.option("--criterion", type=click.Choice(["logdet", "O", "sigma-min", "worst-se"]),
              default="worst-se", show_default=True)
@click.option("--starts", type=click.IntRange(1, 100), default=4, show_default=True,
              help="Seeded random starts of the optimiser.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--rate", type=POSITIVE, default=100.0, show_default=True,
              help="Rate of the trajectory files (Hz).")
@click.option("--sample-rate", type=POSITIVE, default=None,
              help="Log rate the prediction assumes (Hz) [default: the scenario's or log's].")
@click.option("--json", "as_json", is_flag=True, help="Print plan.json (or the prediction).")
@run_guarded
def excite(scenario, preset, from_log, output, compare, mapping, reference, gravity, drop_nan,
           nominal, mass, com, inertia, box,
           model, offsets, max_angle, max_omega, max_alpha, max_displacement, max_velocity,
           max_acceleration, duration, period, harmonics, criterion, starts, seed, rate,
           sample_rate, as_json):
    """Design the motion that makes every parameter observable within the limits.

    The grasp, the noise and the nominal load come from a SCENARIO.toml or --preset (the
    simulator's), or from a log (--from-log). The limits default to what the reference motion
    reaches: the scenario's own motion, or the --compare/--from-log log's. The plan is a
    finite Fourier series of the orientation and position of the load frame {1} (the
    reference sensor's), at rest at both ends.

    \b
    Examples:
      loadid excite --preset thesis-experiment -o plan/
      loadid excite --preset thesis-sim --criterion logdet --harmonics 6 -o plan/
      loadid excite --from-log run.mcap --mass 3.4 --box 0.12,0.84,0.10 -o plan/
      loadid excite --preset thesis-experiment --compare data/thesis-experiment.csv
    """
    from .. import excite as ex
    from ..io import load, load_mapping
    from ..simulate.scenario import load_scenario

    if sum(x is not None for x in (scenario, preset, from_log)) > 1:
        raise click.UsageError("give one of SCENARIO.toml, --preset or --from-log")
    if scenario is None and preset is None and from_log is None:
        if compare is None:
            raise click.UsageError("give SCENARIO.toml, --preset NAME or --from-log LOG")
        from_log = compare
    if output is None and compare is None:
        raise click.UsageError("give -o DIR to design a plan, or --compare LOG to predict one")
    if output is not None:
        check_output(output, [p for p in (scenario, from_log, compare, nominal, mapping) if p],
                     folder=True)
    sc = rec = None
    # a recorded log is read as every command reads it: the same --map, reference and gravity
    m = load_mapping(mapping)
    sensor = reference  # `reference` names the reference motion below

    def read(path):
        return load(path, m, reference=sensor, gravity=gravity, drop_nan=drop_nan)

    if from_log is not None:
        rec = read(from_log)
        theta = _load(nominal, mass, com, inertia, box, None)
        setup = ex.setup_from_recording(rec, theta, kind=model, offsets=offsets,
                                        rate=sample_rate)
        reference, ref_label = ex.recording_motion(rec), Path(from_log).name
    else:
        sc = load_scenario(preset or scenario)
        theta = _load(nominal, mass, com, inertia, box, sc)
        setup = ex.setup_from_scenario(sc, theta, kind=model, offsets=offsets,
                                       rate=sample_rate)
        reference, ref_label = ex.scenario_motion(sc, setup.rate), f"{sc.name} motion"
    if compare is not None and compare != from_log:
        rec = read(compare)
        reference, ref_label = ex.recording_motion(rec), Path(compare).name
    if rec is not None:
        echo_warnings(rec.warnings)
    ref_pred = ex.predict(setup, ex.motion_kinematics(reference, setup.gravity))
    names = setup.parameter_names
    if output is None:
        if as_json:
            click.echo(dumps({"reference_motion": {"label": ref_label,
                                                   "prediction": ref_pred.to_dict()}}))
            return
        click.echo(_summary(ref_label, ref_pred))
        click.echo(_table(names, ref_pred, None, ref_label))
        return
    limits = _limits(ex.Limits.reached(reference), max_angle, max_omega, max_alpha,
                     max_displacement, max_velocity, max_acceleration)
    duration = duration or float(reference.t[-1] - reference.t[0])
    if period is None:
        period = duration / np.ceil(duration / 10.0 - 1e-9)
    plan = ex.design(setup, limits, duration=duration, period=period, harmonics=harmonics,
                     criterion=criterion, starts=starts, seed=seed)
    t = ex.plan_times(duration, rate)
    traj = plan.motion.evaluate(t)
    arms = ex.arm_motions(setup, traj)
    data = ex.plan_dict(plan, setup, seed=seed, rate=rate, reference=ref_pred,
                        reference_label=ref_label)
    ex.write_plan(output, traj, arms, data)
    from .._atomic import atomic_path
    from ..report._style import encode_figure
    from ..report.excite_figure import excite_figure

    fig = excite_figure(t, traj.rotvec, traj.displacement, names,
                        plan.prediction.relative_std, ref_pred.relative_std, ref_label)
    for fname, blob in encode_figure(fig, "excite").items():
        with atomic_path(Path(output) / fname) as tmp:
            tmp.write_bytes(blob)
    if as_json:
        click.echo(dumps(data))
        return
    _echo_plan(output, plan, ref_pred, ref_label)


def _echo_plan(output, plan, ref_pred, ref_label) -> None:
    """The text summary of a written plan."""
    period, duration = plan.motion.period, plan.duration
    click.echo(f"plan written to {output}: {plan.criterion} = {plan.value:.4g}, period "
               f"{period:g} s x {round(duration / period)}, {plan.motion.harmonics} harmonics, "
               "limits used "
               + ", ".join(f"{k} {100 * v:.0f} %" for k, v in plan.usage.items()))
    click.echo(_summary("plan", plan.prediction))
    if plan.prediction_full is not None:
        click.echo(_summary("plan, full-covariance weighting (not what loadid estimate does)",
                            plan.prediction_full))
    click.echo(_summary(ref_label, ref_pred))
    click.echo(_table(plan.prediction.parameter_names, plan.prediction, ref_pred, ref_label))
