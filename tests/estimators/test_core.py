"""The estimation core: scales, solves, covariance paths, and invariances of the estimate."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from loadid_cli import identifiability as ident_mod
from loadid_cli.estimators import batch as batch_mod
from loadid_cli.estimators import core
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.estimators.core import (
    MIN_LENGTH_SCALE,
    MIN_MASS_SCALE,
    load_scales,
    long_run_variance_factor,
)
from loadid_cli.estimators.recursive import OnlineRLS, RecursiveLeastSquares
from loadid_cli.models import inertia_about_com, inertia_about_origin, inertia_matrix
from loadid_cli.types import Recording, SensorStream
from tests.helpers.newton_euler import make_recording, random_load, random_states, truth


def _log(seed: int, n: int = 300, n_sensors: int = 1, noise: float = 0.01, offsets=True):
    rng = np.random.default_rng(seed)
    load = random_load(rng, n_sensors)
    t = np.arange(n) * 0.001
    off = rng.normal(scale=0.5, size=(n_sensors, 6)) if offsets else None
    rec = make_recording(load, t, *random_states(rng, t), offsets=off, noise_std=noise,
                         rng=rng)
    return rec, load


# -- scales ------------------------------------------------------------------------------------


def test_load_scales_follow_the_weight_and_the_rough_com():
    rec, load = _log(1, n_sensors=1)
    prob = make_problem(rec, model="single")
    s0 = load_scales(prob)
    weight = np.linalg.norm(np.mean(rec.sensors[0].force, axis=0)) / 9.81
    assert s0[0] == pytest.approx(max(weight, MIN_MASS_SCALE))
    assert s0[1] == pytest.approx(s0[0] * MIN_LENGTH_SCALE)  # no rough c: the floor
    th = np.r_[load.mass, load.mass * np.array([2.0, 0.0, 0.0]), np.zeros(6)]
    s1 = load_scales(prob, th)
    assert s1[1] == pytest.approx(max(load.mass, s0[0]) * 2.0)
    # a rough com beyond 5 m is a failed solve, not a payload
    far = load_scales(prob, np.r_[1.0, 100.0, 0, 0, np.zeros(6)])
    assert far[1] / far[0] == pytest.approx(5.0)


def test_mean_net_force_is_the_mean_of_the_summed_forces_over_the_kept_samples():
    """``mean_net_force``: the sensors of the model, the problem's samples only (a window);
    ``load_scales`` takes its weight from it."""
    rec, _ = _log(2, n=400, n_sensors=2)
    prob = make_problem(rec, model="net", segment=(0.1, 0.3))
    keep = prob.index
    assert 0 < keep.size < rec.t.size
    by_hand = np.mean(rec.sensors[0].force[keep] + rec.sensors[1].force[keep], axis=0)
    np.testing.assert_allclose(core.mean_net_force(prob), by_hand, rtol=1e-12)
    second = rec.sensors[1].name  # the sensors asked for, not the model's
    np.testing.assert_allclose(core.mean_net_force(prob, (second,)),
                               np.mean(rec.sensors[1].force[keep], axis=0), rtol=1e-12)
    single = make_problem(rec, model="single")  # the reference sensor alone
    np.testing.assert_allclose(core.mean_net_force(single), rec.sensors[0].force.mean(axis=0),
                               rtol=1e-12)
    np.testing.assert_array_equal(
        load_scales(prob), core.model_load_scales(prob.model, core.mean_net_force(prob),
                                                  rec.gravity))


def test_index_as_slice_only_for_a_run_of_samples():
    np.testing.assert_equal(core.index_as_slice(np.arange(3, 9)), slice(3, 9))
    gaps = np.array([0, 1, 3, 4])
    assert core.index_as_slice(gaps) is gaps
    empty = np.zeros(0, dtype=int)
    assert core.index_as_slice(empty) is empty
    x = np.arange(20.0)
    np.testing.assert_array_equal(x[core.index_as_slice(np.arange(5, 12))], x[5:12])


@pytest.mark.parametrize("segment", [None, (0.05, 0.25)])
@pytest.mark.parametrize("squeeze", [0.0, 20.0])
def test_internal_wrench_check_from_the_callers_wrenches_is_the_same(segment, squeeze):
    """``internal_wrench_check`` given the stacked measurements (channels then contiguous)
    equals the check that reads the recording, on all samples and on a segment, with and
    without internal wrenches."""
    rng = np.random.default_rng(4)
    load = random_load(rng, 2)
    t = np.arange(400) * 0.001
    rec = make_recording(load, t, *random_states(rng, t), noise_std=0.01, rng=rng,
                         internal_scale=squeeze)
    prob = make_problem(rec, model="stacked", segment=segment)
    h = prob.model.measurements(prob.recording, prob.index)
    a, b = core.internal_wrench_check(prob), core.internal_wrench_check(prob, h)
    assert a.rms == pytest.approx(b.rms, rel=1e-12, abs=1e-15)
    assert a.noise == pytest.approx(b.noise, rel=1e-12, abs=1e-15)
    assert a.warnings == b.warnings


def test_long_run_variance_factor():
    assert long_run_variance_factor(np.ones(1)) == 1.0
    # ρ = (1, 0.5, 0.2): 1 + 2(0.5·2/3 + 0.2·1/3)
    assert long_run_variance_factor(np.array([1.0, 0.5, 0.2])) == pytest.approx(
        1 + 2 * (0.5 * 2 / 3 + 0.2 / 3))
    assert long_run_variance_factor(np.array([1.0, -0.5, -0.5])) == 1.0


# -- parallel axis ---------------------------------------------------------------------------


@given(st.floats(0.1, 10.0), st.lists(st.floats(-1, 1), min_size=3, max_size=3))
def test_parallel_axis_round_trip(m, c):
    c = np.array(c)
    ic = np.diag([0.3, 0.2, 0.25])
    io = inertia_about_origin(m, c, ic)
    np.testing.assert_allclose(inertia_about_com(m, c, io), ic, atol=1e-12)
    # independent: I_o = I_c + m (|c|² I − c cᵀ) gives the moment about an axis u through the
    # origin as uᵀ I_c u + m |u × c|²
    u = np.array([0.6, 0.0, 0.8])
    assert u @ io @ u == pytest.approx(u @ ic @ u + m * np.linalg.norm(np.cross(u, c)) ** 2)
    np.testing.assert_array_equal(inertia_matrix([1, 2, 3, 4, 5, 6])[1, 2], 5)


# -- batch solve paths -----------------------------------------------------------------------


def test_qr_fallback_gives_the_qr_solution(monkeypatch):
    rec, _ = _log(2, n=400)
    prob = make_problem(rec, model="single")
    gram = BatchLeastSquares(solver="gram").fit(prob)
    qr = BatchLeastSquares(solver="qr").fit(prob)
    assert gram.details.solver == "gram" and qr.details.solver == "qr"
    monkeypatch.setattr(batch_mod, "QR_FALLBACK_CONDITION", 1.0)  # every problem falls back
    auto = BatchLeastSquares(solver="auto").fit(prob)
    assert auto.details.solver == "qr"
    assert auto.details.refinement_step is None  # the QR path needs no refinement
    np.testing.assert_allclose(auto.theta, qr.theta, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(auto.theta, gram.theta, rtol=1e-9, atol=1e-12)


def _correlated(rec: Recording, rng, scale: float, width: int) -> Recording:
    """The same log with low-passed noise (a moving average) added to every wrench."""
    kernel = np.ones(width) / np.sqrt(width)
    out = []
    for s in rec.sensors:
        def lp(a):
            noise = rng.normal(scale=scale, size=(a.shape[0] + width - 1, 3))
            return a + np.stack([np.convolve(noise[:, j], kernel, "valid") for j in range(3)],
                                axis=1)
        out.append(replace(s, force=lp(s.force), torque=lp(s.torque)))
    return replace(rec, sensors=tuple(out))


def test_rank_drops_when_the_inflated_noise_hides_a_direction(rng, monkeypatch):
    """A direction kept against the white-noise level but undetermined against the inflated
    one is dropped after the covariance correction, and the solution restricted to the rest."""
    base, _ = _log(3, n=3000, noise=0.0)
    rec = _correlated(base, rng, 0.05, 25)
    prob = make_problem(rec, model="single")
    white = BatchLeastSquares(robust_covariance=False).fit(prob)
    robust = BatchLeastSquares().fit(prob)
    assert robust.details.variance_inflation > 4  # strongly correlated residuals
    sv = white.singular_values
    s_white, s_eff = white.details.effective_noise, robust.details.effective_noise
    # an undetermined bound between the weakest direction's white and inflated errors
    bound = float(np.sqrt(s_white / sv[-1] * s_eff / sv[-1]))
    monkeypatch.setattr(ident_mod, "UNDETERMINED_STD", bound)
    w2 = BatchLeastSquares(robust_covariance=False).fit(prob)
    r2 = BatchLeastSquares().fit(prob)
    p = prob.model.n_parameters
    assert w2.details.rank == p
    # the weakest direction(s) are dropped after the inflation
    assert 0 < r2.details.rank < p
    assert len(r2.unobservable) > 0
    obs = r2.observable
    assert np.all(np.isfinite(r2.theta[obs])) and np.all(np.isnan(r2.theta[~obs]))
    # no information is left along the dropped directions
    rank = np.linalg.matrix_rank(r2.information, tol=1e-9 * np.abs(r2.information).max())
    assert rank == r2.details.rank


def test_information_and_theta_free_match_the_covariance():
    rec, _ = _log(4, n=500)
    est = BatchLeastSquares().fit(make_problem(rec, model="single"))
    assert est.unobservable == ()
    np.testing.assert_allclose(est.information @ est.covariance, np.eye(16), atol=1e-8)
    np.testing.assert_array_equal(est.theta_free, est.theta)
    # a still log: rank deficient; the free solution is a number everywhere
    rng = np.random.default_rng(5)
    load = random_load(rng, 1)
    t = np.arange(400) * 0.001
    rot = Rotation.from_rotvec(np.tile(rng.normal(size=3), (t.size, 1)))
    z = np.zeros((t.size, 3))
    still = make_recording(load, t, rot, z, z, z, noise_std=0.01, rng=rng)
    est = BatchLeastSquares().fit(make_problem(still, model="single"))
    assert est.unobservable
    assert np.all(np.isfinite(est.theta_free))
    obs = est.observable
    np.testing.assert_array_equal(est.theta_free[obs], est.theta[obs])
    # no information along the directions the data leave open, full information elsewhere
    info = est.information
    w = np.linalg.eigvalsh(info / np.abs(info).max())
    assert w.min() > -1e-12
    assert np.sum(w > 1e-12) == est.details.rank < 16
    assert np.all(np.isfinite(est.covariance[np.ix_(obs, obs)]))


# -- RLS replay ------------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs", [{"forgetting": 0.999}, {"memory": 0.3}, {}])
def test_replay_carries_partial_blocks_across_chunks(kwargs):
    """Chunks that end in the middle of a block give the same trajectory as one chunk."""
    rec, _ = _log(6, n=1000)
    prob = make_problem(rec, model="single")
    one = RecursiveLeastSquares(block=0.01, every=0.02, chunk_size=20000, **kwargs).replay(prob)
    many = RecursiveLeastSquares(block=0.01, every=0.02, chunk_size=37, **kwargs).replay(prob)
    np.testing.assert_array_equal(one.trajectory.t, many.trajectory.t)
    np.testing.assert_allclose(many.trajectory.theta, one.trajectory.theta, rtol=1e-9,
                               atol=1e-12)
    np.testing.assert_allclose(many.estimate.theta, one.estimate.theta, rtol=1e-9, atol=1e-12)


@settings(max_examples=40)
@given(p=st.integers(1, 6), r=st.integers(1, 3), t=st.integers(1, 12),
       lam=st.floats(0.8, 1.0), seed=st.integers(0, 2**31 - 1))
def test_update_many_equals_repeated_update(p, r, t, lam, seed):
    rng = np.random.default_rng(seed)
    phi = rng.normal(size=(t, r, p))
    y = rng.normal(size=(t, r))
    a = OnlineRLS(p, forgetting=lam, p0=10.0)
    b = OnlineRLS(p, forgetting=lam, p0=10.0)
    for k in range(t):
        a.update(phi[k], y[k])
    b.update_many(phi, y)
    np.testing.assert_allclose(b.theta, a.theta, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(b.covariance, a.covariance, rtol=1e-8, atol=1e-10)
    assert a.n_updates == b.n_updates == t


# -- invariance of the estimate ---------------------------------------------------------------


def _move_world(rec: Recording, q: Rotation, shift: np.ndarray) -> Recording:
    """The same log seen from another world frame: x' = q x + shift."""
    sensors = []
    for s in rec.sensors:
        sensors.append(SensorStream(
            name=s.name, force=s.force, torque=s.torque,
            position=q.apply(s.position) + shift, rotation=q * s.rotation,
            linear_velocity=q.apply(s.linear_velocity),
            angular_velocity=q.apply(s.angular_velocity),
            linear_acceleration=q.apply(s.linear_acceleration),
            angular_acceleration=q.apply(s.angular_acceleration),
        ))
    return replace(rec, sensors=tuple(sensors), gravity=q.apply(rec.gravity))


_quat = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda v: np.linalg.norm(v) > 0.1)


@settings(max_examples=15)
@given(quat=_quat, shift=st.lists(st.floats(-5, 5), min_size=3, max_size=3),
       seed=st.integers(0, 1000))
def test_estimate_does_not_depend_on_the_world_frame(quat, shift, seed):
    rec, _ = _log(seed, n=200, n_sensors=2)
    moved = _move_world(rec, Rotation.from_quat(quat), np.array(shift))
    a = BatchLeastSquares().fit(make_problem(rec, model="net"))
    b = BatchLeastSquares().fit(make_problem(moved, model="net"))
    assert a.unobservable == b.unobservable
    scale = np.nan_to_num(a.std) + 1e-12
    np.testing.assert_allclose(b.theta, a.theta, rtol=0, atol=1e-6 * scale.max())
    np.testing.assert_allclose(b.std, a.std, rtol=1e-6)


@settings(max_examples=10)
@given(seed=st.integers(0, 1000))
def test_estimate_does_not_depend_on_the_reference_sensor(seed):
    """Mass, the centre of mass in the world and the inertia about it are the same whichever
    sensor is the reference (the parameters are only expressed in another frame)."""
    rec, load = _log(seed, n=300, n_sensors=2, noise=0.0, offsets=False)
    a = BatchLeastSquares().fit(make_problem(rec, model="net", offsets=False))
    b = BatchLeastSquares().fit(make_problem(rec.with_reference("arm2"), model="net",
                                             offsets=False))
    qa, qb = a.quantities()["values"], b.quantities()["values"]
    assert float(qb["mass"]) == pytest.approx(float(qa["mass"]), rel=1e-8)
    s1, s2 = rec.sensor("arm1"), rec.sensor("arm2")
    r1, r2 = s1.rotation[0].as_matrix(), s2.rotation[0].as_matrix()
    np.testing.assert_allclose(s2.position[0] + r2 @ qb["com"], s1.position[0] + r1 @ qa["com"],
                               atol=1e-8)
    np.testing.assert_allclose(r2 @ qb["inertia_com"] @ r2.T, r1 @ qa["inertia_com"] @ r1.T,
                               atol=1e-7)
    # and both are the truth (an independent Newton–Euler log)
    np.testing.assert_allclose(qa["com"], truth(load)["com"], atol=1e-8)


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 4), n=st.integers(0, 60),
       ties=st.booleans(), nan=st.booleans())
def test_row_medians_are_numpys_medians(seed, k, n, ties, nan):
    """The one-selection median of channel_noise against ``np.median`` (odd and even counts,
    repeated values, a NaN)."""
    from loadid_cli.estimators.core import _row_medians

    rng = np.random.default_rng(seed)
    x = rng.normal(size=(k, n))
    if ties:
        x = np.round(x)
    if nan and n:
        x[rng.integers(k), rng.integers(n)] = np.nan
    want = np.median(x, axis=1) if n else np.full(k, np.nan)
    with np.errstate(invalid="ignore"):
        got = _row_medians(x.copy()) if n else want
    np.testing.assert_array_equal(got, want)


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 40), order=st.integers(0, 5),
       spread=st.floats(0, 12))
def test_differences_are_numpys_diff_bit_for_bit(seed, n, order, spread):
    """The in-place differences of channel_noise against ``np.diff(x, n=order)``: the same
    numbers to the bit (values over ``spread`` decades, so that a changed order of the
    subtractions would round differently), and ``x`` untouched."""
    from loadid_cli.estimators.core import _differences

    rng = np.random.default_rng(seed)
    x = rng.normal(size=n) * 10.0 ** rng.uniform(-spread, spread, size=n)
    keep = x.copy()
    got, want = _differences(x, order), np.diff(x, n=order)
    assert got.shape == want.shape
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(x, keep)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 700), log_m=st.integers(0, 6))
def test_segment_spectra_give_the_direct_autocorrelation(seed, n, log_m):
    """The segments' spectra against ``Σ_t x_t x_{t+l}`` summed directly, at every lag below
    the segment length (logs shorter than a segment, whole segments, a partial last one)."""
    rng = np.random.default_rng(seed)
    m = 1 << log_m
    x = np.cumsum(rng.normal(size=n)) * 0.1 + rng.normal(size=n)
    keep = x.copy()
    s, c = core._segment_spectra(x, m)
    power = s[0::2] + s[1::2] + np.where(np.arange(m + 1) % 2, -1.0, 1.0) * c
    got = np.fft.irfft(power, 2 * m)[:m]
    want = np.array([x[: n - lag] @ x[lag:] if lag < n else 0.0 for lag in range(m)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * (x @ x))
    np.testing.assert_array_equal(x, keep)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3000), log_m=st.integers(0, 8))
def test_segment_spectra_are_those_of_numpys_own_padding_bit_for_bit(seed, n, log_m):
    """The segments copied into one zero-padded buffer give the spectra sums that
    ``rfft(rows, 2 m)`` (numpy padding each batch itself) gives, to the bit: batches of
    :data:`core._SEGMENT_BATCH`, the next segment of each batch's last pair, the partial
    rest."""
    rng = np.random.default_rng(seed)
    m = 1 << log_m
    x = rng.normal(size=n) * 10.0 ** rng.uniform(-6, 6)
    full, rest = n // m, n % m
    segs = x[: full * m].reshape(full, m)
    tail = np.zeros((1, m))
    tail[0, :rest] = x[full * m :]
    s, c = np.zeros(2 * (m + 1)), np.zeros(m + 1, dtype=complex)
    for i in range(0, full, core._SEGMENT_BATCH):
        j = min(i + core._SEGMENT_BATCH, full)
        rows = segs[i : j + 1] if j < full else np.concatenate([segs[i:j], tail])
        u = np.fft.rfft(rows, 2 * m, axis=1)
        s += np.einsum("ij,ij->j", u[:-1].view(float), u[:-1].view(float))
        c += np.einsum("ij,ij->j", u[:-1].conj(), u[1:])
    if rest:
        u = np.fft.rfft(tail[0], 2 * m).view(float)
        s += u * u
    got_s, got_c = core._segment_spectra(x, m)
    np.testing.assert_array_equal(got_s, s)
    np.testing.assert_array_equal(got_c, c)


def test_correlation_length_of_a_long_correlation_is_the_direct_one(rng):
    """A correlation longer than the direct lags: the lag and autocorrelation of the spectrum
    path against the mean of the channels' direct sums, lag by lag."""
    from scipy.signal import lfilter

    n = 20_000
    e = lfilter([1.0], [1.0, -0.97], rng.normal(size=(3, n)), axis=1)  # ρ_l ≈ 0.97^l
    lag, rho = core.residual_correlation_length(e, channels_first=True)
    x = e - e.mean(axis=1, keepdims=True)
    x /= np.sqrt(np.einsum("ij,ij->i", x, x))[:, None]
    want = [np.mean([r[: n - k] @ r[k:] for r in x]) for k in range(lag + 1)]
    assert lag > core._DIRECT_LAGS and want[lag] < 0.05 <= min(want[:lag])
    np.testing.assert_allclose(rho, want, rtol=0, atol=1e-13)


def test_correlation_length_takes_either_layout(rng):
    """Channels first or samples first: the same lag and autocorrelation, input untouched."""
    e = np.cumsum(rng.normal(size=(5000, 3)), axis=0) * 0.01 + rng.normal(size=(5000, 3))
    keep = e.copy()
    lag, rho = core.residual_correlation_length(e)
    lag_t, rho_t = core.residual_correlation_length(np.ascontiguousarray(e.T),
                                                    channels_first=True)
    assert lag == lag_t > core._DIRECT_LAGS  # the spectrum path is taken
    np.testing.assert_allclose(rho_t, rho, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(e, keep)


@pytest.mark.parametrize("smooth", [0.0, 0.01])
def test_correlation_length_in_place_is_the_copy(rng, smooth):
    """``overwrite``: the same lag and autocorrelation, bit for bit, with the rows centred
    and scaled in place; without it (or for a layout it cannot overwrite) the input stays."""
    e = np.cumsum(rng.normal(size=(3, 6000)), axis=1) * smooth + rng.normal(size=(3, 6000))
    e[1] *= 40.0  # channels of different scales
    keep = e.copy()
    lag, rho = core.residual_correlation_length(e, channels_first=True)
    np.testing.assert_array_equal(e, keep)
    lag_in, rho_in = core.residual_correlation_length(e, channels_first=True, overwrite=True)
    assert lag_in == lag and np.array_equal(rho_in, rho)
    np.testing.assert_allclose(e.mean(axis=1), 0.0, atol=1e-15)
    np.testing.assert_allclose(np.einsum("ij,ij->i", e, e), 1.0, rtol=1e-12)
    f = np.asfortranarray(keep)  # not C-ordered: read, not written
    assert core.residual_correlation_length(f, channels_first=True, overwrite=True)[0] == lag
    np.testing.assert_array_equal(f, keep)
