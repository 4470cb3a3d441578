"""Golden outputs of the CLI on the bundled logs.

Every number that ``estimate``, ``observability``, ``study`` and ``report`` print on the bundled
logs is pinned here, so that a refactor that should not change them cannot change them silently.
The files in ``tests/golden/`` were written by this module before the architecture refactor
(``LOADID_REGEN_GOLDEN=1 pytest tests/test_golden.py``); regenerate them only for a change that is
meant to change the numbers, and say which in the commit.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest
from click.testing import CliRunner

from loadid_cli.cli import main

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = Path(__file__).resolve().parent / "golden"
REGEN = os.environ.get("LOADID_REGEN_GOLDEN") == "1"

SIM = "data/thesis-sim.csv"
EXP = "data/thesis-experiment.csv"

# name -> argv (stdout is JSON); the report cases write results.json into a temporary folder.
JSON_CASES: dict[str, list[str]] = {
    "estimate_sim": ["estimate", SIM, "--json"],
    "estimate_sim_single": ["estimate", SIM, "--model", "single", "--json"],
    "estimate_sim_stacked": ["estimate", SIM, "--model", "stacked", "--json"],
    "estimate_sim_nooffsets": ["estimate", SIM, "--no-offsets", "--json"],
    "estimate_sim_rls": ["estimate", SIM, "--method", "rls", "--memory", "5", "--json"],
    "estimate_sim_gradient": ["estimate", SIM, "--method", "gradient", "--json"],
    "estimate_exp": ["estimate", EXP, "--json"],
    "estimate_exp_stacked": ["estimate", EXP, "--model", "stacked", "--json"],
    "estimate_exp_dynamic": ["estimate", EXP, "--segment", "50:", "--json"],
    "estimate_exp_sequences": [
        "estimate", EXP, "--sequence", "static=0:50", "--sequence", "dynamic=50:", "--json",
    ],
    "observability_sim": ["observability", SIM, "--json"],
    "observability_sim_norm": [
        "observability", SIM, "--scaling", "normalized", "--window", "5", "--json",
    ],
    "observability_exp": ["observability", EXP, "--json"],
    "study_excitation": ["study", "excitation", "--json"],
}
TEXT_CASES: dict[str, list[str]] = {
    "estimate_sim_text": ["estimate", SIM],
    "estimate_exp_text": ["estimate", EXP],
    "observability_sim_text": ["observability", SIM],
}
REPORT_CASES: dict[str, list[str]] = {
    "report_sim": ["report", SIM, "--truth", "data/thesis-sim.truth.json", "--quiet"],
    "report_exp": [
        "report", EXP, "--truth", "data/thesis-experiment.truth.json",
        "--sequence", "static=0:50", "--sequence", "dynamic=50:", "--quiet",
    ],
}

#: cases of several seconds each, run by ``pytest -m slow`` (CI runs both sets); the report
#: cases are all slow (test_report_results_are_unchanged)
SLOW_CASES = {"study_excitation"}

REL = 1e-8
ABS = 1e-10
#: Rounding diagnostics (the last correction of the iterative refinement, in units of the
#: scales): their value is rounding noise that any reordering of sums changes. They are
#: checked to stay at the rounding level, not against their recorded digits.
ROUNDING_KEYS = {"refinement_step"}
ROUNDING_LEVEL = 1e-6


def _run(argv: list[str], monkeypatch) -> str:
    monkeypatch.chdir(ROOT)
    result = CliRunner().invoke(main, argv, catch_exceptions=False)
    assert result.exit_code == 0, (argv, result.output)
    return result.stdout


def _compare(got, want, where: str = "$") -> None:
    if isinstance(want, dict):
        assert isinstance(got, dict), where
        assert sorted(got) == sorted(want), f"{where}: keys {sorted(got)} != {sorted(want)}"
        for key in want:
            _compare(got[key], want[key], f"{where}.{key}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{where}: length"
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _compare(g, w, f"{where}[{i}]")
    elif isinstance(want, bool) or want is None or isinstance(want, str):
        assert got == want, f"{where}: {got!r} != {want!r}"
    elif isinstance(want, int | float):
        assert isinstance(got, int | float) and not isinstance(got, bool), where
        if where.rsplit(".", 1)[-1] in ROUNDING_KEYS:
            assert abs(got) < ROUNDING_LEVEL and abs(want) < ROUNDING_LEVEL, f"{where}: {got!r}"
            return
        assert math.isclose(got, want, rel_tol=REL, abs_tol=ABS), f"{where}: {got!r} != {want!r}"
    else:  # pragma: no cover - JSON has no other types
        raise AssertionError(f"{where}: unexpected type {type(want)}")


def _check(name: str, got_text: str, suffix: str) -> None:
    path = GOLDEN / f"{name}{suffix}"
    if REGEN:
        GOLDEN.mkdir(exist_ok=True)
        path.write_text(got_text)
        pytest.skip(f"regenerated {path.name}")
    want_text = path.read_text()
    if suffix == ".json":
        _compare(json.loads(got_text), json.loads(want_text))
    else:
        assert got_text == want_text


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_CASES
                                  else n for n in sorted(JSON_CASES)])
def test_json_output_is_unchanged(name, monkeypatch):
    _check(name, _run(JSON_CASES[name], monkeypatch), ".json")


@pytest.mark.parametrize("name", sorted(TEXT_CASES))
def test_text_output_is_unchanged(name, monkeypatch):
    _check(name, _run(TEXT_CASES[name], monkeypatch), ".txt")


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(REPORT_CASES))
def test_report_results_are_unchanged(name, monkeypatch, tmp_path):
    out = tmp_path / "rep"
    _run([*REPORT_CASES[name], "-o", str(out)], monkeypatch)
    results = json.loads((out / "results.json").read_text())
    _check(name, json.dumps(results, indent=1, sort_keys=True) + "\n", ".json")
