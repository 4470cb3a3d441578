"""The layout of ``loadid_cli.io``: every import (function-level ones too) runs one way."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[2] / "loadid_cli" / "io"

# a module may import only modules of a lower layer
LAYERS = [
    {"messages", "mapping", "csv_write"},
    {"common", "align"},
    {"decode_cdr", "decode_json"},
    {"mcap_container"},
    {"assemble", "tf_tree", "urdf"},
    {"csv", "mcap", "ros_csv", "mcap_write"},
    {"mcap_stream"},
    {"rosbag"},
    {"formats"},
    {"__init__", "inspect"},
]


def _io_imports(path: Path) -> set[str]:
    """The ``loadid_cli.io`` modules that ``path`` imports, anywhere in its body."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                out.add(node.module.split(".")[0])
            else:
                out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                "loadid_cli.io."):
            out.add(node.module.split(".")[2])
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[2] for a in node.names
                       if a.name.startswith("loadid_cli.io."))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "import_module":
            raise AssertionError(f"{path.name}: importlib.import_module hides an import")
    return out


def _layer(name: str) -> int:
    for i, layer in enumerate(LAYERS):
        if name in layer:
            return i
    raise AssertionError(f"io/{name}.py is in no layer of this test; add it")


def test_every_io_import_goes_down():
    for path in sorted(PKG.glob("*.py")):
        me = path.stem
        for dep in _io_imports(path):
            assert _layer(dep) < _layer(me), f"io/{me}.py imports io/{dep}.py"


def test_the_import_graph_has_no_cycle():
    graph = {p.stem: _io_imports(p) - {p.stem} for p in PKG.glob("*.py")}
    state: dict[str, int] = {}

    def visit(n: str, trail: tuple[str, ...]) -> None:
        if state.get(n) == 2:
            return
        assert state.get(n) != 1, " -> ".join((*trail, n))
        state[n] = 1
        for m in graph.get(n, ()):
            visit(m, (*trail, n))
        state[n] = 2

    for n in graph:
        visit(n, ())


def test_the_readers_never_import_inspect():
    for path in PKG.glob("*.py"):
        if path.stem != "inspect":
            assert "inspect" not in _io_imports(path), path.name


def _scipy_around_the_read(imports: str, log: Path) -> None:
    """In a fresh interpreter, ``imports`` load no scipy, and reading ``log`` then loads it."""
    import json
    import subprocess
    import sys

    code = f"""
import json, sys
{imports}
before = sorted(m for m in sys.modules if m == "scipy" or m.startswith("scipy."))
from loadid_cli.io import load
rec = load({str(log)!r})
print(json.dumps({{"before": before, "after": "scipy.spatial.transform" in sys.modules,
                  "samples": int(rec.t.size)}}))
"""
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["before"] == []
    assert got["after"] is True and got["samples"] > 0


def test_nothing_before_the_csv_parse_imports_scipy():
    """The modules that ``loadid estimate log.csv`` imports before the parse load no scipy
    (io.csv imports it on a worker thread beside the parse), with ``--method rls`` too;
    reading a CSV loads it."""
    _scipy_around_the_read(
        "import loadid_cli.cli.estimate, loadid_cli.io.csv, loadid_cli.io.formats\n"
        # a replay's modules (its preload starts before the read)
        "import loadid_cli.estimators.recursive",
        Path(__file__).resolve().parents[2] / "data" / "thesis-sim.csv")


def test_nothing_before_the_mcap_scan_imports_scipy(tmp_path):
    """The modules that ``loadid estimate log.mcap`` imports before the scan load no scipy
    (io.mcap imports it on a worker thread beside the scan: tf_tree and urdf import it where
    they use it); reading an MCAP log loads it."""
    from loadid_cli.io import load
    from loadid_cli.io.mcap_write import write_mcap

    log = tmp_path / "run.mcap"
    rec = load(Path(__file__).resolve().parents[2] / "data" / "thesis-sim.csv")
    write_mcap(rec.take(slice(0, 500)), log)
    _scipy_around_the_read("import loadid_cli.cli.estimate, loadid_cli.io.formats, "
                           "loadid_cli.io.mcap, loadid_cli.io.inspect", log)
