"""Lint and layout checks that keep the library a library."""

from __future__ import annotations

import ast
import functools
import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "loadid_cli"


def _has_ruff() -> bool:
    return importlib.util.find_spec("ruff") is not None or shutil.which("ruff") is not None


@pytest.mark.skipif(not _has_ruff(), reason="ruff not installed (it is in the test extra)")
def test_ruff_is_clean():
    cmd = [sys.executable, "-m", "ruff"] if importlib.util.find_spec("ruff") else ["ruff"]
    r = subprocess.run([*cmd, "check", str(PKG), str(ROOT / "tests"), str(ROOT / "benchmarks"),
                        str(ROOT / "scripts")], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr


@functools.cache
def _parsed(path: Path, mtime_ns: int) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _parse(path: Path) -> ast.Module:
    """The syntax tree of ``path``, parsed once per version of the file (several tests walk
    every module of the package)."""
    return _parsed(path, path.stat().st_mtime_ns)


def _modules():
    return [p for p in PKG.rglob("*.py")
            if "cli" not in p.relative_to(PKG).parts[:1] and p.name != "__main__.py"]


def test_library_never_prints_or_exits():
    for path in _modules():
        tree = _parse(path)
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                assert node.func.id not in ("print", "exit", "quit"), f"{path}:{node.lineno}"
            if isinstance(node, ast.Attribute) and node.attr == "exit":
                if isinstance(node.value, ast.Name) and node.value.id == "sys":
                    raise AssertionError(f"sys.exit in {path}:{node.lineno}")


# -- the import graph ----------------------------------------------------------------------------
#: layer of every top-level part of the package: a module may import its own part, or a part
#: of a strictly lower layer. cli → report → study/excite/batch → simulate/validate →
#: observability/compensate → estimators → models/io/identifiability/priors → frames →
#: types/_json/_fmt/_atomic/_numtext/_parallel → errors. io and models share a layer, so neither
#: imports the other.
LAYERS: dict[str, int] = {
    "errors": 0, "_version": 0, "_deferred": 0,
    "types": 1, "_json": 1, "_fmt": 1, "_atomic": 1, "_numtext": 1, "_parallel": 1,
    "<root>": 2, "frames": 2,
    "models": 3, "io": 3, "identifiability": 3,
    "priors": 4,  # payload priors, built with the models' rigid-body identities
    "estimators": 5,
    "observability": 6, "compensate": 6,
    "simulate": 7, "validate": 7,
    "study": 8, "excite": 8, "batch": 8,
    "report": 9,
    "cli": 10,
    "__main__": 11,
}

#: edges that the layers would allow but the design forbids, with the reason
FORBIDDEN: dict[tuple[str, str], str] = {
    ("io", "estimators"): "io gives data; it knows nothing of estimation",
    ("io", "models"): "io gives data; it knows nothing of the measurement models",
    ("io", "simulate"): "the simulator writes through io, never the other way",
    ("simulate", "report"): "the simulator builds on models/estimators/io, never on report",
    ("simulate", "study"): "the studies use the simulator, not the other way",
}

_MODULE_STRING = re.compile(r"^(\.+[A-Za-z_][\w.]*|loadid_cli(\.\w+)+)$")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _resolve(name: str, package: str) -> str:
    """Absolute module name of ``name`` (``..x.y`` relative to ``package``)."""
    if not name.startswith("."):
        return name
    level = len(name) - len(name.lstrip("."))
    base = package.split(".")
    base = base[: len(base) - (level - 1)]
    rest = name[level:]
    return ".".join(base + ([rest] if rest else []))


def _is_own_package_dynamic(arg: ast.expr, call: ast.Call) -> bool:
    """``import_module(f".{x}", __name__)`` or ``import_module(f"{__name__}.{x}")``."""
    if not isinstance(arg, ast.JoinedStr) or not arg.values:
        return False
    first = arg.values[0]
    if isinstance(first, ast.Constant) and str(first.value).startswith("."):
        return len(call.args) > 1 and isinstance(call.args[1], ast.Name) and \
            call.args[1].id in ("__name__", "__package__")
    return isinstance(first, ast.FormattedValue) and isinstance(first.value, ast.Name) and \
        first.value.id in ("__name__", "__package__")


def _imports(path: Path, modules: set[str]) -> set[str]:
    """Every module of the package that ``path`` imports: top-level and function-level
    ``import``/``from`` statements, ``importlib.import_module`` and ``__import__`` calls, and
    any call with a module path as a string (``_optional("..estimators.sequences")``)."""
    me = _module_name(path)
    package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(_parse(path)):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve("." * node.level + (node.module or ""), package) if node.level \
                else (node.module or "")
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
            # ``from . import common`` needs the submodule; a name defined in the package's
            # __init__ needs the package itself
            targets = subs + ([base] if len(subs) < len(node.names) else [])
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            fname = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            arg = node.args[0]
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str) and \
                    _MODULE_STRING.match(arg.value):
                pkg_arg = package
                if len(node.args) > 1 and isinstance(node.args[1], ast.Constant):
                    pkg_arg = str(node.args[1].value)
                targets = [_resolve(arg.value, pkg_arg)]
            elif fname in ("import_module", "__import__"):
                assert _is_own_package_dynamic(arg, node), (
                    f"{path}:{node.lineno}: a dynamic import that this test cannot read; "
                    "import by a constant name or within the module's own package")
        for t in targets:
            # a name imported from a module counts as that module
            while t and t not in modules and "." in t:
                t = t.rsplit(".", 1)[0]
            if t in modules and t != me:
                out.add(t)
    return out


def _graph() -> dict[str, set[str]]:
    paths = {_module_name(p): p for p in PKG.rglob("*.py")}
    key = tuple(sorted((m, p.stat().st_mtime_ns) for m, p in paths.items()))
    return {m: set(t) for m, t in _graph_of(PKG, key).items()}


@functools.cache
def _graph_of(pkg: Path, key: tuple) -> dict[str, frozenset[str]]:
    paths = {_module_name(p): p for p in pkg.rglob("*.py")}
    return {m: frozenset(_imports(p, set(paths))) for m, p in paths.items()}


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "<root>"


def test_every_part_of_the_package_has_a_layer():
    parts = {_part(m) for m in _graph()}
    missing = sorted(parts - set(LAYERS))
    assert not missing, f"add these parts of loadid_cli to LAYERS in {__file__}: {missing}"


def test_imports_follow_the_layers():
    bad = []
    for m, targets in sorted(_graph().items()):
        a = _part(m)
        for t in sorted(targets):
            b = _part(t)
            if a == b:
                continue
            if (a, b) in FORBIDDEN:
                bad.append(f"{m} imports {t}: {FORBIDDEN[(a, b)]}")
            elif LAYERS.get(b, 99) >= LAYERS.get(a, -1):
                bad.append(f"{m} (layer {LAYERS.get(a)}) imports {t} (layer {LAYERS.get(b)})")
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def test_nothing_imports_the_cli():
    for m, targets in _graph().items():
        if _part(m) not in ("cli", "__main__"):
            assert not [t for t in targets if _part(t) == "cli"], f"{m} imports the CLI"


def test_only_report_imports_matplotlib():
    for path in PKG.rglob("*.py"):
        if path.relative_to(PKG).parts[0] == "report":
            continue
        for node in ast.walk(_parse(path)):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module or ""]
            elif isinstance(node, ast.Call) and node.args and \
                    isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                names = [node.args[0].value]
            assert not any(n.split(".")[0] == "matplotlib" for n in names), \
                f"{path}:{node.lineno} imports matplotlib"


def _find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` (a list of nodes, the first repeated at the end), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for t in sorted(graph.get(n, ())):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state:
                found = visit(t)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def test_the_import_graph_has_no_cycle():
    cycle = _find_cycle(_graph())
    assert cycle is None, "import cycle: " + " → ".join(cycle)


def test_the_graph_reader_sees_hidden_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "loadid_cli"
    (pkg / "io").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "io" / "__init__.py").write_text("from .csv import read\n")
    (pkg / "io" / "csv.py").write_text(
        "def read():\n"
        "    from ..models import m\n"                       # a function-level import
        "    import importlib\n"
        "    return importlib.import_module('loadid_cli.report')\n")
    (pkg / "models.py").write_text("from .io import read\n")
    (pkg / "report.py").write_text("x = _optional('.io.csv')\n")
    monkeypatch.setattr(sys.modules[__name__], "PKG", pkg)
    g = _graph()
    assert g["loadid_cli.io.csv"] == {"loadid_cli.models", "loadid_cli.report"}
    assert g["loadid_cli.report"] == {"loadid_cli.io.csv"}
    cycle = _find_cycle(g)
    assert cycle is not None and cycle[0] == cycle[-1] and "loadid_cli.models" in cycle


def test_every_module_has_future_annotations_and_all():
    for path in PKG.rglob("*.py"):
        text = path.read_text()
        body = _parse(path).body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            body = body[1:]
        if path.name in ("__main__.py", "_version.py") or not body:
            continue
        assert "from __future__ import annotations" in text, path
        if not path.name.startswith("_") or path.name == "__init__.py":
            assert "__all__" in text, path
