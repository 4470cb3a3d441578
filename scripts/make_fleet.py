"""Make the demo fleet of ``loadid batch``, run the batch on it, and regenerate docs/batch.md.

    python scripts/make_fleet.py                 # 200 logs into /tmp, numbers into docs/batch.md
    python scripts/make_fleet.py --n 400 --out fleet-demo --no-docs

The logs are written to ``OUT/logs/<robot>/<start time>.csv`` and the batch to ``OUT/fleet``.
The section of docs/batch.md between the ``fleet-demo`` markers is rewritten with what the run
printed, and the figure of the robot whose payload changed is copied to docs/figures/.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from loadid_cli.errors import LoadidError  # noqa: E402
from loadid_cli.report.browser import screenshot  # noqa: E402
from loadid_cli.simulate.fleet import make_demo_fleet  # noqa: E402

DOC = ROOT / "docs" / "batch.md"
BEGIN, END = "<!-- fleet-demo:begin -->", "<!-- fleet-demo:end -->"


def _batch(logs: Path, out: Path, *extra: str) -> tuple[dict, float]:
    started = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "loadid_cli", "batch", str(logs), "-o",
                           str(out), "--json", "--quiet", *extra], cwd=ROOT,
                          capture_output=True, text=True, check=True)
    return json.loads(proc.stdout), time.perf_counter() - started


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="number of logs")
    ap.add_argument("--out", type=Path, default=None, help="folder [default: a temporary one]")
    ap.add_argument("--no-docs", action="store_true", help="leave docs/batch.md as it is")
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="loadid-fleet-"))
    logs, fleet = out / "logs", out / "fleet"
    shutil.rmtree(logs, ignore_errors=True)
    shutil.rmtree(fleet, ignore_errors=True)
    events = make_demo_fleet(logs, args.n)
    summary, seconds = _batch(logs, fleet, "--jobs", "2")
    again, again_s = _batch(logs, fleet, "--jobs", "2")
    lines = [
        f"Demo fleet: {events.n_logs} logs of {len(events.robots)} robots "
        f"({', '.join(events.robots)}), made by `python scripts/make_fleet.py`. Planted: the "
        f"payload of {events.change_robot} changes at `{events.change_log}`; the f_z offset of "
        f"{events.drift_robot}'s sensor drifts by {events.drift_per_log:g} N per log from "
        f"`{events.drift_from}` on.",
        "",
        f"`loadid batch logs -o fleet --jobs 2`: {summary['logs']} logs, "
        f"{summary['computed']} estimated, {len(summary['failed'])} failed, "
        f"{len(summary['flags'])} flagged, in {seconds:.1f} s. The rerun estimated "
        f"{again['computed']} and skipped {again['skipped']} in {again_s:.1f} s.",
        "",
        "| kind | robot | log | quantities (z) |",
        "| --- | --- | --- | --- |",
    ]
    for f in summary["flags"]:
        rel = Path(f["path"]).relative_to(logs).as_posix()
        qs = ", ".join(f"{q} ({z:g}σ)" for q, z in zip(f["quantities"], f["z"], strict=True))
        lines.append(f"| {f['kind']} | {f['robot']} | `{rel}` | {qs} |")
    figure = fleet / "figures" / f"fleet_{events.change_robot}.png"
    lines += ["", "The top of `fleet/index.html` in headless Chromium:", "",
              "![The fleet page: the flagged logs, then each robot's estimates over time]"
              "(figures/batch_fleet_page.png)", "",
              f"The figure of {events.change_robot} on that page:", "",
              f"![{events.change_robot}: estimates per log with ±2σ bars, the flagged change "
              "dashed](figures/batch_fleet.png)"]
    text = "\n".join(lines)
    print(text)
    if not args.no_docs:
        shutil.copy(figure, ROOT / "docs" / "figures" / "batch_fleet.png")
        try:
            screenshot(fleet / "index.html", ROOT / "docs" / "figures" / "batch_fleet_page.png",
                       width=1100, height=1400)
        except LoadidError as err:
            print(f"no screenshot of the fleet page: {err}", file=sys.stderr)
        doc = DOC.read_text(encoding="utf-8")
        doc = re.sub(re.escape(BEGIN) + ".*?" + re.escape(END),
                     lambda _: f"{BEGIN}\n{text}\n{END}", doc, flags=re.S)
        DOC.write_text(doc, encoding="utf-8")
        print(f"updated {DOC.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
