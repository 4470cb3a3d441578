"""Produce every number of docs/compensation.md: compensation and validation on the bundled logs.

Run from the repository root (about a minute on two cores; the contact run is simulated)::

    python scripts/compensation_example.py > /tmp/compensation.md

Everything goes through the code paths of ``loadid compensate``, ``loadid validate`` and
``loadid estimate --holdout``: :func:`loadid_cli.compensate.compensate_recording`,
:func:`loadid_cli.validate.validate_recording`, :func:`loadid_cli.validate.split_problem` and
:func:`loadid_cli.validate.holdout_validation`.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from loadid_cli._json import to_jsonable
from loadid_cli.compensate import (
    WRENCH_AXES,
    PayloadParameters,
    compensate_recording,
    net_noise_std,
    read_parameters,
)
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.io import load
from loadid_cli.validate import holdout_validation, split_problem, validate_recording

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
CONTACT = {"t": [5.0, 8.0], "force": [0.0, 0.0, -10.0], "torque": [0.0, 0.0, 0.0]}


def _row(label: str, values, fmt: str = "{:.3f}") -> str:
    return f"| {label} | " + " | ".join(fmt.format(v) for v in values) + " |"


def _head(first: str) -> list[str]:
    return [f"| {first} | " + " | ".join(WRENCH_AXES) + " |",
            "| --- |" + " ---: |" * len(WRENCH_AXES)]


def _noise(truth_path: Path, comp) -> np.ndarray:
    tr = json.loads(truth_path.read_text())
    return net_noise_std(comp.grasp, {n: np.array(v["noise_std"]) for n, v in
                                      tr["sensors"].items()})


def _sigmas(truth_path: Path) -> str:
    tr = json.loads(truth_path.read_text())
    return "; ".join(f"{n} " + ", ".join(f"{x:.4g}" for x in v["noise_std"])
                     for n, v in tr["sensors"].items())


def _estimate(rec, segment=None) -> PayloadParameters:
    est = BatchLeastSquares().fit(make_problem(rec, segment=segment))
    return PayloadParameters.from_dict(to_jsonable(est.to_dict()), "estimate")


def truth_section() -> list[str]:
    rec = load(DATA / "thesis-sim.csv")
    truth = DATA / "thesis-sim.truth.json"
    comp_t = compensate_recording(rec, read_parameters(truth))
    comp_e = compensate_recording(rec, _estimate(rec))
    comp_s = compensate_recording(rec, read_parameters(truth), static_only=True)
    sd = _noise(truth, comp_t)

    def rms(c):
        return np.sqrt(np.mean(c.external ** 2, axis=0))

    r_t, r_e = rms(comp_t) / sd, rms(comp_e) / sd
    out = ["### Compensating the bundled two-arm log (`data/thesis-sim.csv`)", "",
           "RMS of the net external wrench over the whole log, divided by the deviation that the "
           "simulated sensor noise has on the net wrench (`net_noise_std`: "
           f"`√diag Σᵢ X₁ᵢ diag(σᵢ²) X₁ᵢᵀ`; σᵢ from the truth file: {_sigmas(truth)}):", "",
           *_head("compensated with"),
           _row("noise deviation on the net wrench (N, N·m)", sd, "{:.4f}"),
           _row("true parameters: RMS / noise", r_t),
           _row("`loadid estimate` of the same log: RMS / noise", r_e),
           _row("estimate against truth: relative difference (%)", 100 * (r_e / r_t - 1),
                "{:+.2f}"),
           _row("`--static-only` (true parameters): RMS (N, N·m)", rms(comp_s), "{:.3g}"),
           ""]
    return out


def contact_section() -> list[str]:
    from loadid_cli.simulate.engine import simulate
    from loadid_cli.simulate.output import write_log, write_truth
    from loadid_cli.simulate.scenario import Overrides, load_scenario

    sc = load_scenario("thesis-sim", Overrides(duration=12.0, contacts=(CONTACT,)))
    result = simulate(sc)
    with tempfile.TemporaryDirectory() as d:
        log, tr = Path(d) / "contact.csv", Path(d) / "contact.truth.json"
        write_log(result, log)
        write_truth(result, tr)
        rec = load(log)
        comp = compensate_recording(rec, read_parameters(tr))
        sd = _noise(tr, comp)
    cw = np.column_stack([rec.extras[f"contact.{a}"] for a in WRENCH_AXES])
    inv = rec.reference_stream.rotation.inv()
    expected = np.hstack([inv.apply(cw[:, :3]), inv.apply(cw[:, 3:])])
    z = (comp.external - expected) / sd
    on = (rec.t >= CONTACT["t"][0]) & (rec.t < CONTACT["t"][1])
    world = rec.reference_stream.rotation.apply(comp.external[:, :3])
    out = ["### A known contact (`loadid simulate --preset thesis-sim --duration 12 "
           "--contact \"t=5:8,f=0,0,-10\"`)", "",
           "The net external wrench compensated with the true parameters, against the logged "
           "contact (`contact.*`, world axes, rotated into the reference frame); errors in "
           "units of the noise deviation on the net wrench:", "",
           *_head("")]
    for label, part in (("while the contact acts (5–8 s)", on), ("elsewhere", ~on)):
        out += [_row(f"{label}: mean error / noise", z[part].mean(axis=0), "{:+.3f}"),
                _row(f"{label}: RMS error / noise", np.sqrt(np.mean(z[part] ** 2, axis=0))),
                _row(f"{label}: share of samples within 3 noise deviations (%)",
                     100 * np.mean(np.abs(z[part]) < 3, axis=0), "{:.1f}")]
    f_on = world[on].mean(axis=0)
    f_off = world[~on].mean(axis=0)
    out += ["", f"Mean compensated force in world axes while the contact acts: "
            f"({f_on[0]:+.3f}, {f_on[1]:+.3f}, {f_on[2]:+.3f}) N (logged: (0, 0, −10) N); "
            f"elsewhere: ({f_off[0]:+.3f}, {f_off[1]:+.3f}, {f_off[2]:+.3f}) N.", ""]
    return out


def validation_section() -> list[str]:
    rec = load(DATA / "thesis-sim.csv")
    first = _estimate(rec, segment=(-np.inf, 15.0))
    second = np.flatnonzero(rec.t >= 15.0)
    good = validate_recording(rec, first, index=second)
    bad = validate_recording(rec, first.scaled(1.2), index=second)
    out = ["### Held-out validation (`loadid validate`)", "",
           "Estimate on 0–15 s of `data/thesis-sim.csv` (`loadid estimate --segment :15`), "
           "validated on 15–30 s (`loadid validate --segment 15:`); then the same with θ "
           "multiplied by 1.2:", "",
           *_head(""),
           _row("estimate: residual RMS / noise", good.ratio, "{:.2f}"),
           _row("estimate: motion R²", good.motion_r2),
           _row("θ × 1.2: residual RMS / noise", bad.ratio, "{:.1f}"),
           _row("θ × 1.2: motion R²", bad.motion_r2),
           "",
           f"Flags: {len(good.flags)} for the estimate, {len(bad.flags)} for θ × 1.2 (every "
           f"axis over the ratio limit {bad.ratio_limit:g} and following the motion), so "
           "`--require-ratio 1.5` exits with code 3 on the latter.", ""]
    exp = load(DATA / "thesis-experiment.csv")
    static = _estimate(exp, segment=(-np.inf, 25.0))
    unobs = [n for n, x in static.values().items() if not np.isfinite(x)]
    rows = []
    for label, sel in (("25–50 s (static, held out)", (exp.t >= 25.0) & (exp.t < 50.0)),
                       ("50–100 s (swinging)", exp.t >= 50.0)):
        v = validate_recording(exp, static, index=np.flatnonzero(sel))
        rows.append(_row(f"{label}: ratio", v.ratio, "{:.2f}"))
    out += ["An estimate from a static stretch (0–25 s of `data/thesis-experiment.csv`) leaves "
            f"{', '.join(unobs)} unobservable. `validate` predicts with them set from the "
            f"estimate's {len(static.combinations)} identifiable combination(s) (minimum norm, "
            "with a warning) and checks whether that holds:", "", *_head(""), *rows, ""]
    out += ["### `loadid estimate --holdout 0.2` on the bundled logs", "",
            "Fitted on the rest of the log (with a gap of one Savitzky–Golay window around "
            "each held-out block), checked on 5 contiguous blocks holding 20 % of it:", "",
            *_head("log")]
    notes: list[str] = []
    for name in ("thesis-sim", "thesis-experiment"):
        r = load(DATA / f"{name}.csv")
        problem = make_problem(r)
        fit, held = split_problem(problem, 0.2)
        est = BatchLeastSquares().fit(fit)
        h = holdout_validation(fit, est, held, fraction=0.2)
        if h.validation is None:
            reason = h.reason.replace(f"{ROOT}/", "").split("; --static-only")[0]
            notes.append(f"`{name}`: not checked: {reason}.")
        else:
            out.append(_row(f"`{name}` ({held.size} held-out samples): ratio",
                            h.validation.ratio, "{:.2f}"))
    out += ["", *notes, ""] if notes else [""]
    return out


def main() -> str:
    return "\n".join(truth_section() + contact_section() + validation_section())


if __name__ == "__main__":
    print(main())
