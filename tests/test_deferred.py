"""The numpy submodules that the ``loadid`` program loads at their first use."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

from loadid_cli import _deferred

_DATA = Path(__file__).resolve().parents[1] / "data" / "thesis-sim.csv"


def _run(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_not_installed_once_numpy_is_imported():
    assert "numpy" in sys.modules  # pytest's process
    assert _deferred.defer_numpy_extras() is False
    assert not any(isinstance(f, _deferred._DeferredFinder) for f in sys.meta_path)


def test_scipy_import_leaves_them_unloaded_and_a_use_loads_them():
    got = _run("""
        import json, sys
        from loadid_cli._deferred import DEFERRED, defer_numpy_extras
        first, again = defer_numpy_extras(), defer_numpy_extras()
        import scipy.spatial.transform  # its array API layer reads every numpy name
        lazy = {m: type(sys.modules[m]).__name__ for m in DEFERRED if m in sys.modules}
        unittest_before = "unittest" in sys.modules
        import numpy
        from numpy.testing import assert_allclose
        assert_allclose([1.0], [1.0])
        value = float(numpy.polynomial.Polynomial([1.0, 2.0])(2.0))
        print(json.dumps({"first": first, "again": again, "lazy": lazy,
                          "unittest_before": unittest_before,
                          "unittest_after": "unittest" in sys.modules, "value": value,
                          "loaded": type(sys.modules["numpy.testing"]).__name__}))
    """)
    assert got["first"] is True and got["again"] is False
    assert got["lazy"] == {m: "_LazyModule" for m in _deferred.DEFERRED}
    assert got["unittest_before"] is False  # numpy.testing's own imports did not run
    assert got["unittest_after"] is True and got["loaded"] == "module"
    assert got["value"] == 5.0


def test_the_program_defers_them(tmp_path):
    """``loadid`` itself (cli.run) installs the finder: an estimate leaves them unloaded."""
    got = _run(f"""
        import atexit, json, sys
        from loadid_cli._deferred import DEFERRED
        def report():
            print(json.dumps({{m: type(sys.modules[m]).__name__ for m in DEFERRED
                               if m in sys.modules}}))
            sys.stdout.flush()
        atexit.register(report)
        sys.argv = ["loadid", "estimate", {str(_DATA)!r}, "-o",
                    {str(tmp_path / "e.json")!r}, "--json"]
        from loadid_cli.cli import run
        run()
    """)
    assert set(got.values()) <= {"_LazyModule"}
    assert (tmp_path / "e.json").exists()
