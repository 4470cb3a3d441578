"""Write the "What they show" part of ``docs/report.md`` from the committed reports' numbers.

Run from the repository root (``scripts/make_reports.py`` runs it after the reports)::

    python scripts/report_numbers.py           # rewrite the marked part of docs/report.md
    python scripts/report_numbers.py --check   # exit 1 when it is not what the reports say

Every number of the part between the markers :data:`BEGIN` and :data:`END` is read from
``reports/<name>/results.json``; nothing is typed in. A report that is missing is left out.
The only numbers that are not ours are the thesis's, quoted as such.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from loadid_cli._atomic import write_text_atomic

__all__ = ["BEGIN", "END", "what_they_show", "update", "main"]

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "report.md"
REPORTS = ROOT / "reports"
BEGIN = ("<!-- BEGIN what-they-show: written by scripts/report_numbers.py from "
         "reports/*/results.json -->")
END = "<!-- END what-they-show -->"
_MASS_COM = ("m", "c_x", "c_y", "c_z")


def _pct(x: float) -> str:
    return f"{100 * abs(x):.2g} %"


def _mm(x: float) -> str:
    return f"{1e3 * x:.2g} mm"


def _fmt(x: float, digits: int = 2) -> str:
    return f"{x:.{digits}g}"


def _names(names: list[str]) -> str:
    return ", ".join(f"`{n}`" for n in names)


def _excitation(rep: dict[str, Any]) -> str:
    """Which stretches are shaded as not exciting, named after the sequence they cover."""
    series = rep["observability"].get("series")
    if series is None:
        return "no persistent-excitation series"
    bad = series["unexciting"]
    if not bad:
        return "no unexciting window"
    seqs = rep["settings"].get("sequences") or {}
    end = rep["data"]["used_span"][1]
    out = []
    for a, b in bad:
        name = next((n for n, (s, e) in seqs.items()
                     if math.isclose(a, s) and math.isclose(b, end if e is None else e)), None)
        out.append(f"the {name} sequence ({_fmt(a)}–{_fmt(b)} s)" if name
                   else f"{_fmt(a)}–{_fmt(b)} s")
    return " and ".join(out) + (" is" if len(out) == 1 else " are") + " shaded as not exciting"


def _errors(rep: dict[str, Any], found: bool = False) -> str:
    e = rep["errors"]["estimate"]
    if found:
        return (f"the mass and centre of mass are found ({_pct(e['mass_relative'])} and "
                f"{_mm(e['com_norm'])} off)")
    return (f"the batch estimate is {_pct(e['mass_relative'])} off the true mass and "
            f"{_mm(e['com_norm'])} off the centre of mass")


def _rls(rep: dict[str, Any]) -> str | None:
    """How far RLS ends from batch (in batch standard errors) and when it settles."""
    runs = rep["rls"]["runs"]
    if len(runs) != 1:
        return None
    rows = {r["key"]: r for r in next(iter(runs.values()))["rows"]}
    gap = max(abs(rows[k]["rls"] - rows[k]["batch"]) / rows[k]["batch_std"] for k in _MASS_COM)
    times = [rows[k]["convergence_time"] for k in _MASS_COM]
    settle = ("never settles within the tolerances above for the mass and centre of mass"
              if None in times else
              f"settles within the tolerances above after {_fmt(max(times))} s for the mass "
              "and centre of mass (the thesis quotes about 2 s)")
    return ("RLS ends on the batch estimate (mass and centre of mass within "
            f"{gap:.1g} of a batch standard error) and " + settle)


def _tracking(rep: dict[str, Any]) -> str | None:
    runs = (rep.get("tracking") or {}).get("runs") or {}
    if "baseline" not in runs:
        return None
    return (f"the RMS error of ω is {_fmt(runs['with the estimator']['rms_error_norm'])} rad/s "
            f"with the estimator and {_fmt(runs['baseline']['rms_error_norm'], 3)} rad/s with "
            "the fixed 20 %-off parameters")


def _validation(rep: dict[str, Any]) -> str | None:
    v = rep.get("validation")
    if v is None:
        return None
    verdict = ("nothing is flagged" if v["ok"] else
               f"{len(v['flags'])} misfit(s) are flagged")
    lo, hi = min(v["ratio"].values()), max(v["ratio"].values())
    return (f"on the {_pct(v['fraction'])} held out (`--holdout`), the residual is "
            f"{_fmt(lo)}–{_fmt(hi)} times the noise level on every axis and {verdict}")


def _inertia(results: dict[str, Any], rep: dict[str, Any]) -> str:
    unobs = [n for n in results["unobservable"] if n.startswith("I_")]
    cons = results["physical_consistency"]["ok"]
    if unobs:
        text = f"the inertia is not: {_names(unobs)} are unobservable"
    elif cons is False:
        text = "the inertia estimate is not physically consistent"
    else:
        return "the inertia is found too"
    c = results.get("consistent")
    truth = (rep.get("truth") or {}).get("values") or {}
    if c is not None and rep["urdf"].get("file") and all(
            f"I_{a}" in truth for a in ("xx", "yy", "zz")):
        true_diag = [truth[f"I_{a}"] for a in ("xx", "yy", "zz")]
        est_diag = [c["inertia_com"][k][k] for k in range(3)]
        worst = max(abs(e - t) for e, t in zip(est_diag, true_diag, strict=True))
        text += (f" (\"far from the real values\", as the thesis found). With the bar's own "
                 f"dimensions as a box prior (`{c['prior']['source']}`), the physically "
                 "consistent estimate (`consistent`) is complete and gives `payload.urdf.xml`: "
                 "its moments of inertia about the centre of mass are off by up to "
                 f"{_pct(worst / max(true_diag))} of the largest true moment")
    else:
        text += ", hence no URDF, as the thesis found (\"far from the real values\")"
    return text


def _stacked(results: dict[str, Any], rep: dict[str, Any]) -> str:
    d = results["details"]
    out = (f"the stacked model (2.11) on the same log puts the centre of mass "
           f"{_mm(rep['errors']['estimate']['com_norm'])} off")
    if "internal_wrench_rms" in d:
        out += (", a bias that its standard errors do not cover. The simulated grasp carries a "
                "small internal wrench, which (2.11) assumes away. Sample by sample it is "
                f"{'below' if d['internal_wrench_rms'] < d['internal_wrench_noise'] else 'above'}"
                f" the noise ({_fmt(d['internal_wrench_rms'])} against "
                f"{_fmt(d['internal_wrench_noise'])}, N or N·m RMS: "
                "`details.internal_wrench_rms` and `details.internal_wrench_noise`), but it is "
                "correlated with the motion")
    if "stacked_vs_net_max_z" in d:
        out += (", so `loadid estimate --model stacked` also fits the net model on the same "
                "samples and warns when the two differ by more than four combined standard "
                f"errors (here {_fmt(d['stacked_vs_net_max_z'])}, "
                "`details.stacked_vs_net_max_z`). The net model is not biased by internal "
                "wrenches; this is why `net` is the default for several sensors")
    return out


def _sentence(parts: list[str | None]) -> str:
    return "; ".join(p for p in parts if p) + "."


def _bullet(name: str, body: str) -> str:
    """A markdown bullet wrapped at 100 columns."""
    words = f"- `{name}`: {body}".split(" ")
    lines, line = [], ""
    for w in words:
        if line and len(line) + 1 + len(w) > 100:
            lines.append(line)
            line = "  " + w
        else:
            line = f"{line} {w}" if line else w
    return "\n".join([*lines, line])


def what_they_show(reports: Path = REPORTS) -> str:
    """The markdown list, one bullet per committed report, from its ``results.json``."""
    def read(name: str) -> dict[str, Any] | None:
        p = reports / name / "results.json"
        return json.loads(p.read_text()) if p.is_file() else None

    out = ["What they show (every number below is read from the `results.json` beside each",
           "page by `scripts/report_numbers.py`):", ""]
    sim = read("thesis-sim")
    if sim is not None:
        rep = sim["report"]
        obs = ("every parameter observable" if not sim["unobservable"]
               else f"unobservable: {_names(sim['unobservable'])}")
        out.append(_bullet("thesis-sim", _sentence(
            [f"{obs}, {_excitation(rep)}", _errors(rep), _rls(rep), _tracking(rep),
             _validation(rep)])))
    exp = read("thesis-experiment")
    if exp is not None:
        rep = exp["report"]
        out.append(_bullet("thesis-experiment", _sentence(
            [_excitation(rep) + f"; over the whole log O = {_fmt(rep['observability']['O'])} "
             "in raw units (the thesis quotes O = 0.21 for its experiment)",
             _errors(rep, found=True),
             _inertia(exp, rep), _validation(rep)])))
    stk = read("thesis-experiment-stacked")
    if stk is not None:
        rep = stk["report"]
        out.append(_bullet("thesis-experiment-stacked", _sentence(
            [_stacked(stk, rep), _validation(rep)])))
    return "\n".join(out) + "\n"


def update(doc: str, part: str) -> str:
    """``doc`` with the text between :data:`BEGIN` and :data:`END` replaced by ``part``."""
    try:
        head, rest = doc.split(BEGIN + "\n", 1)
        _, tail = rest.split(END, 1)
    except ValueError:
        raise SystemExit(f"{DOC}: the markers {BEGIN!r} … {END!r} are missing") from None
    return f"{head}{BEGIN}\n{part}{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reports", type=Path, default=REPORTS)
    parser.add_argument("--doc", type=Path, default=DOC)
    parser.add_argument("--check", action="store_true",
                        help="do not write; exit 1 when the doc is not up to date")
    args = parser.parse_args(argv)
    old = args.doc.read_text()
    new = update(old, what_they_show(args.reports))
    if args.check:
        if new != old:
            print(f"{args.doc} is not what {args.reports}/*/results.json say: run "
                  "python scripts/report_numbers.py", file=sys.stderr)
            return 1
        return 0
    if new != old:
        write_text_atomic(args.doc, new)
        print(f"wrote {args.doc}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
