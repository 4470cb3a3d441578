"""What a fresh ``loadid`` process imports before it has work to do (start-up time)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

_PROBE = """
import json, sys
from click.testing import CliRunner
from loadid_cli.cli import main
r = CliRunner().invoke(main, sys.argv[1:])
heavy = ("scipy", "pandas", "numba", "matplotlib")
print(json.dumps({"exit": r.exit_code, "loaded": [m for m in heavy if m in sys.modules]}))
"""


@pytest.mark.parametrize("argv", [["--help"], ["simulate", "--help"]])
def test_help_imports_no_heavy_library(argv):
    """docs/simulate.md: ``--help`` imports numpy and click, not scipy, pandas or numba (a
    fresh process, since the test session has imported them all)."""
    out = subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True, text=True,
                         check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["exit"] == 0
    assert got["loaded"] == [], f"loadid {' '.join(argv)} imports {got['loaded']}"
