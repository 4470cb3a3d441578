"""The numbers of docs/report.md's "What they show" are read from the reports, not typed in."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("report_numbers",
                                               ROOT / "scripts" / "report_numbers.py")
rn = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rn)

NAMES = ("thesis-sim", "thesis-experiment", "thesis-experiment-stacked")
pytestmark = pytest.mark.skipif(
    not all((ROOT / "reports" / n / "results.json").is_file() for n in NAMES),
    reason="the committed reports are not in reports/")


def test_the_doc_says_what_the_committed_reports_say():
    # fails when reports/ is regenerated without scripts/report_numbers.py (make_reports runs it)
    assert rn.main(["--check"]) == 0


@pytest.fixture
def copies(tmp_path):
    for n in NAMES:
        (tmp_path / n).mkdir()
        shutil.copy(ROOT / "reports" / n / "results.json", tmp_path / n / "results.json")
    return tmp_path


def _text(folder: Path) -> str:
    """The generated part with its line breaks undone (bullets are wrapped at 100 columns)."""
    return " ".join(rn.what_they_show(folder).split())


def _edit(folder: Path, name: str, change) -> None:
    p = folder / name / "results.json"
    d = json.loads(p.read_text())
    change(d)
    p.write_text(json.dumps(d))


def test_a_changed_number_changes_the_text(copies):
    before = _text(copies)

    def change(d):
        d["report"]["errors"]["estimate"]["mass_relative"] = -0.0123
        d["report"]["tracking"]["runs"]["baseline"]["rms_error_norm"] = 0.4567
    _edit(copies, "thesis-sim", change)
    _edit(copies, "thesis-experiment-stacked",
          lambda d: d["details"].update(stacked_vs_net_max_z=12.34))
    after = _text(copies)
    assert after != before
    assert "1.2 % off the true mass" in after and "0.457 rad/s" in after
    assert "(here 12, `details.stacked_vs_net_max_z`)" in after


def test_a_validation_section_is_summarised(copies):
    ratio = {f"net.{a}": r for a, r in zip(("fx", "fy", "fz", "tx", "ty", "tz"),
                                           (0.91, 1.0, 1.02, 0.97, 1.07, 0.99), strict=True)}
    _edit(copies, "thesis-sim", lambda d: d["report"].update(validation={
        "fraction": 0.2, "ratio": ratio, "ok": True, "flags": []}))
    text = _text(copies)
    assert "on the 20 % held out (`--holdout`), the residual is 0.91–1.1 times" in text
    assert "nothing is flagged" in text


def test_update_replaces_only_the_marked_part():
    doc = f"before\n{rn.BEGIN}\nold 1.23\n{rn.END}\nafter 4.56\n"
    assert rn.update(doc, "new\n") == f"before\n{rn.BEGIN}\nnew\n{rn.END}\nafter 4.56\n"
    with pytest.raises(SystemExit, match="markers"):
        rn.update("no markers", "x")
