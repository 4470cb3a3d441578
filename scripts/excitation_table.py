"""Produce every number of docs/observability.md: the excitation study and its checks.

Run from the repository root (about a minute on two cores)::

    python scripts/excitation_table.py > /tmp/excitation.md

All values come from :func:`loadid_cli.study.excitation_study` and
:func:`loadid_cli.observability.analyze`, the code path of ``loadid observability``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from loadid_cli.estimators.base import make_problem
from loadid_cli.observability import analyze
from loadid_cli.simulate.prescribed import GraspPoint
from loadid_cli.study import CASES, PRESETS, REPORT_TABLE, excitation_study, simulate_case

PRESET = PRESETS["thesis-sim"]
REPORT_SIGMA = (173.8, 3.9)  # σ_max, σ_min of the fully excited case, §2.3.1


def _obs(excited, axes="world", offsets=True, **kw):
    rec = simulate_case(PRESET, excited, axes=axes, **kw).recording
    return analyze(make_problem(rec, model=PRESET.model, offsets=offsets), judge_noise=False)


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def main() -> str:
    out: list[str] = []
    st = excitation_study(PRESET, axes=("world", "body"), scalings=("raw", "normalized"),
                          motions=("angular", "constant", "sinusoidal"))
    out.append(st.to_markdown())

    out += ["## Ratios to the fully excited case (raw)", "",
            "| | O(yz)/O(xyz) with offsets | without | O(z)/O(xyz) with | without |",
            "|---|---|---|---|---|"]
    for axes in ("world", "body"):
        row = []
        for case in ("yz", "z"):
            for off in (True, False):
                full = st.cell(axes, "xyz", off).observability.O
                row.append(_fmt(st.cell(axes, case, off).observability.O / full))
        out.append(f"| this study, {axes} axes | " + " | ".join([row[0], row[1], row[2], row[3]])
                   + " |")
    rw, ro = REPORT_TABLE[True], REPORT_TABLE[False]
    out.append(f"| report | {_fmt(rw[1] / rw[0])} | {_fmt(ro[1] / ro[0])} | "
               f"{_fmt(rw[2] / rw[0])} | {_fmt(ro[2] / ro[0])} |")
    out.append("")

    full = st.cell("world", "xyz", True).observability
    m = full.n_samples
    per = full.sigma_max / np.sqrt(m)
    out += ["## Singular values of the fully excited case (world axes, with offsets, raw)", "",
            f"- this study: M = {m}, σ_max = {_fmt(full.sigma_max)}, "
            f"σ_min = {_fmt(full.sigma_min)}, condition number {_fmt(full.condition_number)}; "
            f"σ_max/√M = {_fmt(per)}, σ_min/√M = {_fmt(full.sigma_min / np.sqrt(m))}",
            f"- report: σ_max = {REPORT_SIGMA[0]}, σ_min = {REPORT_SIGMA[1]}, condition number "
            f"{_fmt(REPORT_SIGMA[0] / REPORT_SIGMA[1])}",
            f"- the report's σ_max is this study's for M ≈ (σ_max/(σ_max/√M))² = "
            f"{_fmt((REPORT_SIGMA[0] / per) ** 2)} samples", ""]

    out += ["## Sampling and duration (world axes, raw)", "",
            "| duration (s) | rate (Hz) | M | O xyz, offsets | O xyz, none | O yz, offsets | "
            "O yz, none | σ_max | σ_min | cond |", "|---|---|---|---|---|---|---|---|---|---|"]
    for dur, rate in ((5.0, 100.0), (10.0, 100.0), (30.0, 15.0), (30.0, 100.0), (30.0, 1000.0),
                      (60.0, 100.0)):
        a = _obs((True, True, True), duration=dur, rate=rate)
        b = _obs((True, True, True), offsets=False, duration=dur, rate=rate)
        c = _obs((False, True, True), duration=dur, rate=rate)
        d = _obs((False, True, True), offsets=False, duration=dur, rate=rate)
        out.append(f"| {dur:g} | {rate:g} | {a.n_samples} | {_fmt(a.O)} | {_fmt(b.O)} | "
                   f"{_fmt(c.O)} | {_fmt(d.O)} | {_fmt(a.sigma_max)} | {_fmt(a.sigma_min)} | "
                   f"{_fmt(a.condition_number)} |")
    out.append("")

    out += ["## Linear motion (raw)", ""]
    for axes in ("world", "body"):
        worst = 0.0
        for case, _ in CASES:
            for off in (True, False):
                a = st.cell(axes, case, off).observability.singular_values
                b = st.cell(axes, case, off, motion="constant").observability.singular_values
                worst = max(worst, float(np.max(np.abs(a - b)) / a[0]))
        out.append(f"- {axes} axes, constant linear velocity {PRESET.linear.amplitude.tolist()} "
                   f"m/s: largest change of a singular value {worst:.1e} of σ_max")
    for axes in ("world",):
        for case, _ in CASES:
            for off in (True, False):
                a = st.cell(axes, case, off).observability
                b = st.cell(axes, case, off, motion="sinusoidal").observability
                out.append(
                    f"- {axes} axes, {case}, {'with' if off else 'without'} offsets, sinusoidal "
                    f"linear velocity: O {_fmt(a.O)} → {_fmt(b.O)}, rank {a.rank} → {b.rank}, "
                    f"unobservable {len(a.unobservable)} → {len(b.unobservable)} "
                    f"({', '.join(b.unobservable) or 'none'})")
    out.append("")

    out += ["## Tracking error: a leak of each sinusoid on the 'null' axes (raw)", "",
            "| leak | world z, offsets | world z, none | body yz, offsets | body yz, none | "
            "world none, offsets | world none, none |", "|---|---|---|---|---|---|---|"]
    for leak in (1e-5, 1e-4, 1e-3, 1e-2, 1e-1):
        vals = [_obs((False, False, True), leak=leak).O,
                _obs((False, False, True), offsets=False, leak=leak).O,
                _obs((False, True, True), axes="body", leak=leak).O,
                _obs((False, True, True), axes="body", offsets=False, leak=leak).O,
                _obs((False, False, False), leak=leak).O,
                _obs((False, False, False), offsets=False, leak=leak).O]
        out.append(f"| {leak:g} | " + " | ".join(_fmt(v) for v in vals) + " |")
    out.append("")

    out += ["## Grasp geometry (world axes, raw): arm2 moved along x, arm1 fixed", "",
            "| arm2 x (m) | O xyz, offsets | O xyz, none | cond xyz, offsets |",
            "|---|---|---|---|"]
    for x2 in (0.0, -0.5, -1.5, -2.5):
        pre = replace(PRESET, grasp=(PRESET.grasp[0], GraspPoint("arm2", [x2, 0.0, 0.0])))
        rec = simulate_case(pre, (True, True, True)).recording
        a = analyze(make_problem(rec, model="stacked", offsets=True), judge_noise=False)
        b = analyze(make_problem(rec, model="stacked", offsets=False), judge_noise=False)
        out.append(f"| {x2:g} | {_fmt(a.O)} | {_fmt(b.O)} | {_fmt(a.condition_number)} |")
    out.append("")

    p, q = 10, 12
    out += ["## The bound O_with ≤ O_without^(10/22)", "",
            "| case | report O_with | report O_without^(10/22) | holds | this study O_with | "
            "O_without^(10/22) |", "|---|---|---|---|---|---|"]
    for k, (case, _) in enumerate(CASES):
        bound = REPORT_TABLE[False][k] ** (p / (p + q))
        ours_w = st.cell("world", case, True).observability.O
        ours_b = st.cell("world", case, False).observability.O ** (p / (p + q))
        out.append(f"| {case} | {_fmt(REPORT_TABLE[True][k])} | {_fmt(bound)} | "
                   f"{'yes' if REPORT_TABLE[True][k] <= bound else 'NO'} | {_fmt(ours_w)} | "
                   f"{_fmt(ours_b)} |")
    out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=None)
    args = parser.parse_args()
    text = main()
    if args.output:
        args.output.write_text(text + "\n", encoding="utf-8")
    else:
        print(text)
