"""Regenerate the worked example of docs/excite.md: every number and the figure.

    python scripts/excite_example.py            # about 10 minutes on 2 cores (3 simulations)

1. thesis-experiment: a plan within the amplitudes and rates that the preset's own motion
   reaches, for the preset's duration, against the preset's motion; the |α| floor; a plan
   with a larger |ω̇| and |ω|.
2. The plan followed by the simulator (``loadid simulate --trajectory``) under the preset's
   adaptive controller and under an exact-model controller, then ``loadid estimate``:
   achieved against predicted standard errors, z-scores against the truth, limits in the log.
3. thesis-sim: a plan within that preset's limits against its motion, for the same duration.

The results block of docs/excite.md (between the ``excite_example`` markers) and
docs/figures/excite.png are rewritten.
"""

from __future__ import annotations

import re
import tempfile
import time
from pathlib import Path

import numpy as np

from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.excite import (
    Limits,
    arm_motions,
    design,
    motion_kinematics,
    plan_dict,
    plan_times,
    predict,
    recording_motion,
    scenario_motion,
    setup_from_scenario,
    write_plan,
)
from loadid_cli.excite.predict import inertia_floor
from loadid_cli.report._style import figure_bytes
from loadid_cli.report.excite_figure import excite_figure
from loadid_cli.simulate.engine import simulate
from loadid_cli.simulate.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "excite.md"
FIGURE = ROOT / "docs" / "figures" / "excite.png"
SEED = 0
HARMONICS = 5
STARTS = 4
RELAXED = (0.5, 0.3)  # |ω̇| (rad/s²) and |ω| (rad/s) of the relaxed thesis-experiment plan


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _plan(preset: str):
    sc = load_scenario(preset)
    setup = setup_from_scenario(sc, kind="net", offsets=True)
    ref = scenario_motion(sc)
    limits = Limits.reached(ref)
    duration = sc.duration
    period = duration / np.ceil(duration / 10.0 - 1e-9)
    t0 = time.perf_counter()
    plan = design(setup, limits, duration=duration, period=period, harmonics=HARMONICS,
                  starts=STARTS, seed=SEED)
    seconds = time.perf_counter() - t0
    ref_pred = predict(setup, motion_kinematics(ref, setup.gravity))
    return sc, setup, ref, limits, plan, ref_pred, seconds


def _limits_line(lim: Limits) -> str:
    return (f"angles ({', '.join(f'{np.rad2deg(a):.2f}' for a in lim.angle)}) deg, "
            f"|ω| {lim.omega:.4g} rad/s, |ω̇| {lim.alpha:.4g} rad/s², displacements "
            f"({', '.join(f'{1e3 * d:.1f}' for d in lim.displacement)}) mm, |v| "
            f"{1e3 * lim.velocity:.1f} mm/s, |a| {1e3 * lim.acceleration:.1f} mm/s²")


def _follow(path: Path, plan, setup, **changes) -> list[str]:
    """Simulate the plan, estimate, compare with the prediction and the truth."""
    sc = load_scenario("thesis-experiment", trajectory=path, **changes)
    t0 = time.perf_counter()
    res = simulate(sc)
    seconds = time.perf_counter() - t0
    rec = res.recording
    problem = make_problem(rec, model="net", offsets=True)
    unobservable = BatchLeastSquares().fit(problem).unobservable
    # every parameter as a number (loadid estimate --threshold 10), to compare them all
    est = BatchLeastSquares(threshold=10.0).fit(problem)
    names = est.parameter_names
    pred = plan.prediction
    idx = [setup.parameter_names.index(n) for n in names]
    ratio = est.std / pred.std[idx]
    table = res.truth.to_dict()["theta"]
    truth = np.array([table[n] for n in names])
    z = (est.theta - truth) / est.std
    usage_all = plan.limits.usage(recording_motion(rec))
    after = rec.take(np.flatnonzero(rec.t >= 1.0))
    usage_late = plan.limits.usage(recording_motion(after))
    worst = int(np.argmax(np.abs(ratio - 1)))
    return [
        f"  simulated in {seconds:.0f} s; unobservable (estimate's default threshold): "
        f"{', '.join(unobservable) or 'none'}",
        f"  achieved (--threshold 10) / predicted standard error: {ratio.min():.3f} to "
        f"{ratio.max():.3f} "
        f"(furthest from 1: {names[worst]}, {ratio[worst]:.3f})",
        f"  largest |estimate − truth| / std: {np.max(np.abs(z)):.2f} "
        f"({names[int(np.argmax(np.abs(z)))]})",
        "  limits used in the simulated log (largest value / limit), whole log: "
        + ", ".join(f"{k} {v:.4f}" for k, v in usage_all.items()),
        "  from t = 1 s on: " + ", ".join(f"{k} {v:.4f}" for k, v in usage_late.items()),
    ]


def main() -> None:
    out: list[str] = []
    sc, setup, ref, limits, plan, ref_pred, seconds = _plan("thesis-experiment")
    p = plan.prediction
    floor = inertia_floor(setup, limits.omega, limits.alpha, p.n_samples)
    i_xx = setup.parameter_names.index("I_xx")
    out += [
        "thesis-experiment (net model with offsets, 16 parameters), "
        f"{sc.duration:g} s at {setup.rate:g} Hz ({p.n_samples} samples)",
        "  limits reached by the preset's motion: " + _limits_line(limits),
        f"  plan: period {plan.motion.period:g} s, {HARMONICS} harmonics, {STARTS} starts, seed "
        f"{SEED}: designed in {seconds:.0f} s; limits used: "
        + ", ".join(f"{k} {100 * v:.1f} %" for k, v in plan.usage.items()),
        f"  unobservable: plan {', '.join(p.unobservable) or 'none'}; preset motion "
        f"{', '.join(ref_pred.unobservable) or 'none'}",
        f"  worst inertia standard error (about the com): plan {p.worst_inertia_std:.4g} kg·m² "
        f"= {_pct(p.worst_inertia_std / p.largest_moment)} of the largest principal moment "
        f"{p.largest_moment:.4g}; preset motion {ref_pred.worst_inertia_std:.4g} kg·m² = "
        f"{_pct(ref_pred.worst_inertia_std / p.largest_moment)}; "
        f"{ref_pred.worst_inertia_std / p.worst_inertia_std:.1f}× lower",
        f"  floor (Cramér–Rao, I_xx alone, any motion within |ω|, |ω̇|): {floor[0]:.3g} kg·m² "
        f"= {_pct(floor[0] / p.largest_moment)} of the largest principal moment, "
        f"{_pct(floor[0] / p.scales[i_xx])} of the physical scale {p.scales[i_xx]:.3g}; "
        f"plan I_xx {p.std[i_xx]:.3g} = {p.std[i_xx] / floor[0]:.2f}× the floor",
        f"  worst relative standard error: plan {p.worst_relative_std:.3g}, preset motion "
        f"{ref_pred.worst_relative_std:.3g}; σ_min {p.sigma_min:.3g} against "
        f"{ref_pred.sigma_min:.3g}; O {p.O:.3g} against {ref_pred.O:.3g}",
    ]
    relaxed = design(setup, limits.replace(alpha=RELAXED[0], omega=RELAXED[1]),
                     duration=plan.duration, period=plan.motion.period, harmonics=HARMONICS,
                     starts=STARTS, seed=SEED).prediction
    out.append(
        f"  with |ω̇| ≤ {RELAXED[0]:g} rad/s² and |ω| ≤ {RELAXED[1]:g} rad/s (the rest as above): "
        f"unobservable {', '.join(relaxed.unobservable) or 'none'}, worst inertia standard "
        f"error {relaxed.worst_inertia_std:.3g} kg·m² = "
        f"{_pct(relaxed.worst_inertia_std / relaxed.largest_moment)} of the largest moment")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "plan"
        t = plan_times(plan.duration, 100.0)
        traj = plan.motion.evaluate(t)
        write_plan(folder, traj, arm_motions(setup, traj),
                   plan_dict(plan, setup, seed=SEED, rate=100.0, reference=ref_pred,
                             reference_label="thesis-experiment motion"))
        fig = excite_figure(t, traj.rotvec, traj.displacement, setup.parameter_names,
                            p.relative_std, ref_pred.relative_std, "thesis-experiment motion")
        FIGURE.parent.mkdir(parents=True, exist_ok=True)
        FIGURE.write_bytes(figure_bytes(fig, "png"))
        out.append("simulate --trajectory, preset controller (adaptive, 20 % off nominal), "
                   "then estimate --model net:")
        out += _follow(folder / "trajectory.csv", plan, setup)
        out.append("the same under an exact-model controller (--nominal-error 0, estimator "
                   "off):")
        out += _follow(folder / "trajectory.csv", plan, setup, nominal_error=0.0,
                       estimator=False)
    sc2, setup2, _, limits2, plan2, ref2, seconds2 = _plan("thesis-sim")
    p2 = plan2.prediction
    out += [
        f"thesis-sim (net with offsets), {sc2.duration:g} s at {sc2.output.rate:g} Hz",
        "  limits reached by the preset's motion: " + _limits_line(limits2),
        f"  worst relative standard error: plan {p2.worst_relative_std:.4g} (designed in "
        f"{seconds2:.0f} s), preset motion {ref2.worst_relative_std:.4g}: "
        f"{ref2.worst_relative_std / p2.worst_relative_std:.1f}× lower",
        f"  worst inertia standard error: plan {p2.worst_inertia_std:.4g}, preset motion "
        f"{ref2.worst_inertia_std:.4g} kg·m²",
        "  floors of I_xx, I_yy, I_zz alone (relative): "
        + ", ".join(f"{f / s:.3g}" for f, s in zip(
            inertia_floor(setup2, limits2.omega, limits2.alpha, p2.n_samples),
            p2.scales[[setup2.parameter_names.index(n) for n in ("I_xx", "I_yy", "I_zz")]],
            strict=True)),
    ]
    text = "\n".join(out)
    print(text)
    doc = DOC.read_text(encoding="utf-8")
    block = f"<!-- excite_example:begin -->\n```\n{text}\n```\n<!-- excite_example:end -->"
    doc = re.sub(r"<!-- excite_example:begin -->.*<!-- excite_example:end -->", block, doc,
                 flags=re.S)
    DOC.write_text(doc, encoding="utf-8")


if __name__ == "__main__":
    main()
