"""Closed-loop runs: the logs obey Newton–Euler, G⁺ distributes without internal wrench, the
estimate recovers the truth, and adaptation beats fixed 20 %-off parameters (figure 2.6)."""

from __future__ import annotations

import numpy as np
import pytest

from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.io import read_csv, write_csv
from loadid_cli.simulate.engine import simulate

from .conftest import scenario


def _newton_euler_residual(result):
    """Net wrench of the logged noise-free sensor wrenches against Newton–Euler at the com.

    Independent of the regressor: the com acceleration follows from the reference sensor's
    logged kinematics, the wrenches are moved to the com in world axes one by one.
    """
    rec = result.recording
    truth = result.truth.to_dict()
    m = truth["mass"]
    ref = rec.reference_stream
    r1 = ref.rotation.as_matrix()
    c_w = r1 @ np.asarray(truth["com"])  # com from sensor 1, world axes
    p_c = ref.position + c_w
    w, dw = ref.angular_velocity, ref.angular_acceleration
    a_c = (ref.linear_acceleration + np.cross(dw, c_w) + np.cross(w, np.cross(w, c_w)))
    i_w = r1 @ np.asarray(truth["inertia_com"]) @ r1.transpose(0, 2, 1)
    f_expected = m * (a_c - rec.gravity)
    n_expected = (np.einsum("tij,tj->ti", i_w, dw)
                  + np.cross(w, np.einsum("tij,tj->ti", i_w, w)))
    f_sum = np.zeros_like(f_expected)
    n_sum = np.zeros_like(n_expected)
    for i, s in enumerate(rec.sensors):
        rot = s.rotation.as_matrix()
        f = np.einsum("tij,tj->ti", rot, result.true_wrench[:, i, :3])
        n = np.einsum("tij,tj->ti", rot, result.true_wrench[:, i, 3:])
        f_sum += f
        n_sum += n + np.cross(s.position - p_c, f)
    return f_sum - f_expected, n_sum - n_expected, f_expected, n_expected


@pytest.mark.parametrize("which", ["run_exact", "run_adaptive"])
def test_logged_wrenches_obey_newton_euler(which, request):
    result = request.getfixturevalue(which)
    df, dn, f, n = _newton_euler_residual(result)
    assert np.abs(df).max() < 1e-7 * np.abs(f).max()
    assert np.abs(dn).max() < 1e-7 * np.abs(n).max()


def test_logged_wrench_is_true_wrench_plus_offset_and_noise(run_adaptive):
    rec = run_adaptive.recording
    for i, s in enumerate(rec.sensors):
        e = s.wrench - run_adaptive.true_wrench[:, i]
        offset = np.asarray(run_adaptive.truth.to_dict()["offsets"][s.name])
        std = np.asarray(run_adaptive.truth.to_dict()["sensors"][s.name]["noise_std"])
        sem = std / np.sqrt(e.shape[0])
        assert np.all(np.abs(e.mean(axis=0) - offset) < 5 * sem)
        assert np.all(np.abs(e.std(axis=0) / std - 1) < 0.15)


def test_constraint_drift_is_negligible(run_adaptive):
    assert run_adaptive.max_position_drift < 1e-9
    assert run_adaptive.max_angle_drift < 1e-9


def test_logged_twist_is_the_derivative_of_the_pose(run_exact):
    s = run_exact.recording.reference_stream
    t = run_exact.recording.t
    v_fd = np.gradient(s.position, t, axis=0)
    np.testing.assert_allclose(v_fd[1:-1], s.linear_velocity[1:-1], atol=1e-3)
    a_fd = np.gradient(s.angular_velocity, t, axis=0)
    scale = np.abs(s.angular_acceleration).max()
    np.testing.assert_allclose(a_fd[1:-1], s.angular_acceleration[1:-1], atol=2e-3 * scale)


def test_load_distribution_leaves_no_internal_wrench(run_exact, run_adaptive):
    # exact parameters: the arms apply exactly G⁺h₀, which has no internal part
    noise = np.sqrt(0.005)
    assert run_exact.internal_rms < 0.2 * noise
    internal = np.column_stack([v for k, v in run_adaptive.recording.extras.items()
                                if k.startswith("internal.")])
    assert internal.shape[1] == 12
    # adaptive: once the estimate has converged (after 1 s) it is below the sensor noise
    late = run_adaptive.recording.t > 1.0
    assert np.sqrt(np.mean(internal[late] ** 2)) < 0.5 * noise


def _estimate(recording, model, segment=None):
    problem = make_problem(recording, model=model, segment=segment)
    return BatchLeastSquares().fit(problem).to_dict()


def _check_truth(est, truth):
    assert abs(est["mass"] - truth["mass"]) < 0.005 * truth["mass"]
    assert np.linalg.norm(np.subtract(est["com"], truth["com"])) < 2e-3
    largest = np.linalg.eigvalsh(np.asarray(truth["inertia_com"])).max()
    assert np.abs(np.subtract(est["inertia_com"], truth["inertia_com"])).max() < 0.02 * largest


def test_round_trip_recovers_the_truth(run_adaptive, tmp_path):
    path = tmp_path / "sim.csv"
    write_csv(run_adaptive.recording, path)
    rec = read_csv(path)
    assert rec.sensor_names == ("arm1", "arm2")  # the extras are not taken for sensors
    est = _estimate(rec, "net")
    _check_truth(est, run_adaptive.truth.to_dict())
    np.testing.assert_allclose(est["offsets"]["lumped"], run_adaptive.truth.lumped_offset,
                               atol=0.05)


def test_stacked_and_net_agree(run_adaptive):
    # after the estimator's first second in the loop the arms apply G⁺h₀ closely enough that
    # the stacked model (2.11), which assumes no internal wrench, is unbiased
    net = _estimate(run_adaptive.recording, "net", (1.0, np.inf))
    stacked = _estimate(run_adaptive.recording, "stacked", (1.0, np.inf))
    assert not [w for w in stacked["warnings"] if "internal" in w]
    for key in ("mass", "com", "inertia_com"):
        err = np.abs(np.subtract(stacked[key], run_adaptive.truth.to_dict()[key]))
        assert np.all(err < 4 * np.asarray(stacked["std"][key]) + 1e-12), key
        diff = np.abs(np.subtract(net[key], stacked[key]))
        bar = 4 * np.hypot(np.asarray(net["std"][key]), np.asarray(stacked["std"][key]))
        assert np.all(diff < bar + 1e-12), key
    for name in ("arm1", "arm2"):
        err = np.subtract(stacked["offsets"][name], run_adaptive.truth.to_dict()["offsets"][name])
        assert np.all(np.abs(err) < 4 * np.asarray(stacked["std"]["offsets"][name])), name


def test_estimator_converges_in_the_loop(run_adaptive):
    final = run_adaptive.final_estimate
    truth = run_adaptive.truth.parameters()
    assert abs(final["m"] - truth["m"]) < 0.01 * truth["m"]
    assert abs(final["mc_x"] - truth["mc_x"]) < 0.005 * 3
    est_m = run_adaptive.recording.extras["est.m"]
    assert est_m[0] == pytest.approx(0.8 * truth["m"])  # starts from the 80 % nominal


def test_adaptation_tracks_better_than_fixed_nominal_parameters(run_adaptive, run_fixed):
    """Figure 2.6: RMS ω tracking error with the estimator vs fixed 20 %-off parameters."""
    on, off = run_adaptive.tracking_rms_norm, run_fixed.tracking_rms_norm
    assert on < 0.5 * off
    assert run_fixed.final_estimate == {}
    np.testing.assert_allclose(run_fixed.recording.extras["est.m"], 0.8 * 3.0)


def test_runs_are_reproducible_with_the_seed():
    a = simulate(scenario(duration=0.2, seed=5))
    b = simulate(scenario(duration=0.2, seed=5))
    c = simulate(scenario(duration=0.2, seed=6))
    np.testing.assert_array_equal(a.recording.sensors[0].force, b.recording.sensors[0].force)
    assert not np.array_equal(a.recording.sensors[0].force, c.recording.sensors[0].force)
    # with the estimator off the noise does not feed back: the same motion and true wrenches
    d = simulate(scenario(duration=0.2, seed=5, control__estimator=False))
    e = simulate(scenario(duration=0.2, seed=6, control__estimator=False))
    np.testing.assert_array_equal(d.true_wrench, e.true_wrench)


def test_static_log_has_no_excitation_and_reads_gravity():
    r = simulate(scenario(duration=0.3, motion__excite="none", control__estimator=False,
                          control__nominal_error=0.0))
    w = r.recording.reference_stream.angular_velocity
    assert np.abs(w).max() < 1e-9
    # the net wrench holds the load against gravity: Σ f = −m g in world axes
    f = sum(np.einsum("tij,tj->ti", s.rotation.as_matrix(), r.true_wrench[:, i, :3])
            for i, s in enumerate(r.recording.sensors))
    np.testing.assert_allclose(f, np.broadcast_to(-3.0 * r.recording.gravity, f.shape),
                               atol=1e-9)


def test_single_arm_and_three_arms_run():
    one = scenario(duration=0.2)
    raw = dict(one.spec)
    raw["arms"] = raw["arms"][:1]
    from loadid_cli.simulate.scenario import scenario_from_dict

    r1 = simulate(scenario_from_dict(raw))
    assert r1.recording.sensor_names == ("arm1",)
    raw["arms"] = one.spec["arms"] + [{"name": "arm3", "position": [-0.5, 0.6, 0.1],
                                       "rotation_rotvec_deg": [90.0, 0.0, 0.0]}]
    r3 = simulate(scenario_from_dict(raw))
    df, dn, f, n = _newton_euler_residual(r3)
    assert np.abs(df).max() < 1e-7 * np.abs(f).max()
    assert r3.max_position_drift < 1e-9


def test_estimate_refresh_every_k_steps_still_adapts():
    r = simulate(scenario(duration=1.0, control__estimator_every=10))
    truth = r.truth.parameters()
    assert abs(r.final_estimate["m"] - truth["m"]) < 0.01 * truth["m"]
    est = r.recording.extras["est.m"]  # logged at 200 Hz: every 5 control steps
    # θ̂ changes only at multiples of 10 control steps, i.e. every other logged sample
    changes = np.flatnonzero(np.diff(est) != 0) + 1
    assert changes.size > 10 and np.all(changes % 2 == 0)


def test_simulate_seeds_equals_one_run_per_seed():
    """The shared set-up of :func:`simulate_seeds` changes nothing: each run is bit for bit the
    run of its seed alone, for the compiled loop and the numpy reference."""
    from loadid_cli.simulate.engine import simulate_seeds
    from loadid_cli.simulate.scenario import load_scenario, with_seed

    sc = load_scenario("thesis-sim", duration=0.15)
    for fast in (True, False):
        runs = list(simulate_seeds(sc, [5, 0], fast=fast))
        for seed, got in zip([5, 0], runs, strict=True):
            want = simulate(with_seed(sc, seed), fast=fast)
            assert got.truth.scenario["seed"] == seed
            np.testing.assert_array_equal(got.true_wrench, want.true_wrench)
            for a, b in zip(got.recording.sensors, want.recording.sensors, strict=True):
                np.testing.assert_array_equal(a.wrench, b.wrench)
    assert not np.array_equal(runs[0].recording.sensors[0].force,
                              runs[1].recording.sensors[0].force)
