"""The excitation study (report §2.3.1): shape of the table, same code path, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from loadid_cli.cli import main
from loadid_cli.estimators.base import make_problem
from loadid_cli.observability import analyze
from loadid_cli.study import CASES, PRESETS, excitation_study, simulate_case

SHORT = {"duration": 10.0, "rate": 20.0}


@pytest.fixture(scope="module")
def study():
    return excitation_study("thesis-sim", axes=("world", "body"),
                            motions=("angular", "constant", "sinusoidal"), **SHORT)


def _o(study, axes, case, offsets, motion="angular"):
    return study.cell(axes, case, offsets, "raw", motion).observability


@pytest.mark.slow
@pytest.mark.parametrize("offsets", [True, False])
def test_world_axes_shape(study, offsets):
    o = [_o(study, "world", case, offsets).O for case, _ in CASES]
    assert o[0] > o[1] > 0.0  # O falls as axes are removed
    assert o[2] == 0.0 and o[3] == 0.0  # a fixed rotation axis, and no rotation
    none = _o(study, "world", "none", offsets)
    assert {"I_xx", "I_yy", "I_zz"} <= set(none.unobservable)


@pytest.mark.slow
def test_offsets_lower_o_when_fully_excited(study):
    assert _o(study, "world", "xyz", True).O < _o(study, "world", "xyz", False).O


@pytest.mark.slow
def test_body_axes_without_omega_x_lose_ixx(study):
    for offsets in (True, False):
        cell = _o(study, "body", "yz", offsets)
        assert cell.O == 0.0 and cell.unobservable == ("I_xx",)
        assert _o(study, "world", "yz", offsets).unobservable == ()


@pytest.mark.slow
def test_rotation_about_one_axis_leaves_three_inertia_combinations(study):
    cell = _o(study, "world", "z", False)
    assert {"I_xx", "I_xy", "I_yy"} <= set(cell.unobservable)
    assert "I_yz" not in cell.unobservable


@pytest.mark.slow
def test_constant_linear_velocity_changes_nothing(study):
    for case, _ in CASES:
        for offsets in (True, False):
            a = _o(study, "world", case, offsets)
            b = _o(study, "world", case, offsets, "constant")
            np.testing.assert_allclose(a.singular_values, b.singular_values, rtol=1e-8,
                                       atol=1e-9 * a.sigma_max)


@pytest.mark.slow
def test_linear_acceleration_excites_mass_and_com_not_inertia(study):
    still = _o(study, "world", "none", True)
    moving = _o(study, "world", "none", True, "sinusoidal")
    assert "m" in still.unobservable and "m" not in moving.unobservable
    assert moving.O == 0.0
    assert set(moving.unobservable) == {"I_xx", "I_xy", "I_xz", "I_yy", "I_yz", "I_zz"}


@pytest.mark.slow
def test_cells_come_from_the_observability_code_path(study):
    rec = simulate_case(PRESETS["thesis-sim"], (False, True, True), axes="world",
                        **SHORT).recording
    direct = analyze(make_problem(rec, model="stacked", offsets=True))
    cell = _o(study, "world", "yz", True)
    np.testing.assert_allclose(cell.singular_values, direct.singular_values, rtol=1e-12)
    assert cell.O == direct.O


@pytest.mark.slow
def test_markdown_has_the_report_layout(study):
    md = study.to_markdown()
    assert "| ω_x | sinus | null | null | null |" in md
    assert "| ω_z | sinus | sinus | sinus | null |" in md
    assert "Model with offset, report | 0.8335" in md
    assert "rank 9/10" in md  # body axes, yz, without offsets


def test_unknown_preset():
    with pytest.raises(ValueError, match="unknown preset"):
        excitation_study("nope")


@pytest.mark.slow
def test_cli_study_json_and_table(tmp_path):
    runner = CliRunner()
    out = tmp_path / "table.md"
    res = runner.invoke(main, ["study", "excitation", "--axes", "world", "--duration", "6",
                               "--rate", "20", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "Measure of observability O" in out.read_text()
    res = runner.invoke(main, ["study", "excitation", "--axes", "body", "--duration", "6",
                               "--rate", "20", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["preset"] == "thesis-sim" and len(d["cells"]) == 8
    yz = [c for c in d["cells"] if c["case"] == "yz"]
    assert all(c["O"] == 0.0 and c["unobservable"] == ["I_xx"] for c in yz)
    res = runner.invoke(main, ["study", "excitation", "--preset", "nope"])
    assert res.exit_code == 2
