"""Regenerate the worked example of docs/excite.md: every number and the figure.

    python scripts/excite_example.py            # about 10 minutes on 2 cores (5 simulations)

Besides the plans above: a thesis-experiment plan with 8 harmonics, and a thesis-sim plan with
a shorter period and more harmonics.

1. thesis-experiment: a plan within the amplitudes and rates that the preset's own motion
   reaches, for the preset's duration, against the preset's motion; the |α| floor; a plan
   with a larger |ω̇| and |ω|.
2. The plan followed by the simulator (``loadid simulate --trajectory``) under the preset's
   adaptive controller and under an exact-model controller, then ``loadid estimate``:
   achieved against predicted standard errors, z-scores against the truth, limits in the log;
   the preset controller following no motion and the plan at a quarter of its amplitude.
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
from loadid_cli.excite.fourier import FourierMotion
from loadid_cli.excite.predict import inertia_floors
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
ALT_SIM = (6.0, 6)  # period (s) and harmonics of the second thesis-sim plan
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


def _target(name: str, value: str, target: str, ok: bool) -> str:
    return f"  {name}: {value} (target {target}) {'PASS' if ok else 'FAIL'}"


def _limits_line(lim: Limits) -> str:
    return (f"angles ({', '.join(f'{np.rad2deg(a):.2f}' for a in lim.angle)}) deg, "
            f"|ω| {lim.omega:.4g} rad/s, |ω̇| {lim.alpha:.4g} rad/s², displacements "
            f"({', '.join(f'{1e3 * d:.1f}' for d in lim.displacement)}) mm, |v| "
            f"{1e3 * lim.velocity:.1f} mm/s, |a| {1e3 * lim.acceleration:.1f} mm/s²")


def _follow(path: Path, plan, setup, **changes) -> tuple[dict, list[str]]:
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
    stats = {"ratio": (float(ratio.min()), float(ratio.max())), "z": float(np.max(np.abs(z))),
             "usage": max(usage_all.values()), "unobservable": unobservable}
    return stats, [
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


def _floor_lines(setup, limits, plan) -> list[str]:
    """The Cramér–Rao floors of the inertia, and how close the plan gets."""
    p = plan.prediction
    n = p.n_samples
    lm = p.largest_moment
    fl = inertia_floors(setup, limits.omega, limits.alpha, n)
    alpha_only = inertia_floors(setup, 0.0, limits.alpha, n)
    i_xx = setup.parameter_names.index("I_xx")
    moments = [setup.parameter_names.index(k) for k in ("I_xx", "I_yy", "I_zz")]
    big = setup.scales[i_xx]  # load_scales' inertia scale M L²

    def three(v) -> str:
        return ", ".join(f"{x:.3g}" for x in v)

    s = plan.motion.evaluate(np.linspace(0.0, plan.motion.period, 4001)[:-1])
    dw = np.einsum("tji,tj->ti", s.rotation, s.angular_acceleration)  # {1} axes
    share = np.mean(dw**2, axis=0) / limits.alpha**2
    full = plan.prediction_full
    return [
        "  floors, kg·m² (Cramér–Rao: every other parameter known, any motion within |ω| and "
        "|ω̇|, I_xx, I_yy, I_zz):",
        f"    best weighting (full noise covariance of the net channels): alone {three(fl.best)}; "
        f"the largest of the three, one |ω̇| budget shared: {fl.worst_best:.3g} = "
        f"{_pct(fl.worst_best / lm)} of the largest moment",
        f"    the estimator's weighting (per channel): alone {three(fl.estimator)}; the largest "
        f"of the three: {fl.worst_estimator:.3g} = {_pct(fl.worst_estimator / lm)}",
        f"    through ω̇ alone (no |ω|² terms, |ω̇| = α all the time, shared at best): "
        f"{alpha_only.worst_estimator:.3g} = {_pct(alpha_only.worst_estimator / lm)} "
        f"(estimator), {alpha_only.worst_best:.3g} = {_pct(alpha_only.worst_best / lm)} (best)",
        f"    I_xx alone, best weighting: {fl.best[0]:.3g} = {_pct(fl.best[0] / big)} of M L² = "
        f"{big:.3g} (the estimator's column scale), {_pct(fl.best[0] / lm)} of the largest "
        "moment",
        f"  plan against the floors: largest of I_xx, I_yy, I_zz {np.max(p.std[moments]):.3g} = "
        f"{np.max(p.std[moments]) / fl.worst_estimator:.2f}× the estimator's floor, "
        f"{np.max(p.std[moments]) / alpha_only.worst_estimator:.2f}× the ω̇-alone value; "
        f"mean |ω̇|²/α² {np.sum(share):.2f} (x {share[0]:.2f}, y {share[1]:.2f}, z "
        f"{share[2]:.2f})",
        f"  the same plan, full-covariance weighting (not in loadid estimate): worst inertia "
        f"standard error {full.worst_inertia_std:.3g} kg·m² = "
        f"{_pct(full.worst_inertia_std / lm)} ({p.worst_inertia_std / full.worst_inertia_std:.2f}"
        f"× lower), unobservable {', '.join(full.unobservable) or 'none'}",
    ]


def _controller_lines(plan, setup, folder: Path) -> list[str]:
    """Limits in the logs of the preset controller following a still plan and the plan at
    a quarter of its amplitude: what the plan side can and cannot do about them."""
    lines = []
    t = plan_times(plan.duration, 100.0)
    for label, scale in (("no motion at all", 0.0), ("the plan at 25 % of its amplitude", 0.25)):
        m = plan.motion
        motion = FourierMotion(m.period, m.harmonics, m.coefficients * scale, m.position0,
                               m.rotation0)
        traj = motion.evaluate(t)
        sub = folder / f"scaled{scale:g}"
        write_plan(sub, traj, arm_motions(setup, traj), {"scale": scale})
        rec = simulate(load_scenario("thesis-experiment",
                                     trajectory=sub / "trajectory.csv")).recording
        usage = [plan.limits.usage(recording_motion(rec.take(np.flatnonzero(rec.t >= t0))))
                 for t0 in (0.0, 1.0)]
        lines.append(f"  preset controller, {label}: |ω̇| {usage[0]['alpha']:.3g}, |a| "
                     f"{usage[0]['acceleration']:.3g} of the limits over the whole log; from "
                     f"t = 1 s on: |ω̇| {usage[1]['alpha']:.3g}, |a| "
                     f"{usage[1]['acceleration']:.3g}")
    return lines


def main() -> None:
    out: list[str] = []
    sc, setup, ref, limits, plan, ref_pred, seconds = _plan("thesis-experiment")
    p = plan.prediction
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
        f"  worst relative standard error: plan {p.worst_relative_std:.3g}, preset motion "
        f"{ref_pred.worst_relative_std:.3g}; σ_min {p.sigma_min:.3g} against "
        f"{ref_pred.sigma_min:.3g}; O {p.O:.3g} against {ref_pred.O:.3g}",
    ]
    out += _floor_lines(setup, limits, plan)
    relaxed = design(setup, limits.replace(alpha=RELAXED[0], omega=RELAXED[1]),
                     duration=plan.duration, period=plan.motion.period, harmonics=HARMONICS,
                     starts=STARTS, seed=SEED).prediction
    more = design(setup, limits, duration=plan.duration, period=plan.motion.period,
                  harmonics=8, starts=STARTS, seed=SEED).prediction
    out.append(f"  8 harmonics instead of {HARMONICS}: worst inertia standard error "
               f"{more.worst_inertia_std:.4g} kg·m² = "
               f"{_pct(more.worst_inertia_std / more.largest_moment)}, unobservable "
               f"{', '.join(more.unobservable) or 'none'}")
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
        adaptive, lines = _follow(folder / "trajectory.csv", plan, setup)
        out += lines
        out.append("the same under an exact-model controller (--nominal-error 0, estimator "
                   "off):")
        exact, lines = _follow(folder / "trajectory.csv", plan, setup, nominal_error=0.0,
                               estimator=False)
        out += lines
        out += _controller_lines(plan, setup, Path(tmp))
    sc2, setup2, _, limits2, plan2, ref2, seconds2 = _plan("thesis-sim")
    p2 = plan2.prediction
    judge = p2.scales[setup2.parameter_names.index("I_xx")]
    fl2 = inertia_floors(setup2, limits2.omega, limits2.alpha, p2.n_samples)
    alone2 = inertia_floors(setup2, 0.0, limits2.alpha, p2.n_samples)
    gain2 = ref2.worst_se / p2.worst_se
    alt = design(setup2, limits2, duration=sc2.duration, period=ALT_SIM[0], harmonics=ALT_SIM[1],
                 starts=STARTS, seed=SEED).prediction
    gain_alt = ref2.worst_se / alt.worst_se
    out += [
        f"thesis-sim (net with offsets), {sc2.duration:g} s at {sc2.output.rate:g} Hz",
        "  limits reached by the preset's motion: " + _limits_line(limits2),
        f"  plan: designed in {seconds2:.0f} s; limits used: "
        + ", ".join(f"{k} {100 * v:.1f} %" for k, v in plan2.usage.items()),
        f"  worst relative standard error (parameters and inertia about the com): plan "
        f"{p2.worst_se:.4g}, preset motion {ref2.worst_se:.4g}: {gain2:.2f}× lower",
        f"  worst inertia standard error: plan {p2.worst_inertia_std:.4g}, preset motion "
        f"{ref2.worst_inertia_std:.4g} kg·m²",
        f"  period {ALT_SIM[0]:g} s and {ALT_SIM[1]} harmonics (up to "
        f"{ALT_SIM[1] / ALT_SIM[0]:.2g} Hz): worst relative standard error {alt.worst_se:.4g}, "
        f"{gain_alt:.2f}× lower than the preset motion",
        f"  floors of the largest of I_xx, I_yy, I_zz (relative, estimator's weighting): "
        f"{fl2.worst_estimator / judge:.3g} with the |ω|² terms at their bound for all three "
        f"(at most {ref2.worst_se * judge / fl2.worst_estimator:.2f}× below the preset), "
        f"{alone2.worst_estimator / judge:.3g} through ω̇ alone "
        f"({ref2.worst_se * judge / alone2.worst_estimator:.2f}×)",
    ]
    lm = p.largest_moment
    floor = inertia_floors(setup, limits.omega, limits.alpha, p.n_samples).worst_best
    out += [
        "targets of issue 14:",
        _target("thesis-experiment plan: parameters observable (of 16)",
                f"{16 - len(p.unobservable)}", "16", not p.unobservable),
        _target("worst inertia standard error, preset / plan",
                f"{ref_pred.worst_inertia_std / p.worst_inertia_std:.1f}×", ">= 10×",
                ref_pred.worst_inertia_std >= 10 * p.worst_inertia_std),
        _target("worst inertia standard error / largest moment",
                f"{_pct(p.worst_inertia_std / lm)} (floor {_pct(floor / lm)})", "< 20 %",
                p.worst_inertia_std < 0.2 * lm),
        *[_target(f"achieved / predicted standard error, {k} controller",
                  f"{v['ratio'][0]:.2f} to {v['ratio'][1]:.2f}", "0.7 to 1.3",
                  0.7 <= v["ratio"][0] and v["ratio"][1] <= 1.3)
          for k, v in (("preset", adaptive), ("exact-model", exact))],
        *[_target(f"largest |estimate − truth| / std, {k} controller", f"{v['z']:.2f}",
                  "<= 3", v["z"] <= 3) for k, v in (("preset", adaptive), ("exact-model", exact))],
        *[_target(f"largest limit usage in the simulated log, {k} controller",
                  f"{v['usage']:.3f}", "<= 1", v["usage"] <= 1.0 + 1e-3)
          for k, v in (("preset", adaptive), ("exact-model", exact))],
        _target("thesis-sim: worst relative standard error, preset / plan",
                f"{gain2:.2f}× ({gain_alt:.2f}× with period {ALT_SIM[0]:g} s, {ALT_SIM[1]} "
                "harmonics)", ">= 3×", max(gain2, gain_alt) >= 3.0),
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
