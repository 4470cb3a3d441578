"""Observability: SVD, index O, rank, unobservable parameters, PE windows, the CLI gate."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from loadid_cli.cli import main
from loadid_cli.errors import NotExcitingError
from loadid_cli.estimators.base import make_problem
from loadid_cli.io import write_csv
from loadid_cli.observability import (
    analyze,
    check_excitation,
    excitation_series,
    numerical_rank,
    observability_index,
    singular_analysis,
)
from loadid_cli.simulate.prescribed import (
    GraspPoint,
    PrescribedMotion,
    RigidLoad,
    Sinusoids,
    simulate_prescribed,
)
from loadid_cli.types import PARAMETER_NAMES

LOAD = RigidLoad(mass=2.0, com=[0.05, -0.02, 0.1],
                 inertia=np.array([[0.3, 0.01, 0.0], [0.01, 0.2, 0.02], [0.0, 0.02, 0.25]]))
TWO_ARMS = (GraspPoint("arm1", [0.4, 0.0, 0.0]),
            GraspPoint("arm2", [-0.4, 0.05, 0.0], ))
FULL = Sinusoids(amplitude=[0.8, 0.7, 0.9], frequency=[0.2, 1 / 3, 0.5], phase=[0.0, 0.4, 1.0])


def _sim(angular=FULL, axes="world", grasp=TWO_ARMS, duration=6.0, rate=50.0, noise=0.02,
         offsets=0.1, linear=None, seed=1):
    motion = PrescribedMotion(angular=angular, angular_axes=axes,
                              linear=linear if linear is not None else Sinusoids())
    return simulate_prescribed(LOAD, grasp, motion, duration=duration, rate=rate,
                               noise_std=noise, offsets=offsets, seed=seed).recording


def _stacked_phi(problem):
    phi, _ = problem.model.system(problem.recording, problem.kinematics, problem.index)
    return phi.reshape(-1, problem.model.n_parameters)


# -- the index and the SVD against a direct computation -------------------------------------

def test_index_matches_direct_product(rng):
    sv = np.sort(rng.uniform(0.1, 10.0, size=7))[::-1]
    m = 123
    assert observability_index(sv, m) == pytest.approx(np.prod(sv) ** (1 / 7) / np.sqrt(m),
                                                        rel=1e-12)


def test_index_survives_underflow_and_zero():
    sv = np.full(40, 1e-20)  # the product (1e-800) underflows to 0 in floating point
    assert np.prod(sv) == 0.0
    assert observability_index(sv, 4) == pytest.approx(1e-20 / 2, rel=1e-12)
    assert observability_index(np.array([3.0, 2.0, 0.0]), 10) == 0.0
    assert observability_index(np.array([3.0, 2.0, 1.0]), 10, rank=2) == 0.0


@pytest.mark.parametrize("model,offsets", [("stacked", True), ("net", False),
                                           ("stacked", False)])
def test_sigma_o_rank_match_numpy_svd(model, offsets):
    rec = _sim(duration=1.0, rate=20.0)
    problem = make_problem(rec, model=model, offsets=offsets)
    obs = analyze(problem, judge_noise=False, chunk_size=7)  # several QR chunks
    a = _stacked_phi(problem)
    sv = np.linalg.svd(a, compute_uv=False)
    np.testing.assert_allclose(obs.singular_values, sv, rtol=1e-9, atol=1e-12 * sv[0])
    assert obs.rank == np.linalg.matrix_rank(a) == a.shape[1]
    m = rec.n_samples
    assert obs.n_samples == m and obs.n_rows == a.shape[0]
    assert obs.O == pytest.approx(np.prod(sv) ** (1 / sv.size) / np.sqrt(m), rel=1e-9)
    assert obs.sigma_max == pytest.approx(sv[0]) and obs.sigma_min == pytest.approx(sv[-1])
    assert obs.condition_number == pytest.approx(sv[0] / sv[-1], rel=1e-9)


def test_normalized_columns_have_rms_one():
    problem = make_problem(_sim(duration=2.0), model="stacked")
    obs = analyze(problem, scaling="normalized", judge_noise=False)
    a = _stacked_phi(problem) * obs.column_scale[None, :]
    np.testing.assert_allclose(np.linalg.norm(a, axis=0), np.sqrt(problem.n_samples),
                               rtol=1e-12)
    np.testing.assert_allclose(obs.singular_values, np.linalg.svd(a, compute_uv=False),
                               rtol=1e-9)
    assert 0 < obs.O <= 1.0  # Hadamard's inequality


# -- invariances ------------------------------------------------------------------------------

def test_o_does_not_depend_on_sample_order(rng):
    problem = make_problem(_sim(duration=3.0), model="stacked")
    shuffled = replace(problem, index=rng.permutation(problem.index))
    a, b = analyze(problem, judge_noise=False), analyze(shuffled, judge_noise=False)
    np.testing.assert_allclose(a.singular_values, b.singular_values, rtol=1e-10)
    assert a.O == pytest.approx(b.O, rel=1e-12)


# units over at most eight decades: numerical_rank's raw test assumes at most about ten (its
# notes); ±6 decades found a 12-decade example whose raw rank is honestly lost to round-off
@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(min_value=-4, max_value=4), min_size=16, max_size=16))
def test_normalized_condition_number_is_unit_free(log_scales):
    # A change of units multiplies a column (kg → g divides the mass column by 1000).
    problem = make_problem(_sim(duration=1.0, rate=20.0), model="net")
    a = _stacked_phi(problem)
    d = 10.0 ** np.asarray(log_scales)
    m = problem.n_samples
    sv0, _, _, r0, _ = singular_analysis(a, m, "normalized")
    sv1, _, _, r1, _ = singular_analysis(a * d[None, :], m, "normalized")
    np.testing.assert_allclose(sv0[0] / sv0[-1], sv1[0] / sv1[-1], rtol=1e-6)
    np.testing.assert_allclose(sv0, sv1, rtol=1e-6)
    assert r0 == r1 == a.shape[1]


def test_kg_to_grams_changes_raw_but_not_normalized():
    problem = make_problem(_sim(duration=1.0, rate=20.0), model="stacked")
    a = _stacked_phi(problem)
    grams = np.ones(a.shape[1])
    grams[:10] = 1e-3  # m, m·c and I per gram instead of per kilogram
    m = problem.n_samples
    raw0 = singular_analysis(a, m, "raw")[0]
    raw1 = singular_analysis(a * grams, m, "raw")[0]
    nrm0 = singular_analysis(a, m, "normalized")[0]
    nrm1 = singular_analysis(a * grams, m, "normalized")[0]
    assert abs(raw0[0] / raw0[-1] - raw1[0] / raw1[-1]) > 1.0
    assert nrm0[0] / nrm0[-1] == pytest.approx(nrm1[0] / nrm1[-1], rel=1e-9)


def test_numerical_rank_ignores_units_but_catches_round_off():
    a = np.random.default_rng(3).normal(size=(50, 4))
    # units spread over six decades (g·mm² next to N) keep the full rank
    assert numerical_rank(a * [1e-3, 1, 1e3, 1], 50)[0] == 4
    b = a.copy()
    b[:, 2] = 1e-17 * a[:, 2]  # a column of round-off next to O(1) columns
    assert numerical_rank(b, 50)[0] == 3
    b[:, 2] = 0.0
    assert numerical_rank(b, 50)[0] == 3


# -- unobservable parameters ------------------------------------------------------------------

def test_no_rotation_makes_inertia_unobservable():
    rec = _sim(angular=Sinusoids(), grasp=TWO_ARMS[:1])
    obs = analyze(make_problem(rec, model="single", offsets=False))
    assert obs.O == 0.0
    assert obs.rank < obs.n_parameters
    assert obs.condition_number == float("inf")
    # static, gravity along the sensor's z: m, mc_x, mc_y only
    assert set(obs.unobservable) == {"mc_z", *PARAMETER_NAMES[4:]}
    assert obs.rank == 3


def test_body_axes_without_omega_x_hide_ixx_world_axes_do_not():
    yz = FULL.masked((False, True, True))
    body = analyze(make_problem(_sim(angular=yz, axes="body"), model="stacked"))
    world = analyze(make_problem(_sim(angular=yz, axes="world"), model="stacked"))
    assert body.unobservable == ("I_xx",) and body.O == 0.0
    assert world.unobservable == () and world.O > 0.0 and world.rank == world.n_parameters


def test_static_net_names_the_mass_offset_confusion():
    rec = _sim(angular=Sinusoids())
    obs = analyze(make_problem(rec, model="net", offsets=True))
    assert "m" in obs.unobservable and "lumped/f_z" in obs.unobservable
    d = obs.to_dict()
    combo = next(c for c in d["unobservable_combinations"] if set(c["weights"]) ==
                 {"m", "lumped/f_z"})
    w = combo["weights"]
    # f_z = m g + offset: adding δ to m and −g·δ to the offset leaves every sample unchanged
    assert w["lumped/f_z"] / w["m"] == pytest.approx(-9.81, rel=1e-6)
    assert np.hypot(w["m"], w["lumped/f_z"]) == pytest.approx(1.0)
    for key in ("singular_values", "sigma_min", "sigma_max", "condition_number", "O", "rank",
                "n_parameters", "n_samples", "unobservable", "unobservable_combinations",
                "scaling", "model"):
        assert key in d


def test_agrees_with_estimate():
    from loadid_cli.estimators.batch import BatchLeastSquares

    rec = _sim(angular=FULL.masked((False, False, True)))
    problem = make_problem(rec, model="stacked")
    assert analyze(problem).unobservable == BatchLeastSquares().fit(problem).unobservable


# -- persistent excitation over windows -------------------------------------------------------

def test_windows_match_direct_information_matrix():
    rec = _sim(duration=4.0, rate=25.0)
    problem = make_problem(rec, model="stacked")
    ser = excitation_series(problem, window=1.0, step=0.5)
    t = rec.t
    assert len(ser) == 7
    for k in range(len(ser)):
        sel = np.flatnonzero((t >= ser.t_start[k]) & (t < ser.t_end[k]))
        phi, _ = problem.model.system(rec, problem.kinematics, sel)
        c = np.einsum("tri,trj->ij", phi, phi)  # Σ φᵀφ (2.17)
        lam = np.linalg.eigvalsh(c)
        assert ser.n_samples[k] == sel.size
        assert ser.lambda_min[k] == pytest.approx(lam[0], rel=1e-7)
        assert ser.O[k] == pytest.approx(
            np.exp(np.mean(np.log(np.sqrt(lam)))) / np.sqrt(sel.size), rel=1e-7)


def test_windows_show_when_the_log_excites():
    # still for 3 s, then rotating: λ_min is ~0 in the still windows only
    rate = 50.0
    gate = Sinusoids(amplitude=[0.8, 0.7, 0.9], frequency=[0.2, 1 / 3, 0.5])
    rec = _sim(angular=gate, duration=6.0, rate=rate)
    still = _sim(angular=Sinusoids(), duration=6.0, rate=rate)
    n = int(3 * rate)
    sensors = []
    for a, b in zip(still.sensors, rec.sensors, strict=True):
        def cat(x, y):
            return np.concatenate([x[:n], y[n:]])
        sensors.append(replace(
            b, force=cat(a.force, b.force), torque=cat(a.torque, b.torque),
            position=cat(a.position, b.position),
            rotation=type(b.rotation).concatenate([a.rotation[:n], b.rotation[n:]]),
            linear_velocity=cat(a.linear_velocity, b.linear_velocity),
            angular_velocity=cat(a.angular_velocity, b.angular_velocity),
            linear_acceleration=cat(a.linear_acceleration, b.linear_acceleration),
            angular_acceleration=cat(a.angular_acceleration, b.angular_acceleration)))
    mixed = replace(rec, sensors=tuple(sensors))
    ser = excitation_series(make_problem(mixed, model="stacked"), window=1.0, step=1.0)
    early = ser.t_end <= 3.0
    late = ser.t_start >= 3.0
    assert np.all(ser.O[early] == 0.0) and np.all(ser.rank[early] < 22)
    assert np.all(ser.O[late] > 0.0) and np.all(ser.rank[late] == 22)
    assert ser.lambda_min[late].min() > 1e6 * max(ser.lambda_min[early].max(), 1e-300)


def test_window_longer_than_log_is_an_error():
    from loadid_cli.errors import EstimationError

    problem = make_problem(_sim(duration=2.0), model="stacked")
    with pytest.raises(EstimationError, match="longer than the segment"):
        excitation_series(problem, window=5.0)


def test_gate_raises_not_exciting():
    obs = analyze(make_problem(_sim(angular=Sinusoids()), model="stacked"))
    with pytest.raises(NotExcitingError, match="observability index O = 0") as info:
        check_excitation(obs, require_O=0.1, source="x.csv")
    assert info.value.exit_code == 3
    with pytest.raises(NotExcitingError, match="smallest singular value"):
        check_excitation(obs, require_sigma_min=1.0)
    check_excitation(obs)  # no gate, no error


# -- CLI --------------------------------------------------------------------------------------

@pytest.fixture
def logs(tmp_path):
    write_csv(_sim(duration=4.0), tmp_path / "moving.csv")
    write_csv(_sim(angular=Sinusoids(), duration=4.0), tmp_path / "still.csv")
    return tmp_path


def test_cli_json_and_series(logs):
    series = logs / "pe.csv"
    res = CliRunner().invoke(main, ["observability", str(logs / "moving.csv"), "--model",
                                    "stacked", "--window", "1", "--series", str(series),
                                    "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["model"] == "stacked" and d["scaling"] == "raw" and d["n_parameters"] == 22
    assert d["rank"] == 22 and d["O"] > 0 and d["unobservable"] == []
    lines = series.read_text().splitlines()
    assert lines[0].startswith("t_start,t_end,n_samples,lambda_min")
    assert len(lines) - 1 == len(d["excitation_series"]["O"]) == 7


def test_cli_require_o_exit_code(logs):
    runner = CliRunner()
    bad = runner.invoke(main, ["observability", str(logs / "still.csv"), "--require-O", "0.1"])
    assert bad.exit_code == 3
    assert "not exciting enough" in bad.stderr and "Traceback" not in bad.output
    ok = runner.invoke(main, ["observability", str(logs / "moving.csv"), "--require-O",
                              "0.01", "--scaling", "normalized"])
    assert ok.exit_code == 0, ok.output
    assert "observability index O" in ok.stdout
    sig = runner.invoke(main, ["observability", str(logs / "still.csv"),
                               "--require-sigma-min", "1e-3"])
    assert sig.exit_code == 3


def test_cli_bad_input(logs, tmp_path):
    runner = CliRunner()
    res = runner.invoke(main, ["observability", str(logs / "moving.csv"), "--series", "x.csv"])
    assert res.exit_code == 2 and "--window" in res.output
    res = runner.invoke(main, ["observability", str(logs / "moving.csv"), "--window", "100"])
    assert res.exit_code == 2 and "longer than the segment" in res.stderr
    (tmp_path / "broken.csv").write_text("t,arm1.fx\n0,1\n")
    res = runner.invoke(main, ["observability", str(tmp_path / "broken.csv")])
    assert res.exit_code == 2 and "Traceback" not in res.output


@pytest.mark.parametrize("amplitude", [(0.8, 0.7, 0.9), (0.0, 0.7, 0.9), (0.01, 0.01, 0.9)])
def test_offsets_bound_the_index(amplitude):
    # det of the offset model's Gram matrix is det(ΦᵀΦ)·det(Eᵀ(I−P)E) ≤ det(ΦᵀΦ)·M^q, so
    # O_with^(p+q) ≤ O_without^p for any data (raw scaling, identity offset columns)
    rec = _sim(angular=Sinusoids(amplitude, FULL.frequency, FULL.phase), duration=3.0, seed=4)
    with_off = analyze(make_problem(rec, model="stacked", offsets=True), judge_noise=False)
    no_off = analyze(make_problem(rec, model="stacked", offsets=False), judge_noise=False)
    p, q = no_off.n_parameters, with_off.n_parameters - no_off.n_parameters
    sv_w, sv_n = with_off.singular_values, no_off.singular_values
    m = rec.n_samples
    assert with_off.rank == with_off.n_parameters
    lhs = np.sum(np.log(sv_w)) - (p + q) / 2 * np.log(m)
    rhs = np.sum(np.log(sv_n)) - p / 2 * np.log(m)
    assert lhs <= rhs + 1e-9
