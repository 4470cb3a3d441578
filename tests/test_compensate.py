"""Payload compensation: against Newton–Euler by hand, the bundled log's truth, a simulated
contact, and the CSV and MCAP writers."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from loadid_cli.cli import main
from loadid_cli.compensate import (
    WRENCH_AXES,
    Compensator,
    PayloadParameters,
    compensate,
    compensate_recording,
    net_noise_std,
    read_parameters,
    write_compensated_csv,
    write_compensated_mcap,
)
from loadid_cli.errors import DataFormatError, EstimationError
from loadid_cli.io import load, write_csv
from loadid_cli.io.mcap_write import write_mcap
from loadid_cli.report.urdf import urdf_inertial
from tests.helpers.newton_euler import make_recording, random_load, smooth_motion, truth

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "data" / "thesis-sim.csv"
SIM_TRUTH = ROOT / "data" / "thesis-sim.truth.json"


def _params(load_, offsets, names=("arm1", "arm2")) -> PayloadParameters:
    tr = truth(load_)
    return PayloadParameters(theta=tr["theta10"],
                             offsets={n: offsets[i] for i, n in enumerate(names)},
                             reference=names[0])


@pytest.fixture(scope="module")
def ne_log():
    """A noise-free two-arm log from Newton–Euler, minimum-norm split, with offsets."""
    rng = np.random.default_rng(11)
    load_ = random_load(rng, 2)
    t = np.arange(0, 6, 0.01)
    rot0, w, dw, acc, vel, pos = smooth_motion(t, linear=0.05)
    offsets = rng.normal(scale=0.5, size=(2, 6))
    rec = make_recording(load_, t, rot0, w, dw, acc, vel_c=vel, pos_c=pos, offsets=offsets,
                         rng=rng, distribution="pinv")
    return rec, _params(load_, offsets)


def test_free_load_has_no_external_wrench(ne_log):
    rec, params = ne_log
    comp = compensate_recording(rec, params)
    scale = np.abs(comp.measured).max()
    assert np.abs(comp.external).max() < 1e-9 * scale
    # with the minimum-norm split the per-sensor shares vanish too
    for name in comp.sensors:
        assert np.abs(comp.per_sensor[name]).max() < 1e-9 * scale
    # the per-sensor shares sum to the net external wrench
    xs = comp.grasp.transforms
    total = sum(comp.per_sensor[n] @ x.T for n, x in zip(comp.sensors, xs, strict=True))
    np.testing.assert_allclose(total, comp.external, atol=1e-9 * scale)


def test_known_external_wrench_is_recovered(ne_log):
    """An external wrench added by hand (reference frame) comes back with its sign."""
    rec, params = ne_log
    rng = np.random.default_rng(3)
    w_ext = rng.normal(scale=5.0, size=(rec.n_samples, 6))
    # the sensors now apply G⁺(φθ − w_ext): subtract the pinv share of w_ext from each
    comp0 = compensate_recording(rec, params)
    share = w_ext @ np.linalg.pinv(comp0.grasp.grasp_matrix).T
    sensors = []
    for k, s in enumerate(rec.ordered_sensors()):
        h = np.hstack([s.force, s.torque]) - share[:, 6 * k:6 * k + 6]
        sensors.append(replace(s, force=h[:, :3], torque=h[:, 3:]))
    pushed = replace(rec, sensors=tuple(sensors))
    comp = compensate_recording(pushed, params)
    np.testing.assert_allclose(comp.external, w_ext, atol=1e-8)


def test_vectorised_and_per_sample_forms_agree(ne_log):
    rec, params = ne_log
    one = PayloadParameters(theta=params.theta, offsets={"arm1": params.offsets["arm1"]},
                            reference="arm1", model="single")
    comp = compensate_recording(rec, one)
    s = rec.reference_stream
    twist = np.hstack([s.linear_velocity, s.angular_velocity])
    accel = np.hstack([s.linear_acceleration, s.angular_acceleration])
    vec = compensate(one, s.wrench, s.rotation, twist, accel, gravity=rec.gravity)
    np.testing.assert_allclose(vec, comp.external, atol=1e-10)
    # the per-sample Newton–Euler form (no regressor): a second formulation
    c = Compensator(one, gravity=rec.gravity)
    mats = s.rotation.as_matrix()
    for k in range(0, rec.n_samples, 37):
        np.testing.assert_allclose(c(s.wrench[k], mats[k], twist[k], accel[k]), vec[k],
                                   atol=1e-10)
    # several sensors through the API: the net wrench
    both = np.stack([x.wrench for x in rec.ordered_sensors()], axis=1)
    net = compensate(params, both, s.rotation, twist, accel, gravity=rec.gravity,
                     grasp=compensate_recording(rec, params).grasp)
    np.testing.assert_allclose(net, compensate_recording(rec, params).external, atol=1e-9)


def test_static_only_removes_gravity_and_offsets():
    rng = np.random.default_rng(5)
    load_ = random_load(rng, 1)
    t = np.arange(0, 2, 0.01)
    rot = Rotation.from_rotvec(np.outer(np.ones(t.size), [0.3, -0.2, 0.5]))
    zero = np.zeros((t.size, 3))
    off = rng.normal(size=(1, 6))
    rec = make_recording(load_, t, rot, zero, zero, zero, offsets=off, rng=rng)
    params = _params(load_, off, names=("arm1",))
    static = compensate_recording(rec, params, static_only=True)
    full = compensate_recording(rec, params)
    np.testing.assert_allclose(static.external, 0.0, atol=1e-9)
    np.testing.assert_allclose(full.external, static.external, atol=1e-9)
    # static-only needs only m and mc: inertia may be unobservable
    theta = params.theta.copy()
    theta[4:] = np.nan
    partial = PayloadParameters(theta=theta, offsets=params.offsets, reference="arm1")
    np.testing.assert_allclose(
        compensate_recording(rec, partial, static_only=True).external, 0.0, atol=1e-9)
    with pytest.raises(EstimationError, match="I_xx.*unobservable"):
        compensate_recording(rec, partial)


def test_static_only_on_motion_leaves_the_inertial_wrench(ne_log):
    rec, params = ne_log
    static = compensate_recording(rec, params, static_only=True)
    # what is left is the payload's inertial wrench: large compared with the noise-free zero
    assert np.sqrt(np.mean(static.external ** 2)) > 0.05


def _truth_noise(path: Path, comp) -> np.ndarray:
    tr = json.loads(path.read_text())
    return net_noise_std(comp.grasp, {n: np.array(v["noise_std"]) for n, v in
                                      tr["sensors"].items()})


def test_thesis_sim_truth_leaves_noise_and_estimate_matches():
    """Done-when: truth ≤ 1.1 × the simulated noise on every axis; estimate within 5 %."""
    rec = load(SIM)
    comp = compensate_recording(rec, read_parameters(SIM_TRUTH))
    sd = _truth_noise(SIM_TRUTH, comp)
    ratio_truth = np.sqrt(np.mean(comp.external ** 2, axis=0)) / sd
    assert np.all(ratio_truth <= 1.1), ratio_truth
    r = CliRunner().invoke(main, ["estimate", str(SIM), "--json"])
    assert r.exit_code == 0, r.output
    est = PayloadParameters.from_dict(json.loads(r.stdout), "estimate")
    comp_e = compensate_recording(rec, est)
    ratio_est = np.sqrt(np.mean(comp_e.external ** 2, axis=0)) / sd
    assert np.all(np.abs(ratio_est / ratio_truth - 1) <= 0.05), (ratio_est, ratio_truth)


@pytest.fixture(scope="module")
def contact_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("contact")
    log, tr = d / "contact.csv", d / "contact.truth.json"
    r = CliRunner().invoke(main, ["simulate", "--preset", "thesis-sim", "--duration", "6",
                                  "--contact", "t=2:4,f=0,0,-10", "-o", str(log),
                                  "--truth", str(tr)])
    assert r.exit_code == 0, r.output
    return log, tr


def test_simulated_contact_is_recovered(contact_log):
    """Done-when: the compensated net wrench is the contact while it acts, zero elsewhere."""
    log, tr = contact_log
    rec = load(log)
    data = json.loads(tr.read_text())
    assert data["contacts"] and data["contacts"][0]["t"] == [2.0, 4.0]
    comp = compensate_recording(rec, read_parameters(tr))
    sd = _truth_noise(tr, comp)
    cw = np.column_stack([rec.extras[f"contact.{a}"] for a in WRENCH_AXES])
    inv = rec.reference_stream.rotation.inv()
    expected = np.hstack([inv.apply(cw[:, :3]), inv.apply(cw[:, 3:])])  # world → {1} axes
    z = (comp.external - expected) / sd
    on = (rec.t >= 2.0) & (rec.t < 4.0)
    np.testing.assert_allclose(np.linalg.norm(expected[on, :3], axis=1), 10.0)
    assert np.all(expected[~on] == 0)
    for part in (on, ~on):
        n = int(part.sum())
        # no bias beyond four standard errors of the mean, noise-level scatter, and
        # (nearly) every sample within three noise deviations
        assert np.all(np.abs(z[part].mean(axis=0)) < 4 / np.sqrt(n)), z[part].mean(axis=0)
        assert np.all(np.sqrt(np.mean(z[part] ** 2, axis=0)) < 1.1)
        assert np.mean(np.abs(z[part]) < 3) > 0.99


def test_read_parameters_formats(tmp_path):
    est = read_parameters(SIM_TRUTH)
    assert est.reference == "arm1" and set(est.offsets) >= {"arm1", "arm2"}
    # a URDF with a rotated inertial frame: same θ as the quantities it encodes
    rng = np.random.default_rng(2)
    rot = Rotation.from_euler("xyz", [0.3, -0.4, 1.1])
    principal = np.diag([0.2, 0.3, 0.4])
    c = np.array([0.1, -0.05, 0.2])
    (tmp_path / "p.urdf").write_text(
        '<robot name="r"><link name="l"><inertial>'
        f'<origin xyz="{c[0]} {c[1]} {c[2]}" rpy="0.3 -0.4 1.1"/><mass value="2.5"/>'
        '<inertia ixx="0.2" ixy="0" ixz="0" iyy="0.3" iyz="0" izz="0.4"/>'
        '</inertial></link></robot>')
    u = read_parameters(tmp_path / "p.urdf")
    ic = rot.as_matrix() @ principal @ rot.as_matrix().T
    io = ic + 2.5 * (c @ c * np.eye(3) - np.outer(c, c))
    np.testing.assert_allclose(u.theta, np.r_[2.5, 2.5 * c, io[0, 0], io[0, 1], io[0, 2],
                                              io[1, 1], io[1, 2], io[2, 2]], atol=1e-12)
    # the report's URDF writer round-trips, and a TOML adds offsets
    (tmp_path / "payload.urdf.xml").write_text(urdf_inertial(2.5, c, ic))
    off = rng.normal(size=6).round(3).tolist()
    (tmp_path / "p.toml").write_text(f'reference = "arm1"\nurdf = "payload.urdf.xml"\n'
                                     f'[offsets]\narm1 = {off}\n')
    tp = read_parameters(tmp_path / "p.toml")
    np.testing.assert_allclose(tp.theta, u.theta, atol=1e-8)
    np.testing.assert_allclose(tp.offsets["arm1"], off)


@pytest.mark.parametrize("text, match", [
    ('{"theta": {"m": 1}}', "theta lacks mc_x"),
    ("[1, 2]", "expected a JSON object"),
    ("not json", "not JSON"),
    ('{"mass": 1}', "expected key theta"),
])
def test_bad_json_parameters(tmp_path, text, match):
    p = tmp_path / "p.json"
    p.write_text(text)
    with pytest.raises(DataFormatError, match=match):
        read_parameters(p)


@pytest.mark.parametrize("text, match", [
    # NaN and Infinity are not JSON numbers (Python writes them): null marks unobservable
    ('{"theta": {"m": NaN, "mc_x": 0, "mc_y": 0, "mc_z": 0, "I_xx": 1, "I_xy": 0, '
     '"I_xz": 0, "I_yy": 1, "I_yz": 0, "I_zz": 1}}',
     r"theta\.m is nan; expected a finite number, or null"),
    ('{"mass": Infinity, "com": [0, 0, 0]}', "mass is inf; expected a finite number"),
    ('{"theta": [1, 2, 3], "mass": 1, "com": [0, 0, 0], "inertia_com": 1}',
     "key theta must be an object"),
    ('{"mass": 1, "com": [0, 0, 0], "inertia_com": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], '
     '"model": "bogus"}', "key model is 'bogus'; expected one of single, stacked, net"),
    ('{"mass": 1, "com": [0, 0, 0], "inertia_com": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], '
     '"reference": 5}', "key reference must be a sensor name"),
])
def test_malformed_values_are_named(tmp_path, text, match):
    p = tmp_path / "p.json"
    p.write_text(text)
    with pytest.raises(DataFormatError, match=match):
        read_parameters(p)


@pytest.mark.parametrize("combination, match", [
    # an unknown name was a KeyError (internal error) under --fill-unobservable
    ({"weights": {"bogus": 1.0, "I_yy": 1.0}, "value": 3.0},
     r"identifiable_combinations\[0\] weighs bogus, which is not a parameter"),
    # a null value gave NaN fills and "unobservable ... (or --fill-unobservable)" although
    # the option was given
    ({"weights": {"I_yy": 1.0}, "value": None}, "must have numeric weights and a numeric value"),
    ({"weights": {"I_yy": 1.0}}, "must have numeric weights and a numeric value"),
])
def test_malformed_combinations_are_named(tmp_path, combination, match):
    d = json.loads(SIM_TRUTH.read_text())
    d["theta"]["I_yy"] = None
    d["identifiable_combinations"] = [combination]
    p = tmp_path / "p.json"
    p.write_text(json.dumps(d))
    with pytest.raises(DataFormatError, match=match):
        read_parameters(p)
    r = CliRunner().invoke(main, ["compensate", str(SIM), "--params", str(p), "-o",
                                  str(tmp_path / "x.csv"), "--fill-unobservable"])
    assert r.exit_code == 2 and "internal error" not in r.output, r.output


def test_prior_toml_is_read_as_parameters(tmp_path):
    # the keys of a --prior TOML (inertia as six entries, weight) give the same θ
    (tmp_path / "a.toml").write_text('mass = 2.0\ncom = [0.1, 0, 0]\n'
                                     'inertia_com = [[1, 0.1, 0], [0.1, 2, 0], [0, 0, 2.5]]\n')
    (tmp_path / "b.toml").write_text('mass = 2.0\ncom = [0.1, 0, 0]\n'
                                     'inertia = [1, 0.1, 0, 2, 0, 2.5]\nweight = 3.0\n')
    a, b = read_parameters(tmp_path / "a.toml"), read_parameters(tmp_path / "b.toml")
    np.testing.assert_allclose(b.theta, a.theta, rtol=1e-14)
    (tmp_path / "c.toml").write_text('mass = 2.0\ncom = [0, 0, 0]\ninertia = 3\n')
    with pytest.raises(DataFormatError, match="key inertia must be a 3×3 list"):
        read_parameters(tmp_path / "c.toml")
    (tmp_path / "d.toml").write_text("urdf = 5\n")
    with pytest.raises(DataFormatError, match="key urdf must be a file name"):
        read_parameters(tmp_path / "d.toml")


def test_bad_toml_and_urdf(tmp_path):
    (tmp_path / "a.toml").write_text("mass = 1\ncom = [0, 0, 0]\ncolour = 3\n")
    with pytest.raises(DataFormatError, match="unknown key.*colour"):
        read_parameters(tmp_path / "a.toml")
    (tmp_path / "n.urdf").write_text(
        '<robot><link name="l"><inertial><mass value="nan"/>'
        '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link></robot>')
    with pytest.raises(DataFormatError, match="<mass value> = 'nan'; expected 1 finite number"):
        read_parameters(tmp_path / "n.urdf")
    (tmp_path / "b.urdf").write_text("<robot/>")
    with pytest.raises(DataFormatError, match="no <inertial> element"):
        read_parameters(tmp_path / "b.urdf")


def test_reference_and_offsets_are_checked(ne_log):
    rec, params = ne_log
    with pytest.raises(DataFormatError, match="reference 'left' is not a sensor"):
        compensate_recording(rec, PayloadParameters(theta=params.theta, reference="left"))
    with pytest.raises(DataFormatError, match="offsets for sensor.*arm2"):
        compensate_recording(rec, PayloadParameters(
            theta=params.theta, offsets={"arm1": np.zeros(6)}, reference="arm1"))
    lumped_only = PayloadParameters(theta=params.theta, offsets={"lumped": np.zeros(6)},
                                    reference="arm1", model="net")
    assert compensate_recording(rec, lumped_only).per_sensor is None


def test_csv_copy_keeps_every_cell(tmp_path, ne_log):
    rec, params = ne_log
    src = tmp_path / "in.csv"
    write_csv(rec, src)
    comp = compensate_recording(load(src), params)
    out = tmp_path / "out.csv"
    write_compensated_csv(src, comp, out)
    a = pd.read_csv(src, dtype=str, keep_default_na=False)
    b = pd.read_csv(out, dtype=str, keep_default_na=False)
    assert list(b.columns[: a.shape[1]]) == list(a.columns)
    assert (b[a.columns] == a).all().all()
    np.testing.assert_allclose(b["net.fz_ext"].astype(float), comp.external[:, 2], atol=1e-8)
    np.testing.assert_allclose(b["arm2.tx_ext"].astype(float), comp.per_sensor["arm2"][:, 3],
                               atol=1e-8)
    with pytest.raises(DataFormatError, match="already has column"):
        write_compensated_csv(out, comp, tmp_path / "again.csv")


def test_csv_rows_dropped_by_drop_nan_get_empty_cells(tmp_path, ne_log):
    rec, params = ne_log
    src = tmp_path / "in.csv"
    write_csv(rec, src)
    df = pd.read_csv(src)
    df.loc[5, "arm2.fx"] = np.nan
    df.to_csv(src, index=False)
    r = load(src, drop_nan=True)
    comp = compensate_recording(r, params)
    write_compensated_csv(src, comp, tmp_path / "out.csv")
    b = pd.read_csv(tmp_path / "out.csv")
    assert np.isnan(b.loc[5, "net.fx_ext"]) and np.isfinite(b.loc[6, "net.fx_ext"])
    assert len(b) == len(df)


@pytest.mark.slow
def test_mcap_copy_is_byte_identical_and_readable(tmp_path):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    rec = load(SIM).take(slice(0, 600))
    src = tmp_path / "in.mcap"
    # wall-clock stamps, and arm2's wrench at 50 Hz on stamps of its own
    write_mcap(rec, src, time_origin_ns=1_700_000_000_123_000_000, rates={"arm2.wrench": 50.0})
    rmc = load(src)
    comp = compensate_recording(rmc, read_parameters(SIM_TRUTH))
    out = tmp_path / "out.mcap"
    write_compensated_mcap(src, rmc, comp, out)

    def messages(path):
        with open(path, "rb") as fh:
            return [(ch.topic, sc.name if sc else None, m.log_time, m.publish_time, m.sequence,
                     bytes(m.data)) for sc, ch, m in make_reader(fh).iter_messages()]

    before, after = messages(src), messages(out)
    new = {"/arm1/wrench_external", "/arm2/wrench_external", "/net/wrench_external"}
    assert [m for m in after if m[0] not in new] == before
    counts = {t: sum(m[0] == t for m in after) for t in new}
    # the recording spans the time where every stream has data (no extrapolation)
    assert counts["/arm1/wrench_external"] == counts["/net/wrench_external"] == comp.t.size
    assert 590 <= comp.t.size <= 600
    origin = 1_700_000_000_123_000_000
    t2 = [(m[2] - origin) * 1e-9 for m in before if m[0] == "/arm2/wrench"]
    assert counts["/arm2/wrench_external"] == sum(
        comp.t[0] - 1e-9 <= x <= comp.t[-1] + 1e-9 for x in t2)
    # rosbags reads it; stamps and frame ids are those of the source wrench messages
    with AnyReader([out]) as rd:
        def decoded(topic):
            cons = [c for c in rd.connections if c.topic == topic]
            return [(ts, rd.deserialize(raw, c.msgtype)) for c, ts, raw in rd.messages(cons)]

        src2 = decoded("/arm2/wrench")
        ext2 = decoded("/arm2/wrench_external")
        net = decoded("/net/wrench_external")
    src2 = [x for x in src2 if x[0] in {ts for ts, _ in ext2}]
    assert len(src2) == len(ext2) >= 100
    assert all(a.header.stamp.sec == b.header.stamp.sec and a.header.stamp.nanosec ==
               b.header.stamp.nanosec and b.header.frame_id == "arm2"
               for (_, a), (_, b) in zip(src2, ext2, strict=True))
    assert net[0][1].header.frame_id == "arm1"
    got = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z, m.wrench.torque.x,
                     m.wrench.torque.y, m.wrench.torque.z] for _, m in net])
    np.testing.assert_allclose(got, comp.external, atol=1e-9)
    with pytest.raises(DataFormatError, match="already has topic"):
        write_compensated_mcap(out, load(out), comp, tmp_path / "again.mcap")


@pytest.mark.parametrize("window", [None, 0.1])
def test_same_kinematics_as_estimate(window):
    """Compensating with an estimate reproduces the estimator's own residual RMS, also when
    the accelerations are differentiated (same Savitzky–Golay settings)."""
    from loadid_cli._json import to_jsonable
    from loadid_cli.estimators.base import make_problem
    from loadid_cli.estimators.batch import BatchLeastSquares
    from loadid_cli.frames import DerivativeSettings

    rng = np.random.default_rng(7)
    load_ = random_load(rng, 2)
    t = np.arange(0, 20, 0.01)
    rot0, w, dw, acc, vel, pos = smooth_motion(t, linear=0.05)
    rec = make_recording(load_, t, rot0, w, dw, acc, vel_c=vel, pos_c=pos,
                         offsets=np.full((2, 6), 0.1), noise_std=0.05, rng=rng,
                         with_acceleration=False, distribution="pinv")
    settings = None if window is None else DerivativeSettings(window=window, order=3)
    est = BatchLeastSquares().fit(make_problem(rec, derivative=settings)).to_dict()
    comp = compensate_recording(rec, PayloadParameters.from_dict(to_jsonable(est)),
                                derivative=settings)
    assert comp.derived
    np.testing.assert_allclose(np.sqrt(np.mean(comp.external ** 2, axis=0)),
                               list(est["residual_rms"].values()), rtol=1e-7)


@pytest.mark.slow
def test_damaged_mcap_is_copied_up_to_the_damage(tmp_path):
    from mcap.reader import make_reader

    rec = load(SIM).take(slice(0, 800))
    full = tmp_path / "full.mcap"
    write_mcap(rec, full, chunk_size=1 << 15)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    rmc = load(cut)
    comp = compensate_recording(rmc, read_parameters(SIM_TRUTH))
    out = tmp_path / "out.mcap"
    warns = write_compensated_mcap(cut, rmc, comp, out)
    assert any("damaged after" in w for w in warns)
    with open(out, "rb") as fh:
        got = [(ch.topic, m.log_time, bytes(m.data)) for _, ch, m in
               make_reader(fh).iter_messages(log_time_order=False)]
    with open(full, "rb") as fh:
        orig = [(ch.topic, m.log_time, bytes(m.data)) for _, ch, m in
                make_reader(fh).iter_messages(log_time_order=False)]
    kept = [g for g in got if not g[0].endswith("_external")]
    assert 0 < len(kept) < len(orig) and kept == orig[: len(kept)]
    assert any(g[0] == "/net/wrench_external" for g in got)

@pytest.mark.slow
def test_corrupt_mcap_chunk_is_copied_up_to_the_damage(tmp_path):
    # a chunk whose compressed bytes are damaged (not truncated): the decompressor's error
    # ends the copy with a warning, as a truncation does
    from mcap.reader import make_reader

    rec = load(SIM).take(slice(0, 800))
    full = tmp_path / "full.mcap"
    write_mcap(rec, full, chunk_size=1 << 15)
    data = bytearray(full.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 200] = b"\xaa" * 200
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    rbad = load(bad)
    comp = compensate_recording(rbad, read_parameters(SIM_TRUTH))
    out = tmp_path / "out.mcap"
    warns = write_compensated_mcap(bad, rbad, comp, out)
    assert any("damaged after" in w for w in warns)
    with open(out, "rb") as fh:
        n = sum(1 for _ in make_reader(fh).iter_messages(log_time_order=False))
    assert n > 0


_finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(theta=arrays(float, 10, elements=_finite), off=arrays(float, 6, elements=_finite),
       quat=arrays(float, 4, elements=st.floats(-1, 1)).filter(lambda q: np.linalg.norm(q) > 0.1),
       sample=arrays(float, 18, elements=_finite))
def test_newton_euler_form_equals_the_regressor(theta, off, quat, sample):
    """Property: the per-sample Newton–Euler form and the regressor give the same wrench for
    any parameters, orientation and motion (and the static form drops only the motion)."""
    params = PayloadParameters(theta=theta, offsets={"s": off}, reference="s")
    rot = Rotation.from_quat(quat).as_matrix()
    wrench, twist, accel = sample[:6], sample[6:12], sample[12:]
    vec = compensate(params, wrench, rot, twist, accel)
    one = Compensator(params)(wrench, rot, twist, accel)
    scale = 1 + np.abs(vec).max()
    np.testing.assert_allclose(one, vec, atol=1e-9 * scale)
    stat = Compensator(params, static_only=True)(wrench, rot)
    np.testing.assert_allclose(stat, compensate(params, wrench, rot, static_only=True),
                               atol=1e-9 * scale)
