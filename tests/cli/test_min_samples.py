"""The README's promise on the fewest samples: enough equations for the parameters, at least 3."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from loadid_cli.cli import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("rows,model,code", [
    (2, "net", 2),      # 2 samples: fewer than 3
    (3, "net", 0),      # 3 × 6 equations for 16 parameters
    (2, "stacked", 2),  # 2 × 12 equations for 22 parameters
])
def test_fewest_samples(tmp_path, rows, model, code):
    frame = pd.read_csv(ROOT / "data" / "thesis-sim.csv", nrows=rows)
    log = tmp_path / "short.csv"
    frame.to_csv(log, index=False)
    result = CliRunner().invoke(main, ["estimate", str(log), "--model", model, "--json"])
    assert result.exit_code == code, result.output
    if code == 2:
        assert "sample" in result.stderr and "short.csv" in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1


def test_too_few_held_poses_says_poses_not_samples():
    # --poses on a log in motion: its few still stretches are the "samples"; the message must
    # count poses and point at --no-poses, not claim that a 3,000-sample log has 2 samples
    result = CliRunner().invoke(main, ["estimate", str(ROOT / "data" / "thesis-sim.csv"),
                                       "--poses", "--holdout", "0.2"])
    assert result.exit_code == 2, result.output
    assert "held pose(s)" in result.stderr and "--no-poses" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
