"""What a fresh ``loadid`` process imports before it has work to do (start-up time)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from loadid_cli.cli import _BLAS_THREAD_VARIABLES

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


_RUN_PROBE = """
import json, os, sys
import loadid_cli._parallel as par
import loadid_cli.cli as cli
from loadid_cli.cli import run
cli._leave = sys.exit  # the ordinary exit, so that this probe can print what it found
arena = []
par.share_malloc_arena = lambda: arena.append(True)
par.keep_freed_memory = lambda: arena.append(True)
sys.argv = ["loadid", *sys.argv[1:]]
try:
    run()
except SystemExit as stop:
    code = stop.code
from threadpoolctl import threadpool_info
blas = [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]
print(json.dumps({"exit": code, "env": os.environ.get("OPENBLAS_NUM_THREADS"), "blas": blas,
                  "arena": len(arena), "noted": par._one_blas_thread}))
"""

_DATA = str(Path(__file__).resolve().parents[2] / "data" / "thesis-sim.csv")


def _probe(script: str, argv: list[str], **env: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if k not in _BLAS_THREAD_VARIABLES}
    out = subprocess.run([sys.executable, "-c", script, *argv], capture_output=True,
                         text=True, check=True, env={**clean, **env})
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow  # fresh interpreters: seconds
def test_program_runs_one_blas_thread_unless_the_user_chose():
    """loadid_cli.cli.run: the ``loadid`` program sets one BLAS thread before numpy loads (the
    libraries numpy and scipy loaded report one thread), and leaves a user's choice alone."""
    got = _probe(_RUN_PROBE, ["inspect", _DATA])
    assert got["exit"] == 0
    assert got["env"] == "1"
    assert got["blas"] and set(got["blas"]) == {1}
    assert got["arena"] == 2  # one malloc arena for the worker threads, freed arrays reused
    assert got["noted"]  # so the fit skips threadpoolctl's search of the libraries
    chosen = _probe(_RUN_PROBE, ["inspect", _DATA], OMP_NUM_THREADS="2")
    assert chosen["exit"] == 0 and chosen["env"] is None and not chosen["noted"]
    chosen = _probe(_RUN_PROBE, ["inspect", _DATA], OPENBLAS_NUM_THREADS="2")
    assert chosen["env"] == "2"


def test_library_import_leaves_the_blas_threads_alone():
    """Importing the library (and its lazily loaded data types) sets no variable."""
    got = _probe("import json, os, loadid_cli\nloadid_cli.Recording\n"
                 "print(json.dumps({'env': os.environ.get('OPENBLAS_NUM_THREADS')}))", [])
    assert got["env"] is None


_LEAVE_PROBE = """
import atexit, sys
from pathlib import Path
from loadid_cli.cli import run
class Teardown:
    def __del__(self):
        sys.stderr.write("teardown ran\\n")
kept = Teardown()  # a module global: deleted by the interpreter's teardown, if it runs
marker = Path(sys.argv.pop())
atexit.register(lambda: marker.write_text("exit handlers ran"))
sys.argv = ["loadid", *sys.argv[1:]]
run()
"""


@pytest.mark.parametrize("argv, code", [(["estimate", _DATA, "--json"], 0),
                                        (["estimate", _DATA, "--model", "nope"], 2),
                                        (["estimate", "missing.csv"], 2)])
def test_success_leaves_without_the_teardown(tmp_path, argv, code):
    """cli._leave: after a success the exit handlers run and stdout is complete (flushed),
    without the interpreter's teardown; a failure leaves the ordinary way, with its code."""
    marker = tmp_path / "atexit.txt"
    out = subprocess.run([sys.executable, "-c", _LEAVE_PROBE, *argv, str(marker)],
                         capture_output=True, text=True)
    assert out.returncode == code, out.stderr
    assert marker.read_text() == "exit handlers ran"
    if code == 0:
        assert json.loads(out.stdout)["mass"]  # the whole JSON document arrived
        assert "teardown ran" not in out.stderr
    else:
        assert out.stderr.startswith("Usage:") or out.stderr.startswith("error:")
        assert "teardown ran" in out.stderr


@pytest.mark.slow  # fresh interpreters: seconds
def test_a_profiler_still_reports():
    """cli._leave: under ``python -m cProfile`` the program leaves the ordinary way, so the
    profiler prints its statistics after the command."""
    out = subprocess.run([sys.executable, "-m", "cProfile", "-s", "cumulative", "-m",
                          "loadid_cli", "inspect", _DATA], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "function calls" in out.stdout and "Ordered by: cumulative time" in out.stdout


_WARM_PROBE = """
import json, sys
import loadid_cli._parallel as par
calls = []
par.warm_heap = lambda n: calls.append([n, "pandas" in sys.modules])
from click.testing import CliRunner
from loadid_cli.cli import main
r = CliRunner().invoke(main, sys.argv[1:])
print(json.dumps({"exit": r.exit_code, "calls": calls}))
"""


def test_estimate_warms_memory_for_the_read_before_pandas_loads():
    """loadid estimate asks for the log's size of heap memory (_parallel.warm_heap) before it
    imports pandas, whose import leaves the second core idle for the warming to use."""
    out = subprocess.run([sys.executable, "-c", _WARM_PROBE, "estimate", _DATA],
                         capture_output=True, text=True, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["exit"] == 0
    assert got["calls"] == [[os.path.getsize(_DATA), False]]


def test_warm_for_read_warms_for_csv_logs_only(tmp_path, monkeypatch):
    """A missing file is left to its reader, an MCAP log (io.formats.csv_file) to its own
    reader, a CSV gets its size."""
    import loadid_cli.cli._common as common

    calls = []
    monkeypatch.setattr(common, "warm_heap", calls.append)
    common.warm_for_read(tmp_path / "absent.csv")
    assert calls == []
    (tmp_path / "log.csv").write_text("t\n0\n")
    common.warm_for_read(tmp_path / "log.csv")
    assert calls == [4]
    (tmp_path / "log.mcap").write_bytes(b"\x89MCAP0\r\n\x01\x00\x00")  # MCAP magic, a record
    common.warm_for_read(tmp_path / "log.mcap")
    assert calls == [4]
