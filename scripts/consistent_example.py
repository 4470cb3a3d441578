"""Regenerate the numbers of docs/consistent.md: consistent estimates and priors, bundled logs.

    python scripts/consistent_example.py            # rewrite the generated block of the page
    python scripts/consistent_example.py --print    # print it instead

Every table between the markers ``<!-- consistent_example: begin -->`` and ``end`` of
docs/consistent.md is produced here, from ``data/thesis-sim.csv`` and
``data/thesis-experiment.csv`` and their truth files.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from loadid_cli._fmt import format_value
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.estimators.consistent import consistent_from_estimate
from loadid_cli.io import load
from loadid_cli.priors import BoxPrior

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "consistent.md"
BEGIN, END = "<!-- consistent_example: begin -->", "<!-- consistent_example: end -->"
#: the simulated bar of the thesis-experiment preset (loadid_cli/simulate/presets)
BAR = BoxPrior((0.12, 0.84, 0.10))
_KEYS = [("mass", "mass", "kg"), ("com_x", "com x", "m"), ("com_y", "com y", "m"),
         ("com_z", "com z", "m")] + [
    (f"inertia_com_{a}", f"I_c {a}", "kg·m²") for a in ("xx", "yy", "zz", "xy", "xz", "yz")]


def _truth(path: Path) -> dict[str, float]:
    t = json.loads(path.read_text())
    out = {"mass": t["mass"]}
    for i, a in enumerate("xyz"):
        out[f"com_{a}"] = t["com"][i]
        for j, b in enumerate("xyz"):
            out[f"inertia_com_{a}{b}"] = t["inertia_com"][i][j]
    return out


def _plain(est) -> tuple[dict[str, float], dict[str, float]]:
    d = est.to_dict()
    vals, stds = {"mass": d["mass"]}, {"mass": d["std"]["mass"]}
    for i, a in enumerate("xyz"):
        vals[f"com_{a}"], stds[f"com_{a}"] = d["com"][i], d["std"]["com"][i]
        for j, b in enumerate("xyz"):
            vals[f"inertia_com_{a}{b}"] = d["inertia_com"][i][j]
            stds[f"inertia_com_{a}{b}"] = d["std"]["inertia_com"][i][j]
    return vals, stds


class _Fit:
    """A batch estimate and its problem: ``consistent(prior)`` as ``loadid estimate`` does."""

    def __init__(self, log: str, segment=None):
        rec = load(str(ROOT / log), None)
        self.problem = make_problem(rec, segment=segment)
        self.estimate = BatchLeastSquares().fit(self.problem)

    def consistent(self, prior=None):
        return consistent_from_estimate(self.estimate, prior, problem=self.problem)


def _num(x) -> float:
    return float("nan") if x is None else float(x)


def _z(value, std, true) -> str:
    value, std = _num(value), _num(std)
    if not (math.isfinite(value) and math.isfinite(std) and std > 0):
        return "–"
    return f"{(value - true) / std:+.2f}"


def _table(est, runs, truth) -> list[str]:
    """Plain estimate, then each consistent run: value ± std, source, z against the truth."""
    pv, ps = _plain(est)
    head = "| quantity | truth | plain estimate | " + " | ".join(
        f"{name} | source | z" for name, _ in runs) + " |"
    lines = [head, "|" + " --- |" * (3 + 3 * len(runs))]
    for key, label, unit in _KEYS:
        cells = [f"{label} ({unit})", f"{truth[key]:.4g}", format_value(_num(pv[key]),
                                                                       _num(ps[key]))]
        for _, ce in runs:
            v, s = ce.values[key], ce.std[key]
            share = ce.data_share[key]
            src = ce.source[key] + (f" ({100 * share:.0f} % data)" if ce.source[key] == "both"
                                    else "")
            cells += [format_value(v if math.isfinite(v) else None, s), src,
                      _z(v, s, truth[key])]
        lines.append("| " + " | ".join(cells) + " |")
    for name, ce in runs:
        act = "; ".join(ce.active_constraints) or "none"
        lines.append("")
        work = (f"{ce.details['nfev']} evaluations" if "nfev" in ce.details
                else f"{ce.details.get('newton_steps', 0)} Newton steps")
        lines.append(f"{name}: active constraints: {act}; solver: {ce.details['solver']} "
                     f"({work}).")
    return lines


def _equal_on_sim() -> list[str]:
    fit = _Fit("data/thesis-sim.csv")
    t0 = time.perf_counter()
    ce = fit.consistent()
    dt = time.perf_counter() - t0
    pv, ps = _plain(fit.estimate)
    rel = max(abs(ce.values[k] - pv[k]) / max(abs(pv[k]), 1e-12) for k, _, _ in _KEYS)
    rel_s = max(abs(ce.std[k] - ps[k]) / max(abs(ps[k]), 1e-300) for k, _, _ in _KEYS)
    return [f"`data/thesis-sim.csv`: the plain estimate is consistent "
            f"({ce.details['solver']}); largest relative difference of the consistent "
            f"estimate from it {rel:.1e} (values) and {rel_s:.1e} (standard errors), "
            f"active constraints: {', '.join(ce.active_constraints) or 'none'} "
            f"({dt * 1e3:.1f} ms)."]


def generate() -> str:
    truth = _truth(ROOT / "data" / "thesis-experiment.truth.json")
    out = ["### The simulated log: consistent already", ""]
    out += _equal_on_sim()
    whole = _Fit("data/thesis-experiment.csv")
    out += ["", "### The experiment, whole log", "",
            "`loadid estimate data/thesis-experiment.csv --consistent` and "
            "`--prior box:0.12,0.84,0.10`:", ""]
    out += _table(whole.estimate, [("--consistent", whole.consistent()),
                                   ("--prior box", whole.consistent(BAR))], truth)
    for title, seg in (("The experiment, dynamic part (`--segment 50:`)", (50.0, math.inf)),
                       ("The experiment, static part (`--segment 0:50`)", (0.0, 50.0))):
        fit = _Fit("data/thesis-experiment.csv", seg)
        out += ["", f"### {title}", ""]
        out += _table(fit.estimate, [("--prior box", fit.consistent(BAR))], truth)
    return "\n".join(out) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--print", action="store_true", help="print instead of rewriting")
    args = parser.parse_args()
    block = generate()
    if args.print:
        print(block)
        return
    text = DOC.read_text(encoding="utf-8")
    a, b = text.index(BEGIN) + len(BEGIN), text.index(END)
    DOC.write_text(text[:a] + "\n" + block + text[b:], encoding="utf-8")
    print(f"wrote {DOC.relative_to(ROOT)}")


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    main()
