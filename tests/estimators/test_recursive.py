"""RecursiveLeastSquares on logs: agreement with batch, tracking, resets, accuracy."""

from __future__ import annotations

import numpy as np
import pytest

from loadid_cli.errors import EstimationError
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.estimators.core import channel_noise, load_scales
from loadid_cli.estimators.recursive import (
    OnlineRLS,
    RecursiveLeastSquares,
    ResetPolicy,
    textbook_rls,
)
from loadid_cli.estimators.sequences import (
    Sequence,
    convergence_times,
    reference_from_truth,
    restrict_to_sequence,
)
from tests.helpers.payload_change import euler_motion, generate, payload_change_log, thesis_sim


def _stacked(rec):
    return make_problem(rec, model="stacked", offsets=True)


@pytest.fixture(scope="module")
def sim6():
    rec, before, _ = thesis_sim(6.0, rng=np.random.default_rng(11))
    return rec, before


def test_helper_kinematics_are_consistent():
    """ω and ω̇ of the generator against finite differences of its own rotations."""
    t = np.linspace(0.0, 4.0, 40001)
    mo = euler_motion(t)
    dt = t[1] - t[0]
    rel = mo.rotation[1:] * mo.rotation[:-1].inv()
    w_fd = rel.as_rotvec() / dt
    w_mid = 0.5 * (mo.w[1:] + mo.w[:-1])
    np.testing.assert_allclose(w_fd, w_mid, atol=1e-6)
    dw_fd = np.gradient(mo.w, dt, axis=0)
    np.testing.assert_allclose(dw_fd[1:-1], mo.dw[1:-1], atol=1e-5)


@pytest.mark.parametrize("weighting", ["noise", "none"])
def test_lambda_one_diffuse_start_ends_at_batch(sim6, weighting):
    """λ = 1 with a diffuse start gives the batch estimate to 1e-8 relative.

    Both estimators whiten the rows with the same per-channel weights (``weighting='noise'``:
    the noise deviation from third differences, ``channel_noise``; ``'none'``: unweighted),
    so they solve the same least-squares problem.
    """
    rec, _ = sim6
    prob = _stacked(rec)
    batch = BatchLeastSquares(weighting=weighting).fit(prob)
    assert batch.unobservable == ()
    rls = RecursiveLeastSquares(p0=1e10, weighting=weighting).fit(prob)
    scale = load_scales(prob)
    rel = np.abs(rls.theta - batch.theta) / np.maximum(np.abs(batch.theta), scale * 1e-3)
    assert rel.max() < 1e-8
    # the reported standard errors are those of the same problem (classical covariance)
    np.testing.assert_allclose(rls.std, batch.std, rtol=0.2)


def test_block_replay_is_the_per_sample_recursion(sim6):
    """Every trajectory row equals the per-sample square-root filter, λ < 1 and memory."""
    rec, _ = sim6
    prob = make_problem(rec.take(slice(0, 1500)), model="stacked", offsets=True)
    phi, y = prob.model.system(prob.recording, prob.kinematics, prob.index)
    sigma = channel_noise(y)
    phi_w, y_w = phi / sigma[None, :, None], y / sigma[None, :]
    scales = load_scales(prob)
    for kwargs, lam in [({"forgetting": 0.995}, 0.995), ({"memory": 0.2}, np.exp(-1e-3 / 0.2))]:
        rp = RecursiveLeastSquares(p0=1.0, block=0.007, every=0.021, **kwargs).replay(prob)
        online = OnlineRLS(phi.shape[2], forgetting=lam, p0=scales**2)
        rows = {}
        for k in range(phi.shape[0]):
            rows[k] = online.update(phi_w[k], y_w[k])
        idx = np.round((rp.trajectory.t - prob.t[0]) * 1000).astype(int)
        # a row at t0, one every 3 blocks of 7 samples after it (on the grid of ``every``),
        # and the last
        assert len(idx) == (1500 - 1) // 21 + 2
        assert np.all(idx[:-1] % 21 == 0)
        ref = np.array([rows[i] for i in idx])
        # rounding is negligible against each row's own uncertainty …
        assert np.max(np.abs(rp.trajectory.theta - ref) / rp.trajectory.std) < 1e-7
        # … and the end of the replay agrees to 1e-8 relative
        err = np.abs(rp.trajectory.theta[-1] - ref[-1]) / np.maximum(np.abs(ref[-1]),
                                                                      scales * 1e-3)
        assert err.max() < 1e-8
        std_ref = np.sqrt(np.diag(online.covariance))
        np.testing.assert_allclose(rp.trajectory.std[-1], std_ref, rtol=1e-7)


def test_large_initial_covariance(sim6):
    """P₀ = 10⁶ I: the textbook form breaks down, the square-root/information form does not."""
    rec, _ = sim6
    prob = _stacked(rec.take(slice(0, 3000)))
    phi, y = prob.model.system(prob.recording, prob.kinematics, prob.index)
    p = phi.shape[2]
    ols = np.linalg.lstsq(phi.reshape(-1, p), y.ravel(), rcond=None)[0]
    with np.errstate(all="ignore"):
        th_tb, _ = textbook_rls(phi, y, p0=1e6)
    bad = not np.all(np.isfinite(th_tb)) or (
        np.linalg.norm(th_tb - ols) > 1e-3 * np.linalg.norm(ols))
    assert bad
    est = OnlineRLS(p, p0=1e6)
    for k in range(phi.shape[0]):
        est.update(phi[k], y[k])
    assert np.linalg.norm(est.theta - ols) < 1e-8 * np.linalg.norm(ols)


@pytest.mark.slow
def test_forgetting_099_with_weak_excitation_stays_spd():
    """A still load (weak excitation) with λ = 0.99 at 1 kHz for 20 s: no wind-up."""
    rng = np.random.default_rng(5)
    rec, _, _ = thesis_sim(20.0, rng=rng, rates=(0.0, 0.0, 0.0))
    prob = _stacked(rec)
    phi, y = prob.model.system(prob.recording, prob.kinematics, prob.index[:5000])
    with np.errstate(all="ignore"):
        _, cov_tb = textbook_rls(phi, y, forgetting=0.99, p0=1e2)
    assert (not np.all(np.isfinite(cov_tb))) or np.linalg.eigvalsh(
        0.5 * (cov_tb + cov_tb.T))[0] < 0
    p0 = 1.0
    rp = RecursiveLeastSquares(forgetting=0.99, p0=p0).replay(prob)
    scales = load_scales(prob)
    assert np.all(np.isfinite(rp.trajectory.std))
    # no direction is less certain than the prior: the covariance stays below P₀
    assert np.all(rp.trajectory.std <= np.sqrt(p0) * scales * (1 + 1e-9))
    # a still load leaves inertia and mc_z unobservable
    assert {"I_xx", "I_yy", "I_zz", "mc_z"} <= set(rp.estimate.unobservable)


@pytest.mark.slow
def test_payload_change_is_detected_and_tracked():
    """1 kg added at t = 30 s: a reset at the change, the new mass within 2 % by 33 s."""
    rng = np.random.default_rng(7)
    rec, before, after = payload_change_log(rng, duration=36.0, t_change=30.0)
    prob = _stacked(rec)
    rp = RecursiveLeastSquares(reset="detect").replay(prob)
    times = [r.t for r in rp.resets]
    assert len(times) >= 1
    assert all(t >= 30.0 for t in times)  # no false alarm before the change
    assert times[0] < 30.1
    tr = rp.trajectory
    m = tr.column("m")
    late = tr.t >= 33.0
    assert np.all(np.abs(m[late] - after["mass"]) <= 0.02 * after["mass"])
    before_change = (tr.t > 5.0) & (tr.t < 30.0)
    assert np.all(np.abs(m[before_change] - before["mass"]) <= 0.02 * before["mass"])
    assert tr.resets[-1] == len(rp.resets)
    assert rp.estimate.details.n_resets == len(rp.resets)
    assert rp.estimate.details.resets[0].reason == "detect"
    np.testing.assert_allclose(rp.estimate.theta[0], after["mass"], rtol=2e-3)


@pytest.mark.slow
def test_payload_change_is_tracked_with_a_short_memory():
    rng = np.random.default_rng(8)
    rec, _, after = payload_change_log(rng, duration=34.0, t_change=30.0)
    rp = RecursiveLeastSquares(memory=0.5).replay(_stacked(rec))
    tr = rp.trajectory
    m = tr.column("m")
    assert np.all(np.abs(m[tr.t >= 33.0] - after["mass"]) <= 0.02 * after["mass"])
    assert rp.resets == ()


def test_thesis_simulation_accuracy():
    """Mass within 1 % and centre of mass within 5 mm in under 2 s of excitation."""
    rng = np.random.default_rng(9)
    rec, truth, _ = thesis_sim(8.0, rng=rng, start=1.0)
    prob = _stacked(rec)
    rp = RecursiveLeastSquares().replay(prob)
    ref = reference_from_truth(truth, prob.model.parameter_names)
    conv = convergence_times(rp.trajectory, ref, t_start=1.0)
    for name in ("m", "c_x", "c_y", "c_z"):
        assert conv[name]["time"] is not None and conv[name]["time"] < 2.0, (name, conv[name])


def test_static_and_dynamic_sequences():
    """A still first half is reported with unobservable parameters, the moving half without."""
    rng = np.random.default_rng(10)
    rec, _, _ = thesis_sim(10.0, rng=rng, start=5.0)
    prob = _stacked(rec)
    static = restrict_to_sequence(prob, Sequence("static", 0.0, 5.0))
    dynamic = restrict_to_sequence(prob, Sequence("dynamic", 5.0, np.inf))
    est_s = RecursiveLeastSquares().fit(static)
    est_d = RecursiveLeastSquares().fit(dynamic)
    batch_s = BatchLeastSquares().fit(static)
    assert set(batch_s.unobservable) <= set(est_s.unobservable) | {"mc_z"}
    assert {"I_xx", "I_yy", "I_zz"} <= set(est_s.unobservable)
    assert est_d.unobservable == ()
    assert est_s.to_dict()["theta"]["I_xx"] is None


@pytest.mark.parametrize("policy", ["trace:1e-3", "eig:1e-8"])
def test_bound_resets_are_reported_with_their_time(sim6, policy):
    rec, _ = sim6
    rp = RecursiveLeastSquares(reset=policy, p0=1.0).replay(_stacked(rec))
    assert len(rp.resets) >= 1
    kind = policy.split(":")[0]
    assert all(r.reason == kind for r in rp.resets)
    times = np.array([r.t for r in rp.resets])
    assert np.all(np.diff(times) > 0) and times[0] > rec.t[0]
    # the trajectory counts them
    assert rp.trajectory.resets[-1] == len(rp.resets)
    assert np.all(np.diff(rp.trajectory.resets) >= 0)


def test_reset_bound_must_be_below_the_reset_value(sim6):
    rec, _ = sim6
    with pytest.raises(EstimationError, match="reset bound"):
        RecursiveLeastSquares(reset="trace:1e9", p0=1.0).fit(_stacked(rec))


def test_trajectory_csv_columns_and_decimation(sim6):
    rec, _ = sim6
    prob = _stacked(rec)
    rp = RecursiveLeastSquares(every=0.1).replay(prob)
    text = rp.trajectory.to_csv()
    header = text.splitlines()[0].split(",")
    names = list(prob.model.parameter_names)
    assert header == ["t", *names, *(f"{n}_std" for n in names), "resets"]
    dt = np.diff(rp.trajectory.t)
    np.testing.assert_allclose(dt[:-1], 0.1, atol=1e-9)
    assert len(text.splitlines()) == len(rp.trajectory) + 1


def test_fit_does_not_mutate_and_is_repeatable(sim6):
    rec, _ = sim6
    prob = _stacked(rec.take(slice(0, 2000)))
    est = RecursiveLeastSquares(forgetting=0.999)
    a = est.fit(prob)
    b = est.fit(prob)
    np.testing.assert_array_equal(a.theta, b.theta)
    assert est.forgetting == 0.999 and est.reset == ResetPolicy()


def test_initial_estimate_by_name(sim6):
    rec, _ = sim6
    prob = _stacked(rec.take(slice(0, 200)))
    rp = RecursiveLeastSquares(theta0={"m": 3.0}, p0=1e-14, every=0.01).replay(prob)
    # a very confident prior holds the estimate at the initial value
    assert abs(rp.trajectory.column("m")[0] - 3.0) < 1e-3
    with pytest.raises(EstimationError, match="unknown parameter"):
        RecursiveLeastSquares(theta0={"mass": 3.0}).fit(prob)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"forgetting": 0.0},
        {"forgetting": 1.01},
        {"memory": -1.0},
        {"memory": 1.0, "forgetting": 0.99},
        {"reset": "trace"},
        {"reset": "often"},
        {"reset": "detect:3"},
        {"p0": 0.0},
        {"every": 0.0},
        {"block": -1.0},
        {"weighting": "magic"},
    ],
)
def test_bad_hyperparameters_are_refused(kwargs):
    with pytest.raises(ValueError):
        RecursiveLeastSquares(**kwargs)


def test_reset_policy_parse():
    assert ResetPolicy.parse("trace:1e-4") == ResetPolicy("trace", 1e-4)
    assert ResetPolicy.parse("eig:2") == ResetPolicy("eig", 2.0)
    assert ResetPolicy.parse("detect") == ResetPolicy("detect")
    assert ResetPolicy.parse(None) == ResetPolicy("none")
    assert str(ResetPolicy("trace", 1e-4)) == "trace:0.0001"


def test_single_arm_generator_log_is_recovered():
    """A one-arm log of the same generator: RLS ends at the truth within the noise."""
    rng = np.random.default_rng(12)
    from scipy.spatial.transform import Rotation

    t = np.arange(5000) / 500.0
    rec, truth, _ = generate(
        euler_motion(t, rates=(1.2, 1.0, 0.8)), mass=2.0, inertia_com=np.diag([0.3, 0.2, 0.25]),
        sensor_positions=np.array([[0.05, -0.02, 0.15]]),
        sensor_rotations=Rotation.from_euler("xyz", [[0.3, -0.2, 0.5]]),
        noise_std=0.01, rng=rng,
    )
    est = RecursiveLeastSquares().fit(make_problem(rec, model="single", offsets=False))
    err = np.abs(est.theta - np.asarray(truth["theta10"]))
    assert np.all(err <= 5 * est.std + 1e-9)


@pytest.mark.parametrize("lam, mass_tol", [(0.95, None), (0.99, 0.1)])
def test_adaptive_control_range_is_stable(sim6, lam, mass_tol):
    """λ in the report's 0.95–0.99 at 1 kHz: a memory of 20–100 samples, noisy but stable.

    With 20 samples of memory the data barely outweigh the prior (p0 = 1), so only
    boundedness is asserted for λ = 0.95.
    """
    rec, truth = sim6
    prob = _stacked(rec)
    p0 = 1.0
    rp = RecursiveLeastSquares(forgetting=lam, p0=p0).replay(prob)
    tr = rp.trajectory
    assert np.all(np.isfinite(tr.theta)) and np.all(np.isfinite(tr.std))
    assert np.all(tr.std <= np.sqrt(p0) * load_scales(prob) * (1 + 1e-9))
    if mass_tol is not None:  # the mass, the best excited parameter, stays near the truth
        m = tr.column("m")[tr.t > 1.0]
        assert np.median(np.abs(m - truth["mass"])) < mass_tol * truth["mass"]


def test_resets_follow_the_per_sample_recursion(sim6):
    """After every reset the replay continues exactly as OnlineRLS reset at the same sample."""
    rec, _ = sim6
    prob = make_problem(rec.take(slice(0, 2500)), model="stacked", offsets=True)
    rp = RecursiveLeastSquares(reset="trace:2e-2", p0=1.0, forgetting=0.999).replay(prob)
    assert len(rp.resets) >= 2
    phi, y = prob.model.system(prob.recording, prob.kinematics, prob.index)
    sigma = channel_noise(y)
    scales = load_scales(prob)
    online = OnlineRLS(phi.shape[2], forgetting=0.999, p0=scales**2)
    reset_at = {int(round((r.t - prob.t[0]) * 1000)) for r in rp.resets}
    rows = {}
    for k in range(phi.shape[0]):
        rows[k] = online.update(phi[k] / sigma[:, None], y[k] / sigma)
        if k in reset_at:
            online.reset()
    idx = np.round((rp.trajectory.t - prob.t[0]) * 1000).astype(int)
    ref = np.array([rows[i] for i in idx])
    assert np.max(np.abs(rp.trajectory.theta - ref) / rp.trajectory.std) < 1e-6
