"""Print the numbers of issue 10: the bundled logs' determined parameters and the Monte-Carlo
table of z-scores over the log classes of ``tests/estimators/test_honest.py``.

Run from the repository root::

    python scripts/honest_errors.py [--logs 48]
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
from tests.estimators.test_honest import CLASSES  # noqa: E402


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


def _monte_carlo(n_logs: int) -> None:
    print(f"\nRMS of (estimate − truth)/std over {n_logs} logs per class "
          "(numbers reported in at least 80 % of the logs)")
    for kind, make in CLASSES.items():
        z = []
        names: tuple[str, ...] = ()
        for seed in range(n_logs):
            rec, theta = make(seed)
            est = BatchLeastSquares().fit(make_problem(rec, model="single"))
            names = est.parameter_names
            z.append(np.where(est.observable, (est.theta - theta) / est.std, np.nan))
        z = np.array(z)
        keep = np.mean(np.isfinite(z), axis=0) >= 0.8
        rms = np.sqrt(np.nanmean(z[:, keep] ** 2, axis=0))
        pooled = float(np.sqrt(np.nanmean(z[:, keep] ** 2)))
        print(f"  {kind:<11} pooled {pooled:.3f}; per parameter {rms.min():.2f} to "
              f"{rms.max():.2f}; " + " ".join(
                  f"{n}={r:.2f}" for n, r in zip(np.array(names)[keep], rms, strict=True)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--logs", type=int, default=48, help="logs per class")
    args = parser.parse_args()
    _bundled()
    _monte_carlo(args.logs)


if __name__ == "__main__":
    main()
