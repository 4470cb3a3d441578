"""Every failure a user can cause is a LoadidError (one line, exit 2), never a bare builtin.

The test reads every ``raise`` statement of the library below the CLI (``ast``) and fails on a
bare ``ValueError``, ``RuntimeError`` or ``Exception``: the CLI would report it as an internal
failure (exit 1). A bare raise is accepted only

- inside a ``try`` of the same function whose handler catches it (converted on the spot), or
- in :data:`ALLOWED`, with the reason why no user input can reach it.

``OptionError`` (a ``LoadidError`` and a ``ValueError``) is the conversion for option
checks that Python callers may still catch as ``ValueError``.
"""

from __future__ import annotations

import ast
import sys
from functools import cache
from pathlib import Path

import pytest

from loadid_cli import errors

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "loadid_cli"
BARE = {"ValueError", "RuntimeError", "Exception"}

#: "module path::qualified function" → why a user cannot reach this raise
ALLOWED: dict[str, str] = {
    "estimators/recursive.py::OnlineRLS._update_rows":
        "LAPACK argument error or a singular factor that the prior rules out (pragma: no "
        "cover): a bug, and exit 1 is the right answer",
    "estimators/recursive.py::OnlineRLS._step":
        "the compiled twin of _update_rows: a singular factor that the prior rules out (pragma: "
        "no cover) is a bug, exit 1",
    "io/csv_write.py::write_table":
        "precondition: its callers pass the equal-length columns of one Recording; unequal "
        "lengths are a bug, not an input",
    "simulate/prescribed.py::_integrate":
        "solve_ivp failing on a smooth right-hand side is a bug, not an input",
    "io/align.py::interpolate":
        "precondition: the aligner only queries inside a stream's span (no extrapolation); a "
        "violation is a bug",
    "io/align.py::slerp":
        "precondition, as for interpolate",
    "io/mcap_container.py::_decompress":
        "caught by its caller, the chunk reader, and reported as damage (a warning)",
}


def _raises() -> tuple:
    """(key, line, exception name) of every bare raise below the CLI, not caught on the spot."""
    return _raises_in(PKG)


@cache
def _raises_in(pkg: Path) -> tuple:
    """:func:`_raises` of the package at ``pkg``, walked once (two tests ask)."""
    out = []
    for path in sorted(pkg.rglob("*.py")):
        rel = path.relative_to(pkg)
        if rel.parts[0] == "cli":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        _walk(tree, rel.as_posix(), [], [], out)
    return tuple(out)


def _name(exc: ast.expr | None) -> str | None:
    if isinstance(exc, ast.Call):
        exc = exc.func
    if isinstance(exc, ast.Name):
        return exc.id
    if isinstance(exc, ast.Attribute):  # builtins.ValueError
        return exc.attr
    return None


def _caught(handlers: list[ast.ExceptHandler]) -> set[str]:
    names: set[str] = set()
    for h in handlers:
        if h.type is None:
            names |= BARE
        for t in (h.type.elts if isinstance(h.type, ast.Tuple) else [h.type]):
            n = _name(t)
            if n:
                names.add(n)
    if "Exception" in names:
        names |= BARE
    return names


def _walk(node, rel, scope, catching, out):
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            # a new function starts with no handler around it
            _walk(child, rel, [*scope, child.name],
                  [] if not isinstance(child, ast.ClassDef) else catching, out)
        elif isinstance(child, ast.Try | ast.TryStar):
            caught = _caught(child.handlers)
            for stmt in child.body:
                _walk_one(stmt, rel, scope, [*catching, caught], out)
            for stmt in [*child.orelse, *child.finalbody]:
                _walk_one(stmt, rel, scope, catching, out)
            for h in child.handlers:
                _walk(h, rel, scope, catching, out)
        else:
            _walk_one(child, rel, scope, catching, out)


def _walk_one(node, rel, scope, catching, out):
    if isinstance(node, ast.Raise):
        name = _name(node.exc)
        if name in BARE and not any(name in c for c in catching):
            out.append((f"{rel}::{'.'.join(scope) or '<module>'}", node.lineno, name))
        return
    if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef | ast.Try
                  | ast.TryStar):
        _walk(ast.Module(body=[node], type_ignores=[]), rel, scope, catching, out)
        return
    _walk(node, rel, scope, catching, out)


def test_no_bare_builtin_error_can_reach_a_user():
    bad = [f"loadid_cli/{key.split('::')[0]}:{line}: raise {name} in "
           f"{key.split('::')[1]}" for key, line, name in _raises() if key not in ALLOWED]
    assert not bad, ("raise a LoadidError subclass (loadid_cli/errors.py; OptionError for "
                     "option checks), or add the function to ALLOWED with the reason:\n"
                     + "\n".join(bad))


def test_every_allowed_entry_still_exists():
    present = {key for key, _, _ in _raises()}
    stale = sorted(set(ALLOWED) - present)
    assert not stale, f"remove these entries from ALLOWED, they raise no bare error: {stale}"


def test_the_walker_finds_and_excuses_what_it_should(tmp_path, monkeypatch):
    src = (
        "def f(x):\n"
        "    if x:\n"
        "        raise ValueError('bad')\n"
        "def g(x):\n"
        "    try:\n"
        "        raise ValueError('converted below')\n"
        "    except ValueError as err:\n"
        "        raise KeyError(x) from err\n"
        "class C:\n"
        "    def m(self):\n"
        "        raise RuntimeError('x')\n"
    )
    fake = tmp_path / "loadid_cli"
    (fake / "cli").mkdir(parents=True)
    (fake / "mod.py").write_text(src)
    (fake / "cli" / "c.py").write_text("raise ValueError('the CLI may')\n")
    monkeypatch.setattr(sys.modules[__name__], "PKG", fake)
    found = {(key, name) for key, _, name in _raises()}
    assert found == {("mod.py::f", "ValueError"), ("mod.py::C.m", "RuntimeError")}


@pytest.mark.parametrize("name", errors.__all__)
def test_every_error_is_a_loadid_error_with_an_exit_code(name):
    cls = getattr(errors, name)
    assert issubclass(cls, errors.LoadidError)
    assert cls.exit_code in (2, 3)
    assert cls.__doc__, name


def test_option_error_is_also_a_value_error():
    assert issubclass(errors.OptionError, ValueError)
    assert issubclass(errors.OutputError, errors.LoadidError)


def test_bad_reference_and_bad_preset_are_user_errors():
    import numpy as np
    from scipy.spatial.transform import Rotation

    from loadid_cli.study import excitation_study
    from loadid_cli.types import Recording, SensorStream

    z = np.zeros((2, 3))
    s = SensorStream(name="a", force=z, torque=z, position=z, rotation=Rotation.identity(2),
                     linear_velocity=z, angular_velocity=z)
    with pytest.raises(errors.LoadidError, match="reference sensor 'b'"):
        Recording(t=np.arange(2.0), sensors=(s,), reference="b")
    with pytest.raises(errors.LoadidError, match="unknown preset 'nope'"):
        excitation_study("nope")
