"""The batch fit from accumulated moments, and from a log streamed chunk by chunk."""

from __future__ import annotations

import numpy as np
import pytest

from loadid_cli.errors import EstimationError
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares, _problem_data, stream_log
from loadid_cli.models import basis_coefficients, regressor, regressor_basis
from tests.helpers.newton_euler import make_recording, random_load, smooth_motion


def _log(rng, n_sensors=2, n=3000, noise=0.05, with_acceleration=True):
    load = random_load(rng, n_sensors)
    t = np.arange(n) * 0.004
    rot0, w, dw, acc, vel, pos = smooth_motion(t, amplitude=(0.6, 0.5, 0.4))
    return make_recording(load, t, rot0, w, dw, acc, vel_c=vel, pos_c=pos, noise_std=noise,
                          offsets=rng.normal(size=(n_sensors, 6)), rng=rng,
                          with_acceleration=with_acceleration)


def _pieces(rec, rng, min_size=1, max_size=700):
    """Consecutive, non-overlapping chunks of random sizes."""
    cuts = [0]
    while cuts[-1] < rec.n_samples:
        cuts.append(min(rec.n_samples, cuts[-1] + int(rng.integers(min_size, max_size))))
    return [rec.take(slice(a, b)) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]


def _close(a, b, rel=1e-10):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    both = np.isfinite(a) & np.isfinite(b)
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    scale = np.maximum(np.abs(b[both]), 1e-12 * max(np.max(np.abs(b[both]), initial=0), 1e-300))
    assert np.all(np.abs(a[both] - b[both]) <= rel * scale), np.max(
        np.abs(a[both] - b[both]) / scale)


def test_regressor_is_a_linear_map_of_the_basis(rng):
    acc, w, dw, g = (rng.normal(size=(200, 3)) for _ in range(4))
    lin = basis_coefficients()
    phi = np.einsum("ops,ts->top", lin, regressor_basis(acc, w, dw, g))
    np.testing.assert_allclose(phi, regressor(acc, w, dw, g), rtol=0, atol=1e-14)
    assert set(np.unique(lin)) <= {-1.0, 0.0, 1.0}


@pytest.mark.parametrize("kind", ["single", "stacked", "net"])
def test_moments_give_the_normal_equations_of_the_explicit_regressor(rng, kind):
    rec = _log(rng, n=800)
    problem = make_problem(rec, model=kind, poses=False)
    sigma = rng.uniform(0.5, 2.0, size=problem.model.n_outputs)
    # the numpy reference: the whole whitened regressor, summed directly
    phi, y = problem.model.system(rec, problem.kinematics, problem.index)
    a = (phi / sigma[None, :, None]).reshape(-1, phi.shape[2])
    b = (y / sigma[None, :]).reshape(-1)
    data = _problem_data(problem, chunk_size=300)
    normal = BatchLeastSquares()._accumulate(data, sigma, "gram")
    _close(normal.gram, a.T @ a, rel=1e-9)
    _close(normal.rhs, a.T @ b, rel=1e-9)
    assert normal.rss == pytest.approx(b @ b, rel=1e-12)
    # and every chunk of rows rebuilt from z is the regressor itself
    rows = np.vstack([r for r, _ in BatchLeastSquares()._rows(data, sigma)])
    np.testing.assert_allclose(rows, a, rtol=0, atol=1e-12 * np.max(np.abs(a)))


def _assert_same_estimate(got, want):
    _close(got.theta_free, want.theta_free)
    # covariances relative to the standard errors (an off-diagonal entry may be ~0)
    sd = np.sqrt(np.abs(np.diag(want.covariance)))
    _close(got.covariance / np.outer(sd, sd) + 2.0, want.covariance / np.outer(sd, sd) + 2.0)
    _close(got.residual_rms, want.residual_rms)
    _close(got.noise_std, want.noise_std)
    assert got.n_samples == want.n_samples and got.t_span == want.t_span
    assert got.unobservable == want.unobservable
    assert got.details.covariance == want.details.covariance
    assert got.details.rank == want.details.rank
    assert got.details.residual_correlation_lag == want.details.residual_correlation_lag
    assert got.warnings == want.warnings


@pytest.mark.parametrize("kind", ["single", "stacked", "net"])
def test_streamed_fit_is_the_whole_log_fit(rng, kind):
    rec = _log(rng)
    est = BatchLeastSquares(chunk_size=512)
    whole = est.fit(make_problem(rec, model=kind, poses=False))
    streamed = est.fit_stream(iter(_pieces(rec, rng)), model=kind)
    _assert_same_estimate(streamed, whole)


def test_streamed_fit_of_a_segment(rng):
    rec = _log(rng)
    est = BatchLeastSquares(chunk_size=400)
    whole = est.fit(make_problem(rec, model="net", segment=(2.0, 9.0), poses=False))
    log = stream_log(_pieces(rec, rng), segment=(2.0, 9.0), chunk_size=400)
    assert log.n_samples == whole.n_samples
    _assert_same_estimate(est.fit_stream(log, model="net"), whole)


def test_stream_rejects_overlapping_chunks_and_missing_accelerations(rng):
    rec = _log(rng, n=600)
    a, b = rec.take(slice(0, 400)), rec.take(slice(300, 600))
    with pytest.raises(EstimationError, match="not after the previous one"):
        BatchLeastSquares().fit_stream([a, b])
    bare = _log(rng, n=600, with_acceleration=False)
    with pytest.raises(EstimationError, match="accelerations"):
        BatchLeastSquares().fit_stream([bare])
    with pytest.raises(EstimationError, match="no sample"):
        BatchLeastSquares().fit_stream(iter(()))


def test_reweighting_from_the_channel_blocks_is_the_full_refit(rng, monkeypatch):
    from dataclasses import replace

    from loadid_cli.estimators import batch

    rec = _log(rng, n=4000)
    s1 = rec.sensors[0]
    # a slow disturbance on f_x that third differences do not see: the weights are redone
    drift = np.zeros_like(s1.force)
    drift[:, 0] = 2.0 * np.sin(0.7 * rec.t)
    rec = replace(rec, sensors=(replace(s1, force=s1.force + drift), *rec.sensors[1:]))
    problem = make_problem(rec, model="stacked", poses=False)
    full = BatchLeastSquares().fit(problem)
    assert full.details.reweighted
    monkeypatch.setattr(batch, "_LIGHT_SAMPLES", 0)
    light = BatchLeastSquares().fit(problem)
    assert light.details.reweighted == full.details.reweighted
    # the full refit's RMS comes from the float32 residual series (about 1e-9 of it), the
    # blocks' from exact sums: the estimates agree to far below their standard errors
    assert light.unobservable == full.unobservable
    sd = np.sqrt(np.diag(full.covariance))
    assert np.nanmax(np.abs(light.theta_free - full.theta_free) / sd) < 1e-6
    _close(light.noise_std, full.noise_std, rel=1e-7)
    _close(np.sqrt(np.diag(light.covariance)), sd, rel=1e-7)


@pytest.mark.parametrize("kind", ["stacked", "net"])
def test_streamed_fit_differentiates_the_twist_as_the_whole_log(rng, kind):
    from loadid_cli.frames import DerivativeSettings

    rec = _log(rng, n=2500, with_acceleration=False)
    settings = DerivativeSettings(window=0.06)
    est = BatchLeastSquares(chunk_size=300)
    whole = est.fit(make_problem(rec, model=kind, segment=(1.0, 8.0), poses=False,
                                 derivative=settings))
    assert whole.details.accelerations is not None
    # pieces shorter than the window too: they wait for the context they need
    log = stream_log(_pieces(rec, rng, max_size=40), segment=(1.0, 8.0), chunk_size=300,
                     t=rec.t, derivative=settings)
    _assert_same_estimate(est.fit_stream(log, model=kind), whole)
    assert est.fit_stream(log, model=kind).details.accelerations == whole.details.accelerations


@pytest.mark.parametrize("kind", ["stacked", "net"])
def test_a_stream_read_again_per_pass_is_the_kept_stream(rng, kind):
    # keep=False keeps only Σ z zᵀ and makes the blocks again from the source for each pass:
    # the same blocks, so the same estimate; the twist is differentiated across the pieces
    from loadid_cli.frames import DerivativeSettings

    rec = _log(rng, n=2500, with_acceleration=False)
    settings = DerivativeSettings(window=0.06)
    est = BatchLeastSquares(chunk_size=300)
    pieces = _pieces(rec, rng, max_size=90)
    kept = stream_log(pieces, segment=(1.0, 8.0), chunk_size=300, t=rec.t,
                      derivative=settings)
    again = stream_log(pieces, segment=(1.0, 8.0), chunk_size=300, t=rec.t,
                       derivative=settings, keep=False)
    assert again.blocks == [] and again.n_samples == kept.n_samples
    np.testing.assert_array_equal(again.zz, kept.zz)
    for a, b in zip(again._blocks(), kept._blocks(), strict=True):
        np.testing.assert_array_equal(a, b)
    whole = est.fit(make_problem(rec, model=kind, segment=(1.0, 8.0), poses=False,
                                 derivative=settings))
    _assert_same_estimate(est.fit_stream(again, model=kind), whole)
    with pytest.raises(EstimationError, match="re-iterable"):
        stream_log(iter(pieces), chunk_size=300, t=rec.t, keep=False)
