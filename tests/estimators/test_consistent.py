"""Physically consistent estimates: parametrization, constrained fit, prior, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import logm
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from loadid_cli.errors import EstimationError
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.estimators.consistent import (
    _PriorTerm,
    _theta_jacobian,
    consistent_from_estimate,
    fit_consistent,
    geodesic_distance,
    log_cholesky_to_theta,
    pseudo_inertia,
    theta_from_pseudo,
    theta_to_log_cholesky,
)
from loadid_cli.priors import BoxPrior, InertialPrior, box_inertia
from loadid_cli.types import PARAMETER_NAMES
from tests.helpers.newton_euler import Load, make_recording, random_states, truth


# -- helpers ---------------------------------------------------------------------------------
def _wls(rec, *, offsets=True, noise=0.05):
    """Plain weighted least squares: min-norm θ̂ and information AᵀA/σ² (independent of batch)."""
    pr = make_problem(rec, model="single", offsets=offsets)
    phi = pr.model.regressor_rows(pr.kinematics, pr.index)
    y = pr.model.measurements(pr.recording, pr.index)
    a = phi.reshape(-1, phi.shape[2]) / noise
    b = y.reshape(-1) / noise
    th = np.linalg.lstsq(a, b, rcond=1e-12)[0]
    return th, a.T @ a, pr.model.parameter_names


def _box_load(mass=2.0, sides=(0.1, 0.3, 0.2), com=(0.05, -0.1, 0.15)):
    """A uniform box whose axes are the sensor's, centre of mass at ``com`` in the sensor frame."""
    return Load(mass, box_inertia(mass, sides), -np.atleast_2d(com), Rotation.identity(1))


def _random_body(rng):
    """A uniform box of random size, pose and mass (``random_load`` need not be realizable)."""
    rot = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
    mass = float(rng.uniform(1.0, 5.0))
    inertia = rot @ box_inertia(mass, rng.uniform(0.05, 0.5, size=3)) @ rot.T
    return Load(mass, inertia, rng.normal(scale=0.3, size=(1, 3)),
                Rotation.random(1, random_state=int(rng.integers(2**31))))


def _static_poses(rng, load, n_poses=8, per_pose=50, noise=0.05, offsets=None):
    rots = Rotation.random(n_poses, random_state=int(rng.integers(2**31)))
    idx = np.repeat(np.arange(n_poses), per_pose)
    t = np.arange(idx.size) * 0.01
    zero = np.zeros((idx.size, 3))
    return make_recording(load, t, rots[idx], zero, zero, zero, noise_std=noise, rng=rng,
                          offsets=offsets)


def _dynamic(rng, load, n=600, noise=0.05, offsets=None):
    t = np.arange(n) * 0.01
    rot0, w, dw, acc = random_states(rng, t)
    return make_recording(load, t, rot0, w, dw, acc, noise_std=noise, rng=rng,
                          offsets=offsets)


def _cost(theta, th_hat, info):
    d = theta - th_hat
    return 0.5 * d @ info @ d


# -- the parametrization ---------------------------------------------------------------------
def test_log_cholesky_first_moment_is_mass_times_t(rng):
    """Rucker & Wensing's Eq. 9 as corrected: h = m t, Σ = m (L Lᵀ + t tᵀ), m = e^{2α}."""
    for _ in range(20):
        x = rng.normal(scale=0.7, size=10)
        a, d1, d2, d3, s12, s23, s13, t1, t2, t3 = x
        theta = log_cholesky_to_theta(x)
        m = np.exp(2 * a)
        tv = np.array([t1, t2, t3])
        lmat = np.array([[np.exp(d1), s12, s13], [0, np.exp(d2), s23], [0, 0, np.exp(d3)]])
        assert theta[0] == pytest.approx(m, rel=1e-12)
        np.testing.assert_allclose(theta[1:4], m * tv, rtol=1e-12, atol=1e-14)
        sigma = m * (lmat @ lmat.T + np.outer(tv, tv))
        np.testing.assert_allclose(pseudo_inertia(theta)[:3, :3], sigma, rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(theta_to_log_cholesky(theta), x, rtol=1e-9, atol=1e-10)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=10, max_size=10))
def test_log_cholesky_round_trip(x):
    x = np.asarray(x)
    theta = log_cholesky_to_theta(x)
    assert np.linalg.eigvalsh(pseudo_inertia(theta))[0] > 0
    np.testing.assert_allclose(theta_to_log_cholesky(theta), x, rtol=1e-6, atol=1e-6)


def test_pseudo_inertia_of_a_body_from_point_masses(rng):
    """P = Σ m_k [r_k; 1][r_k; 1]ᵀ, and θ from the point masses directly."""
    pts = rng.normal(scale=0.2, size=(7, 3))
    ms = rng.uniform(0.1, 1.0, size=7)
    m = ms.sum()
    h = ms @ pts
    inertia = sum(mk * (r @ r * np.eye(3) - np.outer(r, r)) for mk, r in zip(ms, pts,
                                                                          strict=True))
    theta = np.r_[m, h, inertia[0, 0], inertia[0, 1], inertia[0, 2], inertia[1, 1],
                  inertia[1, 2], inertia[2, 2]]
    ext = np.hstack([pts, np.ones((7, 1))])
    np.testing.assert_allclose(pseudo_inertia(theta), (ms[:, None] * ext).T @ ext, atol=1e-12)
    np.testing.assert_allclose(theta_from_pseudo(pseudo_inertia(theta)), theta, atol=1e-12)


def test_jacobians_match_finite_differences(rng):
    x = rng.normal(scale=0.5, size=10)
    h = 1e-6
    fd = np.column_stack([(log_cholesky_to_theta(x + h * e) - log_cholesky_to_theta(x - h * e))
                          / (2 * h) for e in np.eye(10)])
    np.testing.assert_allclose(_theta_jacobian(x), fd, atol=1e-7)
    for prior in (InertialPrior(2.0, np.array([0.1, 0.0, -0.2]), box_inertia(2.0, (0.2, 0.3, 0.4))),
                  BoxPrior((0.2, 0.5, 0.1))):
        term = _PriorTerm.of(prior)
        r, jac = term.residuals(x)
        fd = np.column_stack([(term.residuals(x + h * e)[0] - term.residuals(x - h * e)[0])
                              / (2 * h) for e in np.eye(10)])
        np.testing.assert_allclose(jac, fd, atol=1e-6)


def test_prior_residuals_are_the_geodesic_distance(rng):
    p0 = pseudo_inertia(log_cholesky_to_theta(rng.normal(scale=0.4, size=10)))
    prior = InertialPrior(p0[3, 3], p0[:3, 3] / p0[3, 3],
                          theta_to_inertia_com(theta_from_pseudo(p0)))
    term = _PriorTerm.of(prior)
    for _ in range(5):
        x = rng.normal(scale=0.4, size=10)
        pm = pseudo_inertia(log_cholesky_to_theta(x))
        d = geodesic_distance(pm, p0)
        assert term.distance(x) == pytest.approx(d, rel=1e-9)
        # independent formula: the Frobenius norm of the matrix logarithm of P₀^{-½} P P₀^{-½}
        w0, v0 = np.linalg.eigh(p0)
        half = (v0 / np.sqrt(w0)) @ v0.T
        assert d == pytest.approx(np.linalg.norm(logm(half @ pm @ half)), rel=1e-8)
        # invariant under a change of frame X = [[R, r], [0, 1]]
        xf = np.eye(4)
        xf[:3, :3] = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
        xf[:3, 3] = rng.normal(size=3)
        assert geodesic_distance(xf @ pm @ xf.T, xf @ p0 @ xf.T) == pytest.approx(d, rel=1e-8)
    assert term.distance(theta_to_log_cholesky(prior.theta10())) == pytest.approx(0.0, abs=1e-7)


def theta_to_inertia_com(theta10):
    m, h = theta10[0], theta10[1:4]
    io = np.array([[theta10[4], theta10[5], theta10[6]], [theta10[5], theta10[7], theta10[8]],
                   [theta10[6], theta10[8], theta10[9]]])
    return io - (h @ h * np.eye(3) - np.outer(h, h)) / m


# -- the constrained fit ---------------------------------------------------------------------
def test_consistent_estimate_equals_the_unconstrained_one_when_it_is_consistent(rng):
    load = _random_body(rng)
    off = rng.normal(size=(1, 6))
    th, info, names = _wls(_dynamic(rng, load, offsets=off))
    ce = fit_consistent(th, info, names)
    assert ce.active_constraints == ()
    np.testing.assert_allclose(ce.theta, th, rtol=1e-12, atol=1e-14)
    cov = np.linalg.inv(info)
    np.testing.assert_allclose(ce.covariance, cov, rtol=1e-7, atol=1e-12 * np.abs(cov).max())
    assert set(ce.source.values()) == {"data"}
    tr = truth(load)
    assert ce.values["mass"] == pytest.approx(th[0], rel=1e-12)
    assert abs(ce.values["mass"] - tr["mass"]) < 5 * ce.std["mass"]


@pytest.mark.slow
def test_inconsistent_estimate_is_projected_onto_the_cone_optimally(rng):
    """A thin plate with noisy data: the free estimate leaves the cone; the constrained one is
    on its boundary and no feasible point found by a second solver does better."""
    load = _box_load(2.0, (0.3, 0.2, 1e-4), com=(0.0, 0.0, 0.05))
    found = False
    for _ in range(20):
        th, info, names = _wls(_dynamic(rng, load, n=80, noise=0.5), offsets=False)
        if np.linalg.eigvalsh(pseudo_inertia(th))[0] < 0:
            found = True
            break
    assert found
    ce = fit_consistent(th, info, names)
    pm = pseudo_inertia(ce.theta)
    assert np.linalg.eigvalsh(pm)[0] > -1e-9 * np.abs(pm).max()
    assert ce.active_constraints and "eigenvalue at zero" in ce.active_constraints[0]
    assert ce.details["unconstrained_consistent"] is False
    best = _cost(ce.theta, th, info)
    # second formulation: log-Cholesky least squares from several starts
    fac = np.linalg.cholesky(info).T
    for _ in range(3):
        x0 = theta_to_log_cholesky(ce.theta) + rng.normal(scale=0.3, size=10)
        sol = least_squares(lambda x: fac @ (log_cholesky_to_theta(x) - th), x0,
                            max_nfev=400, xtol=1e-15, ftol=1e-15, gtol=1e-15)
        assert best <= _cost(log_cholesky_to_theta(sol.x), th, info) + 1e-6 * max(best, 1)


def test_offsets_follow_the_inertial_parameters_exactly(rng):
    load = _box_load(1.5, (0.2, 0.2, 1e-4))
    th, info, names = _wls(_dynamic(rng, load, n=60, noise=0.8,
                                    offsets=rng.normal(size=(1, 6))))
    ce = fit_consistent(th, info, names)
    grad = info @ (ce.theta - th)
    # the objective is stationary in the free offsets
    assert np.max(np.abs(grad[10:])) < 1e-8 * np.max(np.abs(info @ th))


def test_static_log_needs_a_prior_for_the_inertia(rng):
    sides, com = (0.1, 0.3, 0.2), (0.05, -0.1, 0.15)
    load = _box_load(2.0, sides, com)
    off = rng.normal(scale=0.5, size=(1, 6))
    th, info, names = _wls(_static_poses(rng, load, offsets=off))
    tr = truth(load, off)
    plain = fit_consistent(th, info, names)
    assert not plain.complete
    assert plain.source["inertia_com_xx"] == "none"
    assert np.isnan(plain.values["inertia_com_xx"])
    ce = fit_consistent(th, info, names, prior=BoxPrior(sides))
    assert ce.complete
    assert ce.active_constraints == ()
    assert ce.source["mass"] == "data"
    for k in ("xx", "yy", "zz"):
        assert ce.source[f"inertia_com_{k}"] == "prior"
    assert "ixx" in ce.prior_entries()["prior"]
    assert "mass" not in ce.prior_entries()["prior"]
    ic = np.array([[ce.values[f"inertia_com_{a}{b}"] for b in "xyz"] for a in "xyz"])
    assert np.linalg.eigvalsh(ic)[0] > 0
    # the box has the estimate's own mass: the inertia is the box's at that mass
    np.testing.assert_allclose(ic, box_inertia(ce.values["mass"], sides), rtol=1e-3, atol=1e-6)
    for key, true in (("mass", tr["mass"]), *((f"com_{a}", tr["com"][i])
                                              for i, a in enumerate("xyz"))):
        assert abs(ce.values[key] - true) < 4 * ce.std[key], key
    for i, name in enumerate(names[10:]):
        assert abs(ce.values[name] - off[0, i]) < 4 * ce.std[name], name


def test_data_determined_directions_ignore_a_wrong_prior(rng):
    """A box 4 to 6 times off on every side (the inertia tens of standard errors off) moves
    no well-determined quantity by more than a quarter of its standard error."""
    load = _box_load(2.0, (0.1, 0.3, 0.2))
    th, info, names = _wls(_dynamic(rng, load, noise=0.005), noise=0.005)
    plain = fit_consistent(th, info, names)
    wrong = fit_consistent(th, info, names, prior=BoxPrior((0.4, 0.05, 0.6)))
    for key, src in wrong.source.items():
        assert src == "data", key
        assert abs(wrong.values[key] - plain.values[key]) < 0.25 * plain.std[key] + 1e-12, key


@pytest.mark.slow
def test_standard_errors_of_data_quantities_are_honest_under_a_rough_prior(rng):
    """40 noisy short logs of a box, a box prior 25-50 % off: the quantities labelled ``data``
    have z-scores against the truth with an RMS in [0.8, 1.25]."""
    sides = (0.1, 0.3, 0.2)
    load = _box_load(2.0, sides)
    tr = truth(load)
    true = {"mass": tr["mass"], **{f"com_{a}": tr["com"][i] for i, a in enumerate("xyz")},
            **{f"inertia_com_{a}{b}": tr["inertia_com"][i, j]
               for i, a in enumerate("xyz") for j, b in enumerate("xyz")}}
    z = []
    for _ in range(40):
        th, info, names = _wls(_dynamic(rng, load, n=100, noise=0.5), noise=0.5)
        ce = fit_consistent(th, info, names, prior=BoxPrior((0.15, 0.25, 0.25)))
        z += [(ce.values[k] - v) / ce.std[k] for k, v in true.items()
              if ce.source[k] == "data"]
    assert len(z) >= 100
    assert 0.8 <= np.sqrt(np.mean(np.square(z))) <= 1.25


def test_a_strong_prior_sets_everything_the_data_leave_open(rng):
    load = _box_load(2.0, (0.1, 0.3, 0.2))
    th, info, names = _wls(_static_poses(rng, load, n_poses=10), offsets=False)
    body = InertialPrior(2.0, np.array([0.05, -0.1, 0.15]), box_inertia(2.0, (0.5, 0.5, 0.5)),
                         "body.toml", weight=1e4)
    ce = fit_consistent(th, info, names, prior=body)
    ic = np.array([[ce.values[f"inertia_com_{a}{b}"] for b in "xyz"] for a in "xyz"])
    np.testing.assert_allclose(ic, body.inertia_com, rtol=2e-3, atol=1e-6)
    assert ce.source["inertia_com_xx"] == "prior"
    assert ce.to_dict()["prior"]["source"] == "body.toml"


def test_bad_inputs_raise_estimation_errors(rng):
    th = np.r_[1.0, np.zeros(9)]
    with pytest.raises(EstimationError, match="expected"):
        fit_consistent(th, np.eye(9), [f"p{k}" for k in range(10)])
    with pytest.raises(EstimationError, match="finite"):
        fit_consistent(np.r_[np.nan, th[1:]], np.eye(10), [f"p{k}" for k in range(10)])


def test_a_prior_that_breaks_the_numerics_is_an_estimation_error():
    # a BoxPrior built in code bypasses parse_prior's range check: the fit's own linear
    # algebra failure must still be the user's error, not an internal one
    import warnings

    th = np.r_[3.0, -1.5, 0, 0, 10.75, 0, 0, 10.75, 0, 10.0]
    info = np.diag([1e4] * 4 + [1e-6] * 6)
    names = list(PARAMETER_NAMES)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(EstimationError, match="numerically singular"):
            fit_consistent(th, info, names, prior=BoxPrior((1e300, 1.0, 1.0)))


def test_adapter_from_a_batch_estimate(rng):
    load = _random_body(rng)
    rec = _dynamic(rng, load, offsets=rng.normal(size=(1, 6)))
    est = BatchLeastSquares().fit(make_problem(rec))
    ce = consistent_from_estimate(est)
    np.testing.assert_allclose(ce.theta, est.theta_free, rtol=1e-12)
    d = est.to_dict()
    assert ce.values["mass"] == pytest.approx(d["mass"], rel=1e-10)
    assert ce.std["mass"] == pytest.approx(d["std"]["mass"], rel=1e-6)


# -- the CLI ---------------------------------------------------------------------------------
def _cli(args):
    from loadid_cli.cli import main

    return CliRunner().invoke(main, args, catch_exceptions=False)


def test_cli_consistent_equals_plain_on_the_simulated_log():
    res = _cli(["estimate", "data/thesis-sim.csv", "--consistent", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    c = d["consistent"]
    assert c["active_constraints"] == []
    assert c["mass"] == pytest.approx(d["mass"], rel=1e-9)
    np.testing.assert_allclose(c["com"], d["com"], rtol=1e-9)
    np.testing.assert_allclose(c["inertia_com"], d["inertia_com"], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(c["std"]["com"], d["std"]["com"], rtol=1e-5)
    assert c["source"]["mass"] == "data"


def test_cli_incomplete_hint_fits_the_prior():
    # the static start of the experiment leaves the inertia open; a box prior has no weight
    # to raise, so the hint must not suggest "a stronger prior (TOML weight)"
    base = ["estimate", "data/thesis-experiment.csv", "--segment", ":40"]
    plain = _cli([*base, "--consistent"])
    assert plain.exit_code == 0, plain.output
    assert "--prior FILE or --prior box:LX,LY,LZ completes the model" in plain.stdout
    box = _cli([*base, "--prior", "box:0.1,0.5,0.1"])
    assert box.exit_code == 0, box.output
    assert "incomplete:" in box.stdout and "TOML weight" not in box.stdout
    assert "a full prior body (a URDF, or a TOML file" in box.stdout


def test_cli_box_prior_on_the_experiment_is_positive_definite_and_near_the_truth():
    truth_d = json.loads(open("data/thesis-experiment.truth.json").read())
    res = _cli(["estimate", "data/thesis-experiment.csv", "--prior", "box:0.12,0.84,0.10",
                "--json"])
    assert res.exit_code == 0, res.output
    c = json.loads(res.stdout)["consistent"]
    assert np.linalg.eigvalsh(np.array(c["inertia_com"]))[0] > 0
    ic_t = np.array(truth_d["inertia_com"])
    for i in range(3):
        for j in range(3):
            if c["source"]["inertia_com"][i][j] in ("data", "both"):
                assert abs(c["inertia_com"][i][j] - ic_t[i, j]) < 3 * c["std"]["inertia_com"][i][j]
    assert abs(c["mass"] - truth_d["mass"]) < 3 * c["std"]["mass"]


@pytest.mark.parametrize("spec, message", [
    ("box:0.1,0,0.2", "side Y is 0"),
    ("box:0.1,-1,0.2", "side Y is -1"),
    ("box:0.1,0.2", "2 side(s)"),
    ("box:a,1,1", "is not a number"),
    ("box:1e300,1,1", "expected a length between"),  # was an internal LinAlgError
    ("box:1e-300,1e-300,1e-300", "expected a length between"),
])
def test_cli_bad_prior_is_one_line_exit_2(spec, message):
    res = CliRunner().invoke(__import__("loadid_cli.cli", fromlist=["main"]).main,
                             ["estimate", "data/thesis-sim.csv", "--prior", spec])
    assert res.exit_code == 2
    assert message in res.output
    assert "Traceback" not in res.output


@pytest.mark.slow
def test_report_with_a_box_prior_writes_a_consistent_urdf(tmp_path):
    """The experiment's own bar as a box prior: payload.urdf.xml exists, its inertia is
    positive definite, its comment names the prior's entries, and the entries that the data
    determine (in part or whole) lie within 3 standard errors of the truth."""
    import xml.etree.ElementTree as ET

    out = tmp_path / "rep"
    res = _cli(["report", "data/thesis-experiment.csv", "--prior", "box:0.12,0.84,0.10",
                "-o", str(out), "-q"])
    assert res.exit_code == 0, res.output
    text = (out / "payload.urdf.xml").read_text()
    assert "entries set by the prior:" in text and "box:0.12,0.84,0.1" in text
    el = ET.fromstring(text[text.index("<inertial>"):])
    a = el.find("inertia").attrib
    ic = np.array([[float(a["ixx"]), float(a["ixy"]), float(a["ixz"])],
                   [float(a["ixy"]), float(a["iyy"]), float(a["iyz"])],
                   [float(a["ixz"]), float(a["iyz"]), float(a["izz"])]])
    assert np.linalg.eigvalsh(ic)[0] > 0
    results = json.loads((out / "results.json").read_text())
    c = results["consistent"]
    np.testing.assert_allclose(ic, c["inertia_com"], rtol=1e-8)
    truth_d = json.loads(open("data/thesis-experiment.truth.json").read())
    checked = 0
    for i in range(3):
        if c["source"]["com"][i] in ("data", "both"):
            assert abs(c["com"][i] - truth_d["com"][i]) < 3 * c["std"]["com"][i]
            checked += 1
        for j in range(3):
            if c["source"]["inertia_com"][i][j] in ("data", "both"):
                err = abs(ic[i, j] - truth_d["inertia_com"][i][j])
                assert err < 3 * c["std"]["inertia_com"][i][j]
                checked += 1
    assert checked >= 5
    assert results["report"]["urdf"]["file"] == "payload.urdf.xml"


def test_cli_prior_file_errors_and_inputs_are_protected(tmp_path):
    from loadid_cli.cli import main

    bad = tmp_path / "bad.urdf"
    bad.write_text('<robot name="p"><link name="bar"/></robot>')
    res = CliRunner().invoke(main, ["estimate", "data/thesis-sim.csv", "--prior", str(bad)])
    assert res.exit_code == 2
    assert f"{bad}: no <inertial> element" in res.output
    good = tmp_path / "bar.toml"
    good.write_text("mass = 3.0\ncom = [-0.5, 0.0, 0.0]\ninertia = [10, 0, 0, 10, 0, 10]\n")
    res = CliRunner().invoke(main, ["estimate", "data/thesis-sim.csv", "--prior", str(good),
                                    "-o", str(good)])
    assert res.exit_code == 2
    assert "refusing to replace" in res.output
    res = CliRunner().invoke(main, ["estimate", "data/thesis-sim.csv", "--prior", str(good),
                                    "--json"])
    assert res.exit_code == 0, res.output
    c = json.loads(res.stdout)["consistent"]
    assert c["prior"]["source"] == str(good)
    assert c["source"]["mass"] == "data"
