"""Honest answers on weakly excited logs (issue 10): weights from the residuals, pose sets,
identifiability by marginal uncertainty, and z-scores of unit RMS on every class of log."""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.estimators.core import (
    _bartlett_smooth,
    kernel_truncation_factor,
    load_scales,
    misfit_warning,
    newey_west_fit_correction,
    newey_west_meat,
    residual_correlation_length,
    residual_weights,
)
from loadid_cli.estimators.poses import average_poses, find_poses
from loadid_cli.estimators.sequences import Sequence, restrict_to_sequence
from loadid_cli.identifiability import DEFAULT_THRESHOLD
from loadid_cli.io import read_csv
from tests.helpers.newton_euler import (
    make_recording,
    random_load,
    random_states,
    smooth_motion,
    truth,
)

DATA = Path(__file__).resolve().parents[2] / "data"
INERTIA = ("I_xx", "I_xy", "I_xz", "I_yy", "I_yz", "I_zz")


@pytest.fixture(scope="module")
def experiment():
    return read_csv(DATA / "thesis-experiment.csv")


# -- the cases of issue 10, "What was seen" 3–4 --------------------------------------------------


def test_experiment_moving_half_reports_com_z_and_hides_the_inertia(experiment):
    est = BatchLeastSquares().fit(make_problem(experiment, segment=(50.0, np.inf)))
    q = est.quantities()
    com, com_std = q["values"]["com"], q["std"]["com"]
    truth_com = np.array([0.0, -0.23, -0.02])
    assert np.all(np.isfinite(com))
    assert np.all(np.abs(com - truth_com) < 3 * com_std)
    assert set(INERTIA) <= set(est.unobservable)
    _combinations_are_determined(est, make_problem(experiment, segment=(50.0, np.inf)))


def test_experiment_whole_log_inertia_is_null_or_consistent(experiment):
    est = BatchLeastSquares().fit(make_problem(experiment))
    cons = est.quantities()["consistency"]
    assert cons.ok is not False
    inertia = [est.value(n) for n in INERTIA]
    assert all(np.isnan(inertia)) or cons.ok


def test_experiment_still_sequence_hides_what_a_still_stretch_confounds(experiment):
    problem = make_problem(experiment)
    static = restrict_to_sequence(problem, Sequence("static", 0.0, 50.0))
    est = BatchLeastSquares().fit(static)
    for name in ("m", "lumped/f_z", "mc_z"):
        assert name in est.unobservable, name
    # what it does determine: the weight along gravity, m + (1/g)·f_z (offset) …
    mass_combo = [c for c in est.combinations if next(iter(c.weights)) == "m"]
    assert mass_combo and mass_combo[0].std < 0.05 * 3.4
    _combinations_are_determined(est, static)


def _still_log(seed: int, n: int = 2000):
    rng = np.random.default_rng(seed)
    load = random_load(rng, 1)
    t = np.arange(n) * 0.002
    rot = Rotation.from_rotvec(np.tile(rng.normal(size=3), (n, 1)))
    z = np.zeros((n, 3))
    return make_recording(load, t, rot, z, z, z, offsets=rng.normal(scale=0.5, size=(1, 6)),
                          noise_std=0.05, rng=rng)


def test_a_log_without_excitation_reports_no_parameter_but_the_weight():
    """The still log of `loadid simulate --excite none`: one held pose. Gravity is constant in
    the sensor frame, so every parameter trades against an offset; only the combinations
    along gravity (the weight plus the force offset, …) are determined."""
    rec = _still_log(1)
    est = BatchLeastSquares().fit(make_problem(rec, model="single", poses=False))
    assert len(est.unobservable) == 16
    assert est.combinations
    _combinations_are_determined(est, make_problem(rec, model="single", poses=False))


def _combinations_are_determined(est, problem):
    """Every printed combination has a standard error within the threshold of its scale."""
    scales = load_scales(problem, np.nan_to_num(est.theta))
    names = list(est.parameter_names)
    for c in est.combinations:
        size = np.sqrt(sum((w * scales[names.index(n)]) ** 2 for n, w in c.weights.items()))
        assert np.isfinite(c.std) and c.std <= DEFAULT_THRESHOLD * size * 1.0001, c.expression


# -- weights from the residuals, misfit -------------------------------------------------------


def test_residual_weights_only_when_the_first_ones_are_wrong():
    y = np.ones((100, 6))
    sigma = np.ones(6)
    assert residual_weights(np.full(6, 1.3), sigma, y, 600, 16) is None  # a common factor
    new = residual_weights(np.array([1, 1, 1, 0.1, 0.1, 0.1]), sigma, y, 600, 16)
    np.testing.assert_allclose(new, np.array([1, 1, 1, 0.1, 0.1, 0.1]) * np.sqrt(600 / 584))
    # few residuals per channel: one weight per triple
    few = residual_weights(np.array([1, 2, 3, 0.1, 0.1, 0.1]), sigma, y, 48, 10)
    assert few[0] == few[1] == few[2] and few[3] == few[5]


def test_misfit_warning_names_the_axes_and_the_factor():
    names = ("a.fx", "a.fy", "a.fz")
    assert misfit_warning(np.array([1.0, 1.1, 2.9]), np.ones(3), names) is None
    w = misfit_warning(np.array([1.0, 40.0, 5.0]), np.ones(3), names)
    assert "a.fy ×40" in w and "a.fz ×5" in w and "a.fx" not in w
    assert w.index("a.fy") < w.index("a.fz")  # worst first


def test_a_model_that_misses_the_offsets_is_flagged():
    rec, _ = _white(3, offsets=3.0)
    est = BatchLeastSquares().fit(make_problem(rec, model="single", offsets=False))
    assert any("residuals exceed the noise" in w for w in est.warnings)
    ok = BatchLeastSquares().fit(make_problem(rec, model="single"))
    assert not any("residuals exceed the noise" in w for w in ok.warnings)


# -- pose sets -------------------------------------------------------------------------------------


def _pose_log(seed: int, n_poses: int = 8, per: int = 200, noise: float = 0.02,
              pose_error: float = 0.05):
    """Held poses with offsets and a per-pose error shared by every sample of the pose."""
    rng = np.random.default_rng(seed)
    load = random_load(rng, 1)
    rots = Rotation.random(n_poses, random_state=int(rng.integers(2**31)))
    which = np.repeat(np.arange(n_poses), per)
    n = which.size
    z = np.zeros((n, 3))
    off = rng.normal(scale=0.5, size=(1, 6))
    rec = make_recording(load, np.arange(n) * 0.001, rots[which], z, z, z, offsets=off,
                         noise_std=noise, rng=rng)
    e = rng.normal(scale=pose_error, size=(n_poses, 6))[which]
    s = rec.sensors[0]
    s = replace(s, force=s.force + e[:, :3], torque=s.torque + 0.1 * e[:, 3:])
    return replace(rec, sensors=(s,)), np.r_[truth(load)["theta10"], off[0]]


def test_pose_sets_are_recognised_with_long_holds_and_one_row_per_pose():
    rec, _ = _pose_log(1, n_poses=7, per=1000)
    poses = find_poses(rec)
    assert poses is not None and poses.n_poses == 7
    np.testing.assert_array_equal(poses.counts, 1000)
    one_row = average_poses(rec, poses)  # a log of one row per pose, stamps moving on
    again = find_poses(one_row)
    assert again is not None and again.n_poses == 7
    rng = np.random.default_rng(2)
    t = np.arange(200) * 0.01
    moving = make_recording(random_load(rng, 1), t, *random_states(rng, t))
    assert find_poses(moving) is None  # a moving log is not a pose set


@pytest.mark.parametrize("seed", [4, 5, 6])
def test_held_samples_do_not_count_as_independent_poses(seed):
    """Seven held poses of 1,000 samples each, with offsets: mass, com and offsets within 3
    standard errors (the Monte-Carlo test below checks that these errors are honest)."""
    rec, theta = _pose_log(seed, n_poses=7, per=1000)
    avg = BatchLeastSquares().fit(make_problem(rec, model="single"))
    assert avg.n_samples == 7
    assert any("static pose set: 7 held poses" in w for w in avg.warnings)
    names = avg.parameter_names
    for j, name in enumerate(names):
        if name == "m" or name.startswith(("mc_", "arm1/")):
            assert abs(avg.theta[j] - theta[j]) < 3 * avg.std[j], name
    q = avg.quantities()
    com = theta[1:4] / theta[0]
    assert np.all(np.abs(q["values"]["com"] - com) < 3 * q["std"]["com"])
    raw = BatchLeastSquares().fit(make_problem(rec, model="single", poses=False))
    assert raw.n_samples == 7000


def test_the_poses_option_on_the_command_line(tmp_path):
    from click.testing import CliRunner

    from loadid_cli.cli import main
    from loadid_cli.io.csv import write_csv

    rec, _ = _pose_log(7, n_poses=7, per=300)
    path = tmp_path / "poses.csv"
    write_csv(rec, path)
    runner = CliRunner()
    auto = runner.invoke(main, ["estimate", str(path), "--json"])
    assert auto.exit_code == 0, auto.output
    assert "static pose set: 7 held poses" in auto.stderr
    import json

    assert json.loads(auto.stdout)["n_samples"] == 7
    off = runner.invoke(main, ["estimate", str(path), "--no-poses", "--json"])
    assert off.exit_code == 0 and json.loads(off.stdout)["n_samples"] == 2100
    # a moving log is no pose set: --poses says why, in one line, exit 2
    rng = np.random.default_rng(8)
    t = np.arange(300) * 0.01
    moving = make_recording(random_load(rng, 1), t, *random_states(rng, t))
    write_csv(moving, tmp_path / "moving.csv")
    bad = runner.invoke(main, ["estimate", str(tmp_path / "moving.csv"), "--poses"])
    assert bad.exit_code == 2
    assert "--poses" in bad.output and "held pose" in bad.output


# -- Monte Carlo: honest standard errors on every class of log ----------------------------------


_T = np.arange(1000) * 0.005  # 5 s at 200 Hz


@lru_cache(maxsize=1)
def _motion():
    """One smooth motion for every log (its integration is the slow part)."""
    rot0, w, dw, acc, _, _ = smooth_motion(_T, amplitude=(1.5, 1.2, 1.0))
    return rot0, w, dw, acc


def _dynamic(seed: int, offsets: float = 0.5):
    """A smooth swing of a random load, without noise; different loads and sensor poses."""
    rng = np.random.default_rng(seed)
    load = random_load(rng, 1)
    off = rng.normal(scale=offsets, size=(1, 6))
    rec = make_recording(load, _T, *_motion(), offsets=off, noise_std=0.0, rng=rng)
    return rec, np.r_[truth(load)["theta10"], off[0]]


def _add(rec, noise: np.ndarray):
    s = rec.sensors[0]
    return replace(rec, sensors=(replace(s, force=s.force + noise[:, :3],
                                         torque=s.torque + noise[:, 3:]),))


def _white(seed, offsets: float = 0.5):
    rec, th = _dynamic(seed, offsets)
    rng = np.random.default_rng(10_000 + seed)
    scale = np.array([0.05, 0.05, 0.1, 0.005, 0.005, 0.01])  # F_z twice as noisy as F_x
    return _add(rec, rng.normal(size=(rec.n_samples, 6)) * scale), th


def _lowpassed(seed):
    rec, th = _dynamic(seed)
    rng = np.random.default_rng(20_000 + seed)
    width = 8
    raw = rng.normal(size=(rec.n_samples + width - 1, 6)) * 0.05 / np.sqrt(width)
    kernel = np.ones(width)
    noise = np.stack([np.convolve(raw[:, j], kernel, "valid") for j in range(6)], axis=1)
    return _add(rec, noise), th


def _misfit(seed):
    """White noise plus an unmodelled, slowly varying wrench (a cable, a hose): residuals
    far above the noise that the third differences show, correlated over 80 ms."""
    rec, th = _dynamic(seed)
    rng = np.random.default_rng(30_000 + seed)
    width = 16
    raw = rng.normal(size=(rec.n_samples + width - 1, 6)) * 0.1 / np.sqrt(width)
    drift = np.stack([np.convolve(raw[:, j], np.hanning(width), "valid") for j in range(6)],
                     axis=1)
    return _add(rec, drift + 0.01 * rng.normal(size=(rec.n_samples, 6))), th


def _poses(seed):
    return _pose_log(seed)


CLASSES = {"white": _white, "low-passed": _lowpassed, "pose set": _poses, "misfit": _misfit}
#: Logs per class. Issue 10 asks for at least 40; with 48 the RMS of one number has a sampling
#: spread of 0.10 to 0.12, so even with exact standard errors (the white class) one of a
#: class's 16 numbers falls outside [0.8, 1.25] in 6 of 20 batches of 48 logs
#: (`python scripts/honest_errors.py`). With 200 the spread is about 0.05.
N_LOGS = 200


def class_z_scores(kind: str, n_logs: int = N_LOGS, start: int = 0
                   ) -> tuple[np.ndarray, tuple[str, ...]]:
    """(estimate − truth)/std of every parameter over logs ``start … start + n_logs − 1``
    of a class (NaN where the parameter is not reported), and the parameter names."""
    make = CLASSES[kind]
    z, names = [], ()
    for seed in range(start, start + n_logs):
        rec, theta = make(seed)
        est = BatchLeastSquares().fit(make_problem(rec, model="single"))
        names = est.parameter_names
        z.append(np.where(est.observable, (est.theta - theta) / est.std, np.nan))
    return np.array(z), names


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(CLASSES))
def test_standard_errors_are_honest_on_every_class_of_log(kind):
    """Over N_LOGS logs, the RMS of (estimate − truth)/std of every number reported in most
    logs is in [0.8, 1.25] (issue 10), and over all of them in [0.9, 1.1]: a standard error
    10 % off on average fails, which the per-number bound alone cannot see at this count
    (the Newey–West errors before the fit correction gave 1.12 and 1.16)."""
    z, names = class_z_scores(kind)
    reported = np.mean(np.isfinite(z), axis=0) >= 0.8
    assert np.sum(reported) >= 10  # mass, first moments and offsets at least
    pooled = float(np.sqrt(np.nanmean(z[:, reported] ** 2)))
    assert 0.9 <= pooled <= 1.1, pooled
    rms = np.sqrt(np.nanmean(z[:, reported] ** 2, axis=0))
    assert np.all((rms >= 0.8) & (rms <= 1.25)), dict(
        zip(np.array(names)[reported], np.round(rms, 2), strict=True))


# -- the Newey–West sandwich of fitted residuals ----------------------------------------------


@pytest.mark.parametrize("bandwidth", [0, 1, 3, 7, 40])
def test_bartlett_smoothing_is_the_kernel_sum(bandwidth):
    x = np.random.default_rng(bandwidth).normal(size=(23, 2, 3))
    lags = np.abs(np.subtract.outer(np.arange(23), np.arange(23)))
    k = np.maximum(0.0, 1.0 - lags / (bandwidth + 1.0))
    np.testing.assert_allclose(_bartlett_smooth(x, bandwidth),
                               np.einsum("bc,cij->bij", k, x), atol=1e-12)


def _fit_correction_by_kernel_matrix(scores, grams, gram_diag, meat, bandwidth):
    """The fixed point of newey_west_fit_correction with the B × B kernel matrix written out:
    T₂ = Σ_bc K_bc G_b G⁻¹ D ḡ_c ĝ_cᵀ D, T₄ = Σ_bc K_bc G_b G⁻¹ D Q D G⁻¹ G_c."""
    nb = scores.shape[0]
    lags = np.abs(np.subtract.outer(np.arange(nb), np.arange(nb)))
    kern = np.maximum(0.0, 1.0 - lags / (bandwidth + 1.0))
    ginv = np.diag(1.0 / gram_diag)
    gbar = kern @ scores
    d = np.ones(scores.shape[1])
    for _ in range(200):
        dd = np.diag(d)
        t2 = sum(kern[b, c] * grams[b] @ ginv @ dd @ np.outer(gbar[c], scores[c]) @ dd
                 for b in range(nb) for c in range(nb))
        t4 = sum(kern[b, c] * grams[b] @ ginv @ dd @ meat @ dd @ ginv @ grams[c]
                 for b in range(nb) for c in range(nb))
        corr = t2 + t2.T - t4
        w, v = np.linalg.eigh(0.5 * (corr + corr.T))
        corr = (v * np.maximum(w, 0.0)) @ v.T
        d_new = np.sqrt(1.0 + np.minimum(np.diag(corr) / np.diag(meat), 1.0))
        if np.max(np.abs(d_new - d)) < 1e-4:
            break
        d = d_new
    shrink = np.sqrt(np.minimum(1.0, np.diag(meat) / np.diag(corr)))  # at most Q's variance
    return shrink[:, None] * corr * shrink[None, :]


@pytest.mark.parametrize(("nb", "bandwidth"), [(12, 2), (30, 1), (8, 6)])
def test_the_fit_correction_is_its_double_sum(nb, bandwidth):
    """The block-sum formulation against the B × B kernel matrix, the bound included (8 blocks
    with a bandwidth of 6: the fit takes most of what the scores show)."""
    rng = np.random.default_rng(nb)
    k = 3
    rows = rng.normal(size=(nb, 5, k)) * np.linspace(0.2, 2.0, nb)[:, None, None]
    grams = np.einsum("bik,bil->bkl", rows, rows)
    g = grams.sum(axis=0)
    # coordinates where the whole Gram matrix is diagonal, as the batch scores are
    w, v = np.linalg.eigh(g)
    grams = np.einsum("ki,bkl,lj->bij", v, grams, v)
    scores = np.einsum("bik,bi->bk", rows, rng.normal(size=(nb, 5))) @ v
    meat = newey_west_meat(scores, bandwidth)
    got = newey_west_fit_correction(scores, grams, w, meat, bandwidth)
    want = _fit_correction_by_kernel_matrix(scores, grams, w, meat, bandwidth)
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-3 * np.abs(want).max())
    assert np.all(np.linalg.eigvalsh(got) >= -1e-9 * np.abs(got).max())  # semidefinite
    assert np.all(np.diag(got) <= np.diag(meat) * (1 + 1e-9))  # the bound


def test_the_corrected_newey_west_variance_of_a_short_fit_is_unbiased():
    """Least squares on 512 samples of noise averaged over 8 samples, four smooth regressors
    (one seen only in the first half): the Newey–West variance from the residual scores is
    25–40 % short; with the fit correction and the kernel factor it is within 15 % for every
    direction and 7 % on average, against the exact xᵀ Σ x (the half-log direction, 64 blocks
    for four parameters, keeps the largest shortfall)."""
    rng = np.random.default_rng(0)
    n, micro, width = 512, 8, 8
    t = np.arange(n) / n
    x = np.linalg.qr(np.column_stack([np.ones(n), np.sin(2 * np.pi * t),
                                      np.cos(2 * np.pi * t),
                                      np.sin(6 * np.pi * t) * (t < 0.5)]))[0]  # G = I
    acf = np.r_[np.arange(width, 0, -1) / width, np.zeros(n - width)]
    exact = np.diag(x.T @ acf[np.abs(np.subtract.outer(np.arange(n), np.arange(n)))] @ x)
    xb = x.reshape(n // micro, micro, 4)
    grams = np.einsum("bik,bil->bkl", xb, xb)
    raw, fixed = [], []
    for _ in range(300):
        eps = np.convolve(rng.normal(size=n + width - 1), np.ones(width), "valid") / np.sqrt(width)
        e = eps - x @ (x.T @ eps)
        scores = np.einsum("bik,bi->bk", xb, e.reshape(-1, micro))
        lag, rho = residual_correlation_length(e[:, None])
        band = int(np.ceil(3 * lag / micro))
        q = newey_west_meat(scores, band)
        corr = newey_west_fit_correction(scores, grams, np.ones(4), q, band)
        raw.append(np.diag(q) / exact)
        fixed.append(np.diag(q + corr) * kernel_truncation_factor(rho, micro * (band + 1))
                     / exact)
    raw, fixed = np.mean(raw, axis=0), np.mean(fixed, axis=0)
    assert np.all(raw < 0.8), raw
    assert np.all(np.abs(fixed - 1) < 0.15) and abs(np.mean(fixed) - 1) < 0.07, fixed


def test_the_kernel_factor_of_a_moving_average():
    """Bartlett weights 1 − l/32 on the triangular autocorrelation of an 8-sample average."""
    rho = np.r_[np.arange(8, 0, -1) / 8, 0.0]
    ll = np.arange(1, 8)
    kept = 1 + 2 * np.sum((1 - ll / 8) * (1 - ll / 32))
    assert kernel_truncation_factor(rho, 32) == pytest.approx(8 / kept)
    assert kernel_truncation_factor(np.array([1.0]), 32) == 1.0
    assert kernel_truncation_factor(np.array([1.0, -0.3]), 8) == 1.0  # never below 1


@settings(max_examples=25)
@given(counts=st.lists(st.integers(1, 40), min_size=2, max_size=9), seed=st.integers(0, 999))
def test_find_poses_recovers_any_sequence_of_holds(counts, seed):
    """Holds of any lengths (one row per pose included) are found exactly, and averaging
    them gives one sample per pose with the pose's mean wrench."""
    rng = np.random.default_rng(seed)
    load = random_load(rng, 1)
    rots = Rotation.random(len(counts), random_state=seed)
    which = np.repeat(np.arange(len(counts)), counts)
    z = np.zeros((which.size, 3))
    rec = make_recording(load, np.arange(which.size) * 0.01, rots[which], z, z, z,
                         noise_std=0.01, rng=rng)
    poses = find_poses(rec)
    assert poses is not None
    np.testing.assert_array_equal(poses.counts, counts)
    avg = average_poses(rec, poses)
    assert avg.n_samples == len(counts)
    last = np.flatnonzero(which == len(counts) - 1)
    np.testing.assert_allclose(avg.sensors[0].force[-1], rec.sensors[0].force[last].mean(axis=0))
