"""The modules that the ``loadid`` program loads at their first use."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

from loadid_cli import _deferred

_DATA = Path(__file__).resolve().parents[1] / "data" / "thesis-sim.csv"


def _run(code: str, cwd: Path | None = None) -> dict:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], check=True,
                         capture_output=True, text=True, cwd=cwd)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_not_installed_once_numpy_is_imported():
    assert "numpy" in sys.modules  # pytest's process
    assert _deferred.defer_unused_modules() is False
    assert not any(isinstance(f, _deferred._DeferredFinder) for f in sys.meta_path)


def test_scipy_import_leaves_them_unloaded_and_a_use_loads_them():
    got = _run("""
        import json, sys
        from loadid_cli._deferred import DEFERRED, defer_unused_modules
        first, again = defer_unused_modules(), defer_unused_modules()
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
                               if m in sys.modules}}
                             | {{"scipy.spatial": type(sys.modules["scipy.spatial"]).__name__,
                                "scipy.sparse": "scipy.sparse" in sys.modules}}))
            sys.stdout.flush()
        atexit.register(report)
        sys.argv = ["loadid", "estimate", {str(_DATA)!r}, "-o",
                    {str(tmp_path / "e.json")!r}, "--json"]
        from loadid_cli.cli import run
        run()
    """)
    assert got.pop("scipy.spatial") == "_PendingPackage"  # its __init__ never ran
    assert got.pop("scipy.sparse") is False  # nor what it imports
    assert set(got.values()) <= {"_LazyModule"}
    assert (tmp_path / "e.json").exists()


_SPATIAL = """
import json, sys
{setup}
from scipy.spatial.transform import Rotation
pending = type(sys.modules["scipy.spatial"]).__name__
before = {{m: m in sys.modules for m in ("scipy.sparse", "scipy.special", "scipy.spatial._qhull")}}
matrix = Rotation.from_quat([0.0, 0.0, 0.6, 0.8]).as_matrix().round(12).tolist()
import scipy.spatial
tree = scipy.spatial.cKDTree([[0.0, 0.0], [3.0, 4.0]]).query([3.0, 4.1])[1]
from scipy.spatial import distance, Delaunay
ns = {{}}
exec("from scipy.spatial import *", ns)
print(json.dumps({{"pending": pending, "before": before, "matrix": matrix, "tree": int(tree),
                  "d": distance.euclidean([0, 0], [3, 4]), "delaunay": Delaunay.__name__,
                  "all": scipy.spatial.__all__,
                  "star": sorted(k for k in ns if k[0] != "_"),
                  "after": type(sys.modules["scipy.spatial"]).__name__,
                  "loader": type(scipy.spatial.__loader__).__name__}}))
"""


def test_scipy_spatial_waits_for_a_use_and_is_then_the_usual_package():
    """Reading rotations leaves ``scipy.spatial``'s ``__init__`` (k-d trees, qhull, distances,
    with scipy.sparse and scipy.special) unrun; any use of one of its names runs it, and the
    package is then what a plain import makes (its names, ``import *``, its loader)."""
    deferred = _run(_SPATIAL.format(setup="from loadid_cli._deferred import "
                                          "defer_unused_modules; defer_unused_modules()"))
    plain = _run(_SPATIAL.format(setup=""))
    assert deferred["pending"] == "_PendingPackage" and plain["pending"] == "module"
    assert not any(deferred["before"].values()) and all(plain["before"].values())
    for key in ("matrix", "tree", "d", "delaunay", "all", "star", "loader"):
        assert deferred[key] == plain[key], key
    assert deferred["after"] == "module"


_TOY = {
    "toy/__init__.py": "import json, pathlib\n"
                       "log = pathlib.Path(__file__).with_name('runs.txt')\n"
                       "log.write_text(log.read_text() + 'x' if log.exists() else 'x')\n"
                       "if log.read_text() == 'x' and FAIL_FIRST:\n"
                       "    raise RuntimeError('first run fails')\n"
                       "NAME = 42\n",
    "toy/sub.py": "import toy.inner as inner\nVALUE = inner.VALUE + 1\n",
    "toy/inner.py": "VALUE = 1\n",
}


def test_a_pending_package_runs_its_init_once_at_the_first_use_of_a_name(tmp_path):
    """On a package of its own: submodules import without the ``__init__`` (also
    ``import a.b as c`` inside them), Python's probes of dunder names do not run it, the first
    use of a name runs it once, from any number of threads, and a failed run is retried."""
    for rel, text in _TOY.items():
        (tmp_path / rel).parent.mkdir(exist_ok=True)
        (tmp_path / rel).write_text(text.replace("FAIL_FIRST", "True"))
    got = _run("""
        import json, sys, threading
        from loadid_cli import _deferred
        sys.meta_path.insert(0, _deferred._DeferredFinder((), ("toy",)))
        import toy.sub
        out = {"value": toy.sub.VALUE, "pending": type(sys.modules["toy"]).__name__,
               "probe": hasattr(toy, "__wrapped__"),
               "runs_before": toy.__spec__.origin and __import__("pathlib").Path(
                   toy.__spec__.origin).with_name("runs.txt").exists()}
        try:
            toy.NAME
        except RuntimeError as err:
            out["first"] = str(err)
        got = []
        threads = [threading.Thread(target=lambda: got.append(toy.NAME)) for _ in range(4)]
        [t.start() for t in threads]
        [t.join() for t in threads]
        out |= {"got": got, "after": type(sys.modules["toy"]).__name__,
                "runs": __import__("pathlib").Path(toy.__spec__.origin).with_name(
                    "runs.txt").read_text()}
        print(json.dumps(out))
    """, cwd=tmp_path)
    assert got["value"] == 2 and got["pending"] == "_PendingPackage"
    assert got["probe"] is False and got["runs_before"] is False
    assert got["first"] == "first run fails"
    assert got["got"] == [42] * 4 and got["after"] == "module"
    assert got["runs"] == "xx"  # the failed run and one more
