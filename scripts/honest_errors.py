"""Print the numbers of issue 10: the bundled logs' determined parameters and the Monte-Carlo
table of z-scores over the log classes of ``tests/estimators/test_honest.py``.

Run from the repository root::

    python scripts/honest_errors.py [--logs 960] [--class misfit] [--write]

``--write`` puts the table into docs/method.md (between the ``honest-errors`` markers).
Besides the RMS over all the logs, the table gives the sampling spread of one number's RMS
over batches of 48 logs (the count issue 10 names) and how many of those batches have some
number outside [0.8, 1.25]: with exact standard errors that happens by chance alone.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from loadid_cli._fmt import format_value  # noqa: E402
from loadid_cli.estimators.base import make_problem  # noqa: E402
from loadid_cli.estimators.batch import BatchLeastSquares  # noqa: E402
from loadid_cli.estimators.sequences import Sequence, restrict_to_sequence  # noqa: E402
from loadid_cli.io import read_csv  # noqa: E402
from tests.estimators.test_honest import CLASSES, class_z_scores  # noqa: E402


def _bundled() -> None:
    rec = read_csv(ROOT / "data" / "thesis-experiment.csv")
    problem = make_problem(rec)
    cases = {
        "whole log": problem,
        "--segment 50:": make_problem(rec, segment=(50.0, np.inf)),
        "--sequence static=0:50": restrict_to_sequence(problem, Sequence("static", 0, 50)),
    }
    for label, prob in cases.items():
        est = BatchLeastSquares().fit(prob)
        q = est.quantities()
        com, sd = q["values"]["com"], q["std"]["com"]
        mass = format_value(float(q["values"]["mass"]), float(q["std"]["mass"]))
        coms = ", ".join(format_value(c * 1e3, s * 1e3) for c, s in zip(com, sd, strict=True))
        print(f"thesis-experiment {label}: mass {mass} kg; com {coms} mm; null: "
              + (", ".join(est.unobservable) or "none"))
        for c in est.combinations:
            print(f"    determined: {c.expression} = {c.value:.4g} ± {c.std:.2g}")


BATCH = 48
LOW, HIGH = 0.8, 1.25
BEGIN = "<!-- honest-errors:begin (scripts/honest_errors.py --write) -->"
END = "<!-- honest-errors:end -->"


def _class_row(kind: str, n_logs: int) -> str:
    z, names = class_z_scores(kind, n_logs)
    keep = np.mean(np.isfinite(z), axis=0) >= 0.8
    z = z[:, keep]
    rms = np.sqrt(np.nanmean(z**2, axis=0))
    pooled = float(np.sqrt(np.nanmean(z**2)))
    batches = [np.sqrt(np.nanmean(z[b * BATCH:(b + 1) * BATCH] ** 2, axis=0))
               for b in range(n_logs // BATCH)]
    spread = float(np.mean(np.std(batches, axis=0))) if len(batches) > 1 else float("nan")
    outside = sum(bool(np.any((r < LOW) | (r > HIGH))) for r in batches)
    worst = np.array(names)[keep][np.argmax(np.abs(rms - 1))]
    return (f"| {kind} | {n_logs} | {int(np.sum(keep))} | {pooled:.3f} | {rms.min():.2f}–"
            f"{rms.max():.2f} ({worst} {rms[np.argmax(np.abs(rms - 1))]:.2f}) | {spread:.3f} | "
            f"{outside} of {len(batches)} |")


def _monte_carlo(n_logs: int, kinds: list[str]) -> str:
    lines = [
        f"RMS of (estimate − truth)/std over {n_logs} logs per class (numbers reported in at "
        f"least 80 % of the logs), and over batches of {BATCH} logs:",
        "",
        f"| class | logs | numbers | pooled RMS | per number (farthest from 1) | spread of a "
        f"number's RMS over {BATCH} logs | {BATCH}-log batches with a number outside "
        f"[{LOW}, {HIGH}] |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind in kinds:
        lines.append(_class_row(kind, n_logs))
        print(lines[-1], file=sys.stderr, flush=True)
    return "\n".join(lines)


def _write(table: str) -> None:
    path = ROOT / "docs" / "method.md"
    text = path.read_text(encoding="utf-8")
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{path}: no honest-errors markers ({BEGIN} … {END})")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(f"{head}{BEGIN}\n{table}\n{END}{tail}", encoding="utf-8")
    tmp.replace(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--logs", type=int, default=960, help="logs per class")
    parser.add_argument("--class", dest="kinds", action="append", choices=sorted(CLASSES),
                        help="only this class (repeatable)")
    parser.add_argument("--write", action="store_true",
                        help="write the table into docs/method.md")
    args = parser.parse_args()
    kinds = args.kinds or list(CLASSES)
    if not args.write:
        _bundled()
    table = _monte_carlo(args.logs, kinds)
    print(table)
    if args.write:
        _write(table)


if __name__ == "__main__":
    main()
