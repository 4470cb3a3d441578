"""Regenerate the example reports in ``reports/`` from the bundled logs, in one command.

Run from the repository root (a few minutes on two cores)::

    python scripts/make_reports.py

It writes, with ``loadid report`` itself (the click command, not a copy of it):

- ``reports/thesis-sim/``: ``data/thesis-sim.csv`` with its truth, the figure-2.6 baseline (the
  same preset simulated with the estimator off and 20 %-off nominal parameters, made here with
  ``loadid_cli.simulate`` into ``build/make_reports/``) and the excitation-study table;
- ``reports/thesis-experiment/``: ``data/thesis-experiment.csv`` with its truth and the
  sequences ``static=0:50`` and ``dynamic=50:``, default (net) model, and the bar's own
  dimensions as a box prior (``--prior box:0.12,0.84,0.10``), so that it has a
  ``payload.urdf.xml`` from the physically consistent estimate;
- ``reports/thesis-experiment-stacked/``: the same with ``--model stacked``, the report's
  formulation (2.11), whose per-sensor offsets are figures 2.11–2.12.

A log missing from ``data/`` is simulated from its preset into ``build/make_reports/`` too
(what ``scripts/make_data.py`` writes to ``data/``). Every number and figure comes from the code.

Then the "What they show" part of ``docs/report.md`` is rewritten from the reports'
``results.json`` (``scripts/report_numbers.py``), when the reports are written to ``reports/``.

Each report also gets ``report.pdf`` (``loadid report --pdf``), and ``docs/report-page.png``
is a screenshot of the top of ``reports/thesis-sim/index.html`` at 1280 px, for
``docs/report.md``; both need a headless Chromium (``apt-get install chromium``), and
``--no-pdf`` skips them.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from PIL import Image
from report_numbers import main as report_numbers  # scripts/ is on the path when run

from loadid_cli.cli import main as loadid
from loadid_cli.report.browser import screenshot
from loadid_cli.simulate.engine import simulate
from loadid_cli.simulate.output import write_log, write_truth
from loadid_cli.simulate.scenario import load_scenario

__all__ = ["main", "REPORTS", "SCREENSHOT"]

ROOT = Path(__file__).resolve().parents[1]
#: The screenshot of the page in docs/report.md: report, file, window size (px).
SCREENSHOT = ("thesis-sim", ROOT / "docs" / "report-page.png", (1280, 1700))

#: Report folder, preset log, and the extra arguments of ``loadid report``.
REPORTS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("thesis-sim", "thesis-sim", ("--study", "excitation", "--baseline", "{baseline}")),
    # the simulated bar's own dimensions as a box prior: payload.urdf.xml from the consistent
    # estimate (docs/consistent.md)
    ("thesis-experiment", "thesis-experiment",
     ("--sequence", "static=0:50", "--sequence", "dynamic=50:",
      "--prior", "box:0.12,0.84,0.10")),
    ("thesis-experiment-stacked", "thesis-experiment",
     ("--sequence", "static=0:50", "--sequence", "dynamic=50:", "--model", "stacked",
      "--title", "Identification report: thesis-experiment.csv, stacked model (2.11)")),
)


def _simulated(name: str, tmp: Path, **overrides) -> tuple[Path, Path]:
    tag = name + ("-fixed" if overrides else "")
    log, truth = tmp / f"{tag}.csv", tmp / f"{tag}.truth.json"
    t0 = time.perf_counter()
    result = simulate(load_scenario(name, **overrides))
    write_log(result, log)
    write_truth(result, truth)
    print(f"simulated {tag} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return log, truth


def _run(args: list[str]) -> None:
    print("loadid " + " ".join(args), file=sys.stderr)
    loadid.main(args=args, prog_name="loadid", standalone_mode=False)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT / "data",
                        help="folder of the bundled logs (default: data/)")
    parser.add_argument("--out", type=Path, default=ROOT / "reports",
                        help="folder of the reports (default: reports/)")
    parser.add_argument("--only", choices=[r[0] for r in REPORTS], action="append",
                        help="make only this report (repeatable)")
    parser.add_argument("--no-pdf", action="store_true",
                        help="no report.pdf and no screenshot (no browser needed)")
    args = parser.parse_args(argv)
    os.chdir(ROOT)  # the reports name the bundled logs by their path in the repository
    todo = [r for r in REPORTS if not args.only or r[0] in args.only]
    # simulated logs go to build/ (ignored by git) under a fixed name, so that the reports
    # name them the same way at every run
    tmp = Path("build") / "make_reports"
    tmp.mkdir(parents=True, exist_ok=True)
    logs: dict[str, tuple[Path, Path]] = {}
    for _, preset, _ in todo:
        if preset in logs:
            continue
        log, truth = args.data / f"{preset}.csv", args.data / f"{preset}.truth.json"
        if log.resolve().is_relative_to(ROOT):
            log, truth = log.resolve().relative_to(ROOT), truth.resolve().relative_to(ROOT)
        logs[preset] = (log, truth) if log.is_file() and truth.is_file() else \
            _simulated(preset, tmp)
    baseline = None
    for folder, preset, extra in todo:
        if "{baseline}" in extra and baseline is None:
            baseline, _ = _simulated(preset, tmp, estimator=False, nominal_error=0.2)
        log, truth = logs[preset]
        rel = [str(baseline) if a == "{baseline}" else a for a in extra]
        pdf = [] if args.no_pdf else ["--pdf"]
        _run(["report", str(log), "--truth", str(truth), *rel, *pdf, "-o",
              str(args.out / folder), "--quiet"])
    name, png, (width, height) = SCREENSHOT
    if not args.no_pdf and any(r[0] == name for r in todo):
        _screenshot(args.out / name / "index.html", png, width, height)
    if args.out.resolve() == (ROOT / "reports").resolve():
        report_numbers(["--reports", str(args.out)])  # the numbers of docs/report.md


def _screenshot(page: Path, png: Path, width: int, height: int) -> None:
    """The top of the page as a reader sees it, reduced to a palette PNG (small in git)."""
    screenshot(page, png, width=width, height=height)
    Image.open(png).convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT,
                                            dither=Image.Dither.NONE).save(png, optimize=True)
    print(f"wrote {png.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()
