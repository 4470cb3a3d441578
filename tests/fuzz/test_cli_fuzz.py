"""Damaged inputs through the CLI: exit 0 or 2, never a traceback, inputs unchanged (issue 12).

Hypothesis mutates small valid CSV, MCAP and mapping files (byte flips, truncations, length
fields set to huge values, deleted and duplicated lines and columns, replaced cells, keys and
values) and runs ``estimate``, ``observability`` and ``inspect`` on them with click's
CliRunner. Each run must

- exit with 0 or 2 (a damaged file is the user's input, never an internal failure: exit 1);
- print no traceback and no "internal error";
- leave the input files byte for byte as they were;
- under exit 0, print JSON whose numbers are finite (unobservable values are null), and flag a
  truncated MCAP with a warning;
- under exit 2, print one ``error:`` line (or click's usage message for a bad option).

The mutations are the slow set (``pytest -m slow``, which CI runs): 100 examples per test
(about 10 s); ``pytest tests/fuzz -m slow --hypothesis-profile=long`` many more. The default
``pytest`` checks only that the unmutated inputs are valid.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from functools import cache
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from loadid_cli.cli import main
from tests.fuzz.inputs import (
    MAPPING,
    apply_csv,
    apply_mcap,
    apply_toml,
    csv_bytes,
    csv_mutation,
    mapped_csv_bytes,
    mcap_bytes,
    mcap_mutation,
    toml_mutation,
)

#: examples per test: the profile's (100 in CI, 2000 with --hypothesis-profile=long)
N = settings.default.max_examples
FUZZ = settings(max_examples=N, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _no_nan(text: str) -> None:
    raise AssertionError(f"non-finite number {text} in the JSON output")


def _check_run(argv: list, inputs: list[Path]) -> dict | None:
    """Run the CLI and check the contract; the parsed JSON under exit 0."""
    before = {p: _sha(p) for p in inputs}
    r = CliRunner().invoke(main, [str(a) for a in argv], prog_name="loadid")
    where = f"loadid {' '.join(map(str, argv))}\n{r.output}"
    assert r.exit_code in (0, 2), where
    assert r.exception is None or isinstance(r.exception, SystemExit), where
    assert "Traceback" not in r.output and "internal error" not in r.output, where
    for p, h in before.items():
        assert _sha(p) == h, f"{p} was modified by {where}"
    if r.exit_code == 2:
        err = r.stderr.strip().splitlines()
        assert err and (err[0].startswith("error: ") and len(err) == 1
                        or err[0].startswith("Usage: ")), where
        return None
    return json.loads(r.stdout, parse_constant=_no_nan)


def _write(folder: Path, name: str, data: bytes) -> Path:
    p = folder / name
    p.write_bytes(data)
    return p


def _amount(command: str, d: dict) -> int:
    """Samples (estimate, observability) or messages (inspect) that a run used."""
    if command == "inspect":
        return sum(int(s.get("count") or 0) for s in d["streams"])
    return int(d["n_samples"])


@cache
def _full_amount(command: str) -> int:
    with tempfile.TemporaryDirectory() as d:
        log = _write(Path(d), "run.mcap", mcap_bytes())
        r = CliRunner().invoke(main, [command, str(log), "--json"])
        return _amount(command, json.loads(r.stdout))


@pytest.mark.slow
@FUZZ
@given(m=csv_mutation(csv_bytes()), command=st.sampled_from(["estimate", "observability"]))
def test_damaged_csv(m, command):
    with tempfile.TemporaryDirectory() as d:
        log = _write(Path(d), "run.csv", apply_csv(m, csv_bytes()))
        out = _check_run([command, log, "--json"], [log])
        if out is not None and command == "estimate":
            assert out["n_samples"] <= 61
            assert out["mass"] is None or abs(out["mass"]) < 1e12


@pytest.mark.slow
@FUZZ
@given(m=mcap_mutation(mcap_bytes()),
       command=st.sampled_from(["estimate", "observability", "inspect"]))
def test_damaged_mcap(m, command):
    with tempfile.TemporaryDirectory() as d:
        log = _write(Path(d), "run.mcap", apply_mcap(m, mcap_bytes()))
        out = _check_run([command, log, "--json"], [log])
        if out is not None and _amount(command, out) < _full_amount(command):
            # data were lost to the damage: the result is partial and must say so
            assert out["warnings"], (m, command, out)


@pytest.mark.slow
@FUZZ
@given(m=toml_mutation(MAPPING), command=st.sampled_from(["estimate", "inspect"]))
def test_damaged_mapping(m, command):
    with tempfile.TemporaryDirectory() as d:
        log = _write(Path(d), "run.csv", mapped_csv_bytes())
        mapping = _write(Path(d), "map.toml", apply_toml(m, MAPPING))
        _check_run([command, log, "--map", mapping, "--json"], [log, mapping])


def test_the_unmutated_inputs_are_valid():
    """The fuzzers start from files that work, so exit 2 is caused by the damage."""
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        csv = _write(folder, "run.csv", csv_bytes())
        mcap = _write(folder, "run.mcap", mcap_bytes())
        mapped = _write(folder, "mapped.csv", mapped_csv_bytes())
        mapping = _write(folder, "map.toml", MAPPING.encode())
        for argv, inputs in [
            (["estimate", csv, "--json"], [csv]),
            (["observability", csv, "--json"], [csv]),
            (["estimate", mcap, "--json"], [mcap]),
            (["inspect", mcap, "--json"], [mcap]),
            (["estimate", mapped, "--map", mapping, "--json"], [mapped, mapping]),
        ]:
            r = CliRunner().invoke(main, [str(a) for a in argv])
            assert r.exit_code == 0, (argv, r.output)
            _check_run(argv, inputs)
