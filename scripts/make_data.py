"""Regenerate the bundled simulated logs and truth files in ``data/``, and print the figures
that ``docs/simulate.md`` quotes.

Usage::

    python scripts/make_data.py              # data/thesis-sim.* and data/thesis-experiment.*
    python scripts/make_data.py --compare    # also the figure 2.6 comparison (estimator on/off)
    python scripts/make_data.py --check      # only estimate the bundled logs against the truth
    python scripts/make_data.py --truth-only # only rewrite the *.truth.json (no simulation)

The logs are the built-in presets with their own seeds. thesis-sim is logged at 100 Hz (the
preset logs at 200 Hz) so that the Quick-start example stays under 5 MB; thesis-experiment at
its own 50 Hz.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.io import read_csv
from loadid_cli.simulate.engine import simulate, truth
from loadid_cli.simulate.output import write_log, write_truth
from loadid_cli.simulate.scenario import load_scenario

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]
#: log rates of the bundled files that differ from the presets' (Hz)
BUNDLED_RATES = {"thesis-sim": 100.0}


def _summary(name: str, result, seconds: tuple[float, float]) -> str:
    rms = result.tracking_rms
    return (f"{name}: {result.recording.n_samples} samples, simulated in {seconds[0]:.1f} s "
            f"of CPU ({seconds[1]:.1f} s wall clock); "
            f"RMS omega error {result.tracking_rms_norm:.4g} rad/s (x {rms[0]:.3g}, "
            f"y {rms[1]:.3g}, z {rms[2]:.3g}); drift {result.max_position_drift:.2e} m, "
            f"{result.max_angle_drift:.2e} rad; internal wrench RMS {result.internal_rms:.3g}")


def _scenario(name: str):
    """The preset at the bundled file's log rate (an override, so that the truth file's
    ``scenario`` states the rate of the log it describes)."""
    return load_scenario(name, output_rate=BUNDLED_RATES.get(name))


def _check(path: Path, truth: dict, segment: tuple[float, float] | None = None) -> str:
    est = BatchLeastSquares().fit(make_problem(read_csv(path), segment=segment)).to_dict()
    dm = (est["mass"] - truth["mass"]) / truth["mass"]
    dc = np.linalg.norm(np.subtract(est["com"], truth["com"]))
    largest = np.linalg.eigvalsh(np.asarray(truth["inertia_com"])).max()
    ic = np.asarray(est["inertia_com"], dtype=float)
    di = np.abs(ic - np.asarray(truth["inertia_com"])).max() / largest
    inertia = ("inertia unobservable" if not np.all(np.isfinite(ic))
               else f"inertia error {100 * di:.2f} % of the largest principal moment")
    seg = "" if segment is None else f" --segment {segment[0]:g}:"
    return (f"  loadid estimate {path.name}{seg} -> mass error {100 * dm:+.3f} %, com error "
            f"{1e3 * dc:.2f} mm, {inertia}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "data")
    parser.add_argument("--compare", action="store_true",
                        help="also run thesis-sim with fixed 20 %%-off parameters (figure 2.6)")
    parser.add_argument("--check", action="store_true",
                        help="only estimate the existing logs in --out against their truth")
    parser.add_argument("--truth-only", action="store_true",
                        help="only rewrite the truth files (the logs are left as they are)")
    args = parser.parse_args()
    if args.truth_only:
        for name in ("thesis-sim", "thesis-experiment"):
            write_truth(truth(_scenario(name)), args.out / f"{name}.truth.json")
            print(f"  {args.out / f'{name}.truth.json'}")
        return
    if args.check:
        for name in ("thesis-sim", "thesis-experiment"):
            known = json.loads((args.out / f"{name}.truth.json").read_text())
            start = float(known["scenario"].get("motion", {}).get("start", 0.0))
            print(_check(args.out / f"{name}.csv", known, (start, np.inf) if start else None))
        return
    for name in ("thesis-sim", "thesis-experiment"):
        sc = _scenario(name)
        t0, c0 = time.perf_counter(), time.process_time()
        result = simulate(sc)
        seconds = (time.process_time() - c0, time.perf_counter() - t0)
        log = args.out / f"{name}.csv"
        write_log(result, log)
        write_truth(result, args.out / f"{name}.truth.json")
        print(_summary(name, result, seconds))
        print(f"  {log}: {log.stat().st_size / 1e6:.2f} MB")
        if name == "thesis-sim":
            print(_check(log, result.truth.to_dict()))
        else:
            print(_check(log, result.truth.to_dict(), (sc.motion.start, np.inf)))
        if args.compare and name == "thesis-sim":
            t0, c0 = time.perf_counter(), time.process_time()
            fixed = simulate(load_scenario(name, estimator=False, nominal_error=0.2))
            seconds = (time.process_time() - c0, time.perf_counter() - t0)
            print(_summary("thesis-sim --estimator off --nominal-error 0.2", fixed, seconds))
            print(f"  figure 2.6: RMS omega tracking error {result.tracking_rms_norm:.4g} rad/s "
                  f"with the estimator, {fixed.tracking_rms_norm:.4g} rad/s with fixed 20 %-off "
                  f"parameters (ratio {fixed.tracking_rms_norm / result.tracking_rms_norm:.1f})")


if __name__ == "__main__":
    main()
