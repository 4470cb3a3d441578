"""Batch least squares: exact recovery, honest errors, unobservable directions."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loadid_cli.errors import EstimationError, OptionError
from loadid_cli.estimators.base import inertial_quantities, make_problem, physical_consistency
from loadid_cli.estimators.batch import BatchLeastSquares, _runs
from loadid_cli.estimators.core import channel_noise
from tests.helpers.newton_euler import (
    make_recording,
    random_load,
    random_states,
    smooth_motion,
    truth,
)


def _rel_err(est, ref):
    return np.max(np.abs(est - ref) / np.maximum(np.abs(ref), 1e-3))


@pytest.mark.parametrize("n_sensors", [1, 2, 3])
@pytest.mark.parametrize("offsets", [True, False])
def test_exact_recovery_noise_free(rng, n_sensors, offsets):
    load = random_load(rng, n_sensors)
    t = np.arange(300) * 0.01
    rot0, w, dw, acc = random_states(rng, t)
    off = rng.normal(size=(n_sensors, 6)) if offsets else None
    rec = make_recording(load, t, rot0, w, dw, acc, offsets=off, distribution="pinv")
    tr = truth(load)
    kinds = ["single"] if n_sensors == 1 else ["stacked", "net"]
    for kind in kinds:
        est = BatchLeastSquares().fit(make_problem(rec, model=kind, offsets=offsets))
        assert est.unobservable == ()
        assert _rel_err(est.theta[:10], tr["theta10"]) < 1e-8
        if offsets and kind == "stacked":
            assert _rel_err(est.theta[10:], off.ravel()) < 1e-8
        if offsets and kind == "net":
            xs = est.model.grasp.transforms
            lumped = sum(x @ o for x, o in zip(xs, off, strict=True))
            assert _rel_err(est.theta[10:], lumped) < 1e-8


def test_net_model_with_internal_wrenches_is_exact_and_stacked_warns(rng):
    load = random_load(rng, 2)
    t = np.arange(2000) * 0.005
    rot0, w, dw, acc, vel, pos = smooth_motion(t, amplitude=(0.6, 0.5, 0.4))
    # a smooth squeeze between the arms
    rec = make_recording(load, t, rot0, w, dw, acc, vel_c=vel, pos_c=pos, noise_std=0.05,
                         distribution="pinv", rng=rng)
    from dataclasses import replace

    squeeze = 5.0 * np.sin(t)[:, None] * np.array([1.0, 0.0, 0.0])
    s1, s2 = rec.sensors
    r12 = (s1.rotation.inv() * s2.rotation)
    rec = replace(rec, sensors=(
        replace(s1, force=s1.force + squeeze),
        replace(s2, force=s2.force - (r12.inv()).apply(squeeze),
                torque=s2.torque - r12.inv().apply(np.cross(
                    s1.rotation.inv().apply(s1.position - s2.position), squeeze))),
    ))
    net = BatchLeastSquares().fit(make_problem(rec, model="net"))
    assert abs(net.value("m") - load.mass) / load.mass < 0.005
    stacked = BatchLeastSquares().fit(make_problem(rec, model="stacked"))
    assert any("internal" in w and "--model net" in w for w in stacked.warnings)
    assert not any("internal" in w for w in net.warnings)


@pytest.mark.slow
def test_standard_errors_are_honest(rng):
    """Over repeated noisy logs, errors / reported std have unit RMS (chi-square bounds)."""
    load = random_load(rng, 2)
    t = np.arange(1500) * 0.01
    motion = smooth_motion(t, amplitude=(0.5, 0.5, 0.5), linear=0.05)
    rot0, w, dw, acc, vel, pos = motion
    tr = truth(load)
    zs = []
    for _ in range(40):
        rec = make_recording(load, t, rot0, w, dw, acc, vel_c=vel, pos_c=pos,
                             offsets=np.full((2, 6), 0.1), noise_std=np.sqrt(0.005), rng=rng,
                             with_acceleration=False, distribution="pinv")
        est = BatchLeastSquares().fit(make_problem(rec, model="net"))
        zs.append((est.theta[:10] - tr["theta10"]) / est.std[:10])
    z = np.array(zs)
    rms = np.sqrt(np.mean(z**2))
    # 400 z-scores: the RMS of honest ones lies in [0.85, 1.15] with overwhelming probability
    assert 0.85 < rms < 1.15, rms


@pytest.mark.slow
def test_correlated_noise_inflates_standard_errors(rng):
    """Low-passed sensor noise (correlated in time) must not give optimistic errors."""
    from scipy.signal import butter, sosfiltfilt

    load = random_load(rng, 1)
    t = np.arange(6000) * 0.002
    rot0, w, dw, acc, vel, pos = smooth_motion(t, amplitude=(0.8, 0.8, 0.8))
    tr = truth(load)
    sos = butter(2, 0.05, output="sos")
    zs = []
    for _ in range(20):
        rec = make_recording(load, t, rot0, w, dw, acc, vel_c=vel, pos_c=pos, rng=rng)
        from dataclasses import replace

        s = rec.sensors[0]
        noise = sosfiltfilt(sos, rng.normal(scale=1.0, size=(t.size, 6)), axis=0)
        rec = replace(rec, sensors=(replace(s, force=s.force + noise[:, :3],
                                            torque=s.torque + noise[:, 3:] * 0.1),))
        est = BatchLeastSquares().fit(make_problem(rec, model="single"))
        zs.append((est.theta[:10] - tr["theta10"]) / est.std[:10])
    rms = np.sqrt(np.mean(np.array(zs) ** 2))
    assert rms < 1.5, rms
    naive = BatchLeastSquares(robust_covariance=False).fit(make_problem(rec, model="single"))
    assert np.all(naive.std[:10] < est.std[:10])


def test_static_log_reports_unobservable_parameters(rng):
    load = random_load(rng, 1)
    t = np.arange(2000) * 0.01
    # sensor z axis along gravity: the load hangs still
    rot = Rotation.identity(t.size) * load.sensor_rotations[0].inv()
    z = np.zeros((t.size, 3))
    rec = make_recording(load, t, rot, z, z, z, noise_std=0.07, rng=rng)
    est = BatchLeastSquares().fit(make_problem(rec, model="single", offsets=False))
    assert set(est.unobservable) == {"mc_z", "I_xx", "I_xy", "I_xz", "I_yy", "I_yz", "I_zz"}
    assert np.isnan(est.value("mc_z")) and np.isfinite(est.value("mc_x"))
    d = est.to_dict()
    assert d["theta"]["mc_z"] is None or np.isnan(d["theta"]["mc_z"])
    assert abs(d["mass"] - load.mass) < 5 * d["std"]["mass"]
    # with offsets, the weight and the force offset along gravity are confounded
    est2 = BatchLeastSquares().fit(make_problem(rec, model="single", offsets=True))
    assert "m" in est2.unobservable and "arm1/f_z" in est2.unobservable
    exprs = [c.expression for c in est2.combinations]
    assert any("m" in e and "arm1/f_z" in e for e in exprs)


def test_too_few_samples_is_an_estimation_error(rng):
    load = random_load(rng, 1)
    t = np.arange(2) * 0.01
    rec = make_recording(load, t, *random_states(rng, t))
    with pytest.raises(EstimationError, match="expected at least"):
        BatchLeastSquares().fit(make_problem(rec, model="single"))


def test_channel_noise_estimates_white_noise(rng):
    t = np.linspace(0, 10, 10000)
    y = np.column_stack([5 * np.sin(t), 0.3 * rng.normal(size=t.size) + np.cos(3 * t)])
    y[:, 0] += 0.1 * rng.normal(size=t.size)
    np.testing.assert_allclose(channel_noise(y), [0.1, 0.3], rtol=0.05)


def test_inertial_quantities_parallel_axis():
    m, c = 3.0, np.array([-0.5, 0.0, 0.0])
    ic = 10 * np.eye(3)
    io = ic + m * (c @ c * np.eye(3) - np.outer(c, c))
    th = np.r_[m, m * c, io[0, 0], io[0, 1], io[0, 2], io[1, 1], io[1, 2], io[2, 2]]
    q = inertial_quantities(th)
    np.testing.assert_allclose(q["com"], c)
    np.testing.assert_allclose(q["inertia_com"], ic, atol=1e-12)


def test_physical_consistency_flags_impossible_inertia():
    assert physical_consistency(1.0, np.diag([1.0, 1.0, 1.5])).ok is True
    bad = physical_consistency(1.0, np.diag([0.1, 0.1, 1.0]))
    assert bad.ok is False and bad.checks.triangle_inequalities is False
    assert bad.failed == ("triangle_inequalities",)
    assert physical_consistency(-1.0, np.eye(3)).checks.mass_positive is False
    unknown = physical_consistency(float("nan"), np.full((3, 3), np.nan))
    assert unknown.ok is None and unknown.principal_moments is None


def test_fit_leaves_its_input_alone_and_is_repeatable(rng):
    load = random_load(rng, 1)
    t = np.arange(100) * 0.01
    rec = make_recording(load, t, *random_states(rng, t))
    force = rec.sensors[0].force.copy()
    est = BatchLeastSquares(threshold=0.5)
    prob = make_problem(rec)
    a, b = est.fit(prob), est.fit(prob)
    np.testing.assert_array_equal(rec.sensors[0].force, force)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    with pytest.raises(OptionError):
        BatchLeastSquares(threshold=-1)


def test_stacked_is_checked_against_net_on_the_bundled_logs():
    """Regression on data/: in thesis-experiment the stacked model's centre of mass is biased
    although the internal wrench is below the noise sample by sample; the comparison with the
    net model flags it. In thesis-sim (G⁺ distribution, small squeeze) the two agree."""
    from pathlib import Path

    from loadid_cli.io import read_csv

    data = Path(__file__).resolve().parents[2] / "data"
    exp = read_csv(data / "thesis-experiment.csv")
    stacked = BatchLeastSquares().fit(make_problem(exp, model="stacked"))
    assert stacked.details.internal_wrench_rms < stacked.details.internal_wrench_noise
    assert stacked.details.stacked_vs_net_max_z > 4
    assert any("stacked and net estimates" in w and "--model net" in w
               for w in stacked.warnings)
    sim = read_csv(data / "thesis-sim.csv")
    ok = BatchLeastSquares().fit(make_problem(sim, model="stacked"))
    assert ok.details.stacked_vs_net_max_z < 4
    assert not any("stacked and net estimates" in w for w in ok.warnings)


@pytest.mark.parametrize("seed", range(20))
def test_runs_gather_the_columns_they_are_made_of(seed):
    """The residual pass's slices of the columns in the rows gather what np.take does."""
    rng = np.random.default_rng(seed)
    d = int(rng.integers(1, 30))
    cols = np.flatnonzero(rng.random(d) < rng.uniform(0.1, 1.0))
    z = rng.normal(size=(5, d))
    out = np.full((5, cols.size), np.nan)
    runs = _runs(cols)
    for (a, b), (c, e) in runs:
        out[:, a:b] = z[:, c:e]
    np.testing.assert_array_equal(out, np.take(z, cols, axis=1))
    # one slice per run of consecutive columns
    assert len(runs) == (0 if cols.size == 0 else 1 + int(np.sum(np.diff(cols) != 1)))


def test_row_mean_squares_are_numpys_mean_bit_for_bit():
    """The residual RMS a channel at a time: the same bits as ``np.mean(x**2, axis=1)``,
    with a NaN and an infinity among the rows."""
    from loadid_cli.estimators.batch import _row_mean_squares

    x = np.random.default_rng(7).normal(size=(5, 100_003)) * np.array([[1e-6, 1, 3, 1e6, 1]]).T
    x[3, 17] = np.nan
    x[4, 5] = np.inf
    np.testing.assert_array_equal(_row_mean_squares(x), np.mean(x**2, axis=1))


def test_stacked_maps_in_one_pass_are_those_of_each_model(rng):
    """A stacked model's measurements, the net model's and the internal wrench, taken in one
    pass (``_Maps``), are the numbers of one pass each and of the models themselves; the
    two kept maps are handed over once."""
    from loadid_cli.estimators import batch as batch_mod

    load = random_load(rng, 2)
    t = np.arange(400) * 0.002
    rot0, w, dw, acc = random_states(rng, t)
    rec = make_recording(load, t, rot0, w, dw, acc, offsets=rng.normal(size=(2, 6)),
                         internal_scale=3.0)
    prob = make_problem(rec, model="stacked")
    data = batch_mod._problem_data(prob, chunk_size=64)  # several chunks
    model, net = data.model, data.model.with_kind("net")
    n_s = len(model.grasp.names)
    y = data.measurements(model)
    assert y.flags.f_contiguous
    np.testing.assert_array_equal(y, batch_mod._z_map(data.chunks(), model.basis_maps(n_s)[1].T,
                                                      prob.n_samples))
    np.testing.assert_allclose(y, model.measurements(rec), rtol=0, atol=1e-12)
    kept = data.measurements(net)
    np.testing.assert_array_equal(kept, batch_mod._z_map(data.chunks(),
                                                         net.basis_maps(n_s)[1].T,
                                                         prob.n_samples))
    np.testing.assert_allclose(kept, net.measurements(rec), rtol=1e-12, atol=1e-10)
    again = data.measurements(net)  # handed over: computed anew, the same numbers
    assert again is not kept and np.array_equal(again, kept)
    iw = data.internal_wrench(model)
    wrench = batch_mod._z_map(data.chunks(), batch_mod._internal_map(model, n_s),
                              prob.n_samples)
    np.testing.assert_allclose(wrench, model.internal_wrench(rec), rtol=0, atol=1e-10)
    direct = batch_mod.internal_wrench_summary(wrench)
    assert (iw.rms, iw.noise, iw.warnings) == (direct.rms, direct.noise, direct.warnings)
    # into the memory handed back (the spent stacked measurements): the same numbers there
    scratch = np.full((model.n_outputs, prob.n_samples), np.nan)
    into = data.internal_wrench(model, scratch=scratch)
    assert (into.rms, into.noise, into.warnings) == (iw.rms, iw.noise, iw.warnings)
    np.testing.assert_array_equal(scratch.T, wrench)
    wrong = np.full((model.n_outputs, prob.n_samples + 1), np.nan)  # not its shape: unused
    data.internal_wrench(model, scratch=wrong)
    assert np.isnan(wrong).all()


def test_z_map_over_the_columns_it_reads_is_the_full_product(rng):
    from loadid_cli.estimators import batch as batch_mod

    chunks = [rng.normal(size=(50, 9)), rng.normal(size=(31, 9))]
    for rows in ([3, 4, 5], [0, 4, 8], list(range(9)), []):
        m = np.zeros((9, 4))
        m[rows] = rng.normal(size=(len(rows), 4))
        got = batch_mod._z_map(iter(chunks), m, 81)
        np.testing.assert_allclose(got, np.vstack(chunks) @ m, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("chunk_size", [64, 37, 8, 5])
def test_residual_pass_is_the_definition_in_any_chunking(rng, chunk_size):
    """The residual pass (residuals written in place by the product, the scores over the
    columns the rows read, micro blocks read in place and a padded last one) against the
    definition: ẽ = (y − Φθ)/σ, and per micro block of a chunk Σ_k Σ_j ẽ_kj A_kj in the
    observable scaled coordinates, A = Φ/σ."""
    from loadid_cli.estimators import batch as batch_mod

    load = random_load(rng, 2)
    t = np.arange(301) * 0.002
    rot0, w, dw, acc = random_states(rng, t)
    rec = make_recording(load, t, rot0, w, dw, acc, offsets=rng.normal(size=(2, 6)))
    prob = make_problem(rec, model="stacked")
    data = batch_mod._problem_data(prob, chunk_size=chunk_size)
    est = BatchLeastSquares(chunk_size=chunk_size)
    sigma = rng.uniform(0.5, 2.0, size=data.model.n_outputs)
    normal = est._accumulate(data, sigma, "gram")
    rough = batch_mod.rough_solution(normal)
    scales = batch_mod._Scales(*data.scales(data.model, rough))
    sol = est._solve(data, sigma, normal, scales, rough)
    sol = replace(sol, theta=sol.theta + rng.normal(size=sol.theta.size) * 1e-3)
    res = est._residual_pass(data, sigma, sol)

    phi, y = data.model.system(rec, prob.kinematics)
    a = phi / sigma[None, :, None]
    e = (y - phi @ sol.theta) / sigma[None, :]
    np.testing.assert_allclose(res.whitened, e.T, rtol=0, atol=1e-11)
    k = sol.ident.rank
    to_v = sol.ident.scales[:, None] * sol.ident.right_vectors[:, :k]
    per_sample = np.einsum("nj,njp->np", e, a) @ to_v
    want = []
    for lo in range(0, prob.n_samples, chunk_size):
        part = per_sample[lo : lo + chunk_size]
        want += [part[i : i + 8].sum(axis=0) for i in range(0, part.shape[0], 8)]
    np.testing.assert_allclose(res.scores, np.array(want), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(res.atr, np.einsum("nj,njp->p", e, a), rtol=1e-9, atol=1e-9)

    # into a given array (the measurements' memory of the last fit): the same numbers there
    buf = np.full((data.model.n_outputs, prob.n_samples), np.nan)
    into = est._residual_pass(data, sigma, sol, out=buf)
    assert into.whitened is buf
    np.testing.assert_array_equal(buf, res.whitened)
    np.testing.assert_array_equal(into.scores, res.scores)
    np.testing.assert_array_equal(into.atr, res.atr)


@pytest.mark.parametrize("weighting", ["noise", "none"])
def test_last_fit_in_the_measurements_memory_is_the_same_fit(rng, monkeypatch, weighting):
    """The last weighted fit writes its residuals into the measurements it was given (their
    transpose is one channel per row); the estimate is that of a fit into new memory, bit for
    bit, and a layout that does not fit (C-ordered y) is left alone."""
    from loadid_cli.estimators import batch as batch_mod

    load = random_load(rng, 2)
    t = np.arange(600) * 0.002
    rot0, w, dw, acc = random_states(rng, t)
    rec = make_recording(load, t, rot0, w, dw, acc, offsets=rng.normal(size=(2, 6)))
    prob = make_problem(rec, model="stacked")
    est = BatchLeastSquares(chunk_size=64, weighting=weighting)
    data = batch_mod._problem_data(prob, chunk_size=64)
    y = data.measurements(data.model)
    sigma = batch_mod.noise_weights(y, weighting)
    fresh = est._fit_weighted(data, y.copy(order="F"), sigma)
    spent_y = y.copy(order="F")
    spent = est._fit_weighted(data, spent_y, sigma, spend=True)
    assert not np.array_equal(spent_y, y)  # the residuals took its memory
    kept_y = np.ascontiguousarray(y)
    est._fit_weighted(data, kept_y, sigma, spend=True)
    np.testing.assert_array_equal(kept_y, y)  # not the residuals' layout: left alone
    np.testing.assert_array_equal(spent.theta, fresh.theta)
    np.testing.assert_array_equal(spent.covariance, fresh.covariance)
    np.testing.assert_array_equal(spent.residual_rms, fresh.residual_rms)
    np.testing.assert_array_equal(spent.noise_std, fresh.noise_std)
    assert spent.details == fresh.details
