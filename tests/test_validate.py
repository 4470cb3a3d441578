"""Held-out validation: ratios near 1 on a correct estimate, far above on a wrong one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loadid_cli._json import to_jsonable
from loadid_cli.compensate import PayloadParameters, read_parameters
from loadid_cli.errors import EstimationError
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.io import load
from loadid_cli.validate import (
    holdout_split,
    holdout_validation,
    split_problem,
    validate_recording,
)

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "data" / "thesis-sim.csv"
SIM_TRUTH = ROOT / "data" / "thesis-sim.truth.json"


@pytest.fixture(scope="module")
def sim():
    return load(SIM)


@pytest.fixture(scope="module")
def first_half(sim):
    problem = make_problem(sim, segment=(-np.inf, 15.0))
    est = BatchLeastSquares().fit(problem)
    return PayloadParameters.from_dict(to_jsonable(est.to_dict()), "first half")


def test_estimate_of_one_half_predicts_the_other(sim, first_half):
    second = np.flatnonzero(sim.t >= 15.0)
    v = validate_recording(sim, first_half, index=second)
    assert v.model == "net" and v.n_samples == second.size
    assert np.all((v.ratio > 0.85) & (v.ratio < 1.15)), v.ratio
    assert not v.flags
    assert np.all(v.variance_explained > 0.999)
    d = v.to_dict()
    assert d["ok"] and set(d["ratio"]) == {f"net.{a}" for a in ("fx", "fy", "fz", "tx", "ty",
                                                                 "tz")}


def test_twenty_percent_wrong_parameters_are_flagged(sim, first_half):
    second = np.flatnonzero(sim.t >= 15.0)
    v = validate_recording(sim, first_half.scaled(1.2), index=second)
    assert np.all(v.ratio > 3), v.ratio
    assert v.exceeding(1.5) == list(v.outputs)
    # the residual follows the motion on every axis
    assert np.all(v.motion_r2 > 0.5)
    assert any("follows the motion" in f for f in v.flags)


def test_truth_gives_noise_level_residual(sim):
    v = validate_recording(sim, read_parameters(SIM_TRUTH))
    assert np.all(np.abs(v.ratio - 1) < 0.1) and np.all(v.motion_r2 < v.motion_r2_limit)


def test_single_model_compares_the_reference_sensor(sim):
    truth = read_parameters(SIM_TRUTH)
    v = validate_recording(sim, truth, model="single")
    assert v.outputs[0] == "arm1.fx"
    # a single sensor carries only part of the payload: far from the whole payload's wrench
    assert v.max_ratio > 10


def test_stacked_needs_every_offset(sim):
    truth = read_parameters(SIM_TRUTH)
    v = validate_recording(sim, truth, model="stacked")
    assert len(v.outputs) == 12
    lumped = PayloadParameters(theta=truth.theta, offsets={"lumped": truth.offsets["lumped"]},
                               reference="arm1")
    with pytest.raises(EstimationError, match="stacked needs every sensor's offsets"):
        validate_recording(sim, lumped, model="stacked")


def test_holdout_split_is_contiguous_blocks():
    t = np.arange(0, 100, 0.01)
    fit, held = holdout_split(t, 0.2, blocks=5, gap=0.5)
    assert abs(held.size / t.size - 0.2) < 0.01
    assert not set(fit) & set(held)
    # five contiguous runs of held-out samples
    assert np.sum(np.diff(held) > 1) == 4
    # the gap: no fit sample within 0.5 s of a held-out one
    th = t[held]
    pos = np.clip(np.searchsorted(th, t[fit]), 1, th.size - 1)
    nearest = np.minimum(np.abs(th[pos] - t[fit]), np.abs(th[pos - 1] - t[fit]))
    assert nearest.min() >= 0.5 - 1e-9
    with pytest.raises(ValueError, match="in \\(0, 1\\)"):
        holdout_split(t, 1.0)


def test_holdout_validation_on_the_bundled_log(sim):
    problem = make_problem(sim)
    fit_problem, held = split_problem(problem, 0.2)
    assert fit_problem.n_samples + held.size < problem.n_samples  # the gaps
    est = BatchLeastSquares().fit(fit_problem)
    res = holdout_validation(fit_problem, est, held, fraction=0.2)
    assert res.validation is not None
    assert np.all((res.validation.ratio > 0.8) & (res.validation.ratio < 1.2))
    d = res.to_dict()
    assert d["available"] and d["fraction"] == 0.2 and d["blocks"] == 5


@pytest.mark.slow
def test_report_validation_section(sim):
    from loadid_cli.report.validation import validation_section

    problem = make_problem(sim)
    fit_problem, held = split_problem(problem, 0.2)
    est = BatchLeastSquares().fit(fit_problem)
    v = holdout_validation(fit_problem, est, held, fraction=0.2).validation
    sec = validation_section(v)
    files = sec.files()
    assert set(files) == {"validation_wrench.png", "validation_wrench.svg",
                          "validation_residual.png", "validation_residual.svg"}
    assert all(files[k][:8] == b"\x89PNG\r\n\x1a\n" for k in files if k.endswith(".png"))
    page = sec.html(first_figure=7, files=files)
    assert page.count("<figure") == 2 and "Figure 7:" in page and "Figure 8:" in page
    assert page.count("<tr><td>net.") == 6 and "No misfit" in page
    # held-out blocks are drawn apart: the residual line has a break between blocks
    line = sec.figures["validation_residual"].axes[0].lines[0]
    assert np.isnan(np.asarray(line.get_xdata(), float)).sum() == 4


def test_report_fragment_without_heading_or_figures(sim):
    from loadid_cli.report.validation import validation_section

    v = validate_recording(sim, read_parameters(SIM_TRUTH), index=np.arange(0, 500))
    page = validation_section(v).html(heading=False, figures=False)
    assert "<h2>" not in page and "<figure" not in page and page.count("<tr><td>net.") == 6


def test_unobservable_parameters_are_filled_from_the_combinations():
    """A static estimate leaves the inertia (and the mass against the f_z offset)
    unobservable; filled from its identifiable combinations it still predicts static held-out
    samples at the noise level, and compensation needs the explicit opt-in."""
    from loadid_cli.compensate import compensate_recording

    rec = load(ROOT / "data" / "thesis-experiment.csv")
    est = BatchLeastSquares().fit(make_problem(rec, segment=(0.0, 25.0)))
    assert "I_xx" in est.unobservable and est.combinations
    params = PayloadParameters.from_dict(to_jsonable(est.to_dict()), "static")
    assert params.combinations
    filled, warns = params.filled()
    assert np.all(np.isfinite(filled.theta)) and "set from" in warns[0]
    for name in est.unobservable:  # nothing unobservable is reported as a number
        assert not np.isfinite(params.values()[name])
    held = np.flatnonzero((rec.t >= 25.0) & (rec.t < 50.0))
    v = validate_recording(rec, params, index=held)
    assert np.all((v.ratio > 0.85) & (v.ratio < 1.15)), v.ratio
    assert any("identifiable combination" in w for w in v.warnings)
    with pytest.raises(EstimationError, match="unobservable"):
        validate_recording(rec, params, index=held, fill_unobservable=False)
    with pytest.raises(EstimationError, match="--fill-unobservable"):
        compensate_recording(rec, params)
    comp = compensate_recording(rec, params, fill_unobservable=True)
    assert np.all(np.isfinite(comp.external))
