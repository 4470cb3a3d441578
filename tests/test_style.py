"""Lint and layout checks that keep the library a library."""

from __future__ import annotations

import ast
import importlib.util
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


def _modules():
    return [p for p in PKG.rglob("*.py")
            if "cli" not in p.relative_to(PKG).parts[:1] and p.name != "__main__.py"]


def test_library_never_prints_or_exits():
    for path in _modules():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                assert node.func.id not in ("print", "exit", "quit"), f"{path}:{node.lineno}"
            if isinstance(node, ast.Attribute) and node.attr == "exit":
                if isinstance(node.value, ast.Name) and node.value.id == "sys":
                    raise AssertionError(f"sys.exit in {path}:{node.lineno}")


def test_only_report_imports_matplotlib_and_nothing_imports_cli():
    for path in _modules():
        rel = path.relative_to(PKG).parts
        text = path.read_text()
        tree = ast.parse(text)
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
                if node.level and (node.module or "").startswith("cli"):
                    raise AssertionError(f"{path} imports the CLI")
            for n in names:
                if n.startswith("matplotlib"):
                    assert rel[0] == "report", f"{path} imports matplotlib"
                assert not n.startswith("loadid_cli.cli"), f"{path} imports the CLI"


def test_every_module_has_future_annotations_and_all():
    for path in PKG.rglob("*.py"):
        text = path.read_text()
        body = ast.parse(text).body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            body = body[1:]
        if path.name in ("__main__.py", "_version.py") or not body:
            continue
        assert "from __future__ import annotations" in text, path
        if not path.name.startswith("_") or path.name == "__init__.py":
            assert "__all__" in text, path
