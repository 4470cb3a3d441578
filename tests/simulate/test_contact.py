"""External contact wrenches on the load (``--contact``): in the dynamics, the log and the truth."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from loadid_cli.cli import main
from loadid_cli.cli.simulate import ContactType
from loadid_cli.frames import reference_kinematics, wrench_transform
from loadid_cli.io import read_csv
from loadid_cli.models import regressor
from loadid_cli.simulate.engine import CONTACT_COLUMNS, contact_wrench, simulate
from loadid_cli.simulate.scenario import Contact, ScenarioError, scenario_from_dict

from .conftest import preset_dict

FORCE = np.array([0.0, 0.0, -10.0])
TORQUE = np.array([0.5, -0.3, 0.2])


def _exact(duration: float, contacts: list[dict]) -> dict:
    """thesis-sim with true parameters, no noise, no offsets, no estimator."""
    raw = copy.deepcopy(preset_dict())
    raw["duration"] = duration
    raw["control"]["estimator"] = False
    raw["control"]["nominal_error"] = 0.0
    raw["arm_defaults"]["noise_variance"] = 0.0
    raw["arm_defaults"]["offset"] = 0.0
    raw["contacts"] = contacts
    return raw


@pytest.fixture(scope="module")
def contact_run():
    raw = _exact(0.6, [{"t": [0.2, 0.4], "force": FORCE.tolist(), "torque": TORQUE.tolist()}])
    return simulate(scenario_from_dict(raw, source="<contact>"))


def test_sensors_and_contact_together_obey_newton_euler(contact_run):
    """Σ sensor wrenches + contact = Newton–Euler of the load, computed independently here."""
    rec = contact_run.recording
    sc_truth = contact_run.truth
    ref = rec.reference_stream
    r1 = ref.rotation.as_matrix()
    c_w = r1 @ sc_truth.com
    p_c = ref.position + c_w
    w, dw = ref.angular_velocity, ref.angular_acceleration
    a_c = ref.linear_acceleration + np.cross(dw, c_w) + np.cross(w, np.cross(w, c_w))
    i_w = r1 @ sc_truth.inertia_com @ r1.transpose(0, 2, 1)
    f_total = sc_truth.mass * (a_c - rec.gravity)
    n_total = np.einsum("tij,tj->ti", i_w, dw) + np.cross(w, np.einsum("tij,tj->ti", i_w, w))
    f_sum = np.zeros_like(f_total)
    n_sum = np.zeros_like(n_total)
    for i, s in enumerate(rec.sensors):
        rot = s.rotation.as_matrix()
        f = np.einsum("tij,tj->ti", rot, contact_run.true_wrench[:, i, :3])
        f_sum += f
        n_sum += (np.einsum("tij,tj->ti", rot, contact_run.true_wrench[:, i, 3:])
                  + np.cross(s.position - p_c, f))
    ext = contact_run.contact_wrench
    # the contact acts at the origin of {1}, which is the reference sensor's origin
    f_ext, n_ext = ext[:, :3], ext[:, 3:] + np.cross(ref.position - p_c, ext[:, :3])
    scale = np.abs(f_total).max()
    np.testing.assert_allclose(f_sum + f_ext, f_total, atol=1e-7 * scale)
    np.testing.assert_allclose(n_sum + n_ext, n_total, atol=1e-7 * np.abs(n_total).max())
    on = (rec.t >= 0.2) & (rec.t < 0.4)
    assert on.sum() == 40
    np.testing.assert_array_equal(ext[on], np.broadcast_to(np.r_[FORCE, TORQUE], (40, 6)))
    np.testing.assert_array_equal(ext[~on], 0.0)


def test_the_controller_does_not_know_the_contact(contact_run):
    """Without the contact the run is the same until it starts, and differs while it acts."""
    free = simulate(scenario_from_dict(_exact(0.6, []), source="<free>"))
    t = contact_run.recording.t
    before, during = t < 0.2, (t > 0.25) & (t < 0.4)
    np.testing.assert_array_equal(contact_run.true_wrench[before], free.true_wrench[before])
    net_diff = np.abs(contact_run.true_wrench[during] - free.true_wrench[during]).max()
    assert net_diff > 1.0  # a 10 N push is taken up by the arms' impedance, not cancelled
    assert "contact.fx" not in free.recording.extras
    np.testing.assert_array_equal(free.contact_wrench, 0.0)


def test_log_columns_and_truth_through_the_cli(tmp_path):
    out, truth = tmp_path / "c.csv", tmp_path / "c.truth.json"
    res = CliRunner().invoke(main, [
        "simulate", "--preset", "thesis-sim", "--duration", "0.3", "-q", "-o", str(out),
        "--truth", str(truth), "--contact", "t=0.1:0.2,f=0,0,-10",
        "--contact", "t=0.15:0.25,f=1,2,3,tau=0.1,0.2,0.3",
    ])
    assert res.exit_code == 0, res.output
    rec = read_csv(out)
    assert set(CONTACT_COLUMNS) <= set(rec.extras)
    ext = np.column_stack([rec.extras[c] for c in CONTACT_COLUMNS])
    want = contact_wrench((Contact(0.1, 0.2, np.array([0, 0, -10.0]), np.zeros(3)),
                           Contact(0.15, 0.25, np.array([1.0, 2, 3]), np.array([0.1, 0.2, 0.3]))),
                          rec.t)
    np.testing.assert_allclose(ext, want, atol=1e-12)
    both = (rec.t >= 0.15) & (rec.t < 0.2)
    np.testing.assert_allclose(ext[both][0], [1, 2, -7, 0.1, 0.2, 0.3])
    data = json.loads(truth.read_text())
    assert data["contacts"] == [
        {"t": [0.1, 0.2], "force": [0.0, 0.0, -10.0], "torque": [0.0, 0.0, 0.0]},
        {"t": [0.15, 0.25], "force": [1.0, 2.0, 3.0], "torque": [0.1, 0.2, 0.3]},
    ]
    assert len(data["scenario"]["contacts"]) == 2


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ("t=5:8,f=0,0,-10", {"t": [5.0, 8.0], "force": [0.0, 0.0, -10.0],
                             "torque": [0.0, 0.0, 0.0]}),
        ("t=0:1.5,tau=1,2,3", {"t": [0.0, 1.5], "force": [0.0, 0.0, 0.0],
                               "torque": [1.0, 2.0, 3.0]}),
        ("f=1, 2, 3, t=2:3, tau=0,0,1", {"t": [2.0, 3.0], "force": [1.0, 2.0, 3.0],
                                         "torque": [0.0, 0.0, 1.0]}),
    ],
)
def test_contact_option_parses(text, want):
    assert ContactType().convert(text, None, None) == want


finite = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, 1e4), st.floats(1e-3, 1e4), st.lists(finite, min_size=3, max_size=3),
       st.lists(finite, min_size=3, max_size=3), st.sampled_from(["f", "tau", "both"]),
       st.booleans())
def test_contact_option_round_trips(t0, span, force, torque, which, reverse):
    t1 = t0 + span
    parts = [f"t={t0!r}:{t1!r}"]
    if which in ("f", "both"):
        parts.append("f=" + ",".join(repr(x) for x in force))
    if which in ("tau", "both"):
        parts.append("tau=" + ",".join(repr(x) for x in torque))
    if reverse:
        parts.reverse()
    got = ContactType().convert(",".join(parts), None, None)
    assert got["t"] == [t0, t1]
    assert got["force"] == (force if which != "tau" else [0.0, 0.0, 0.0])
    assert got["torque"] == (torque if which != "f" else [0.0, 0.0, 0.0])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("t=5:8", "give t=T0:T1 and f="),
        ("f=0,0,-10", "give t=T0:T1 and f="),
        ("t=8:5,f=0,0,1", "0 <= T0 < T1"),
        ("t=-1:5,f=0,0,1", "0 <= T0 < T1"),
        ("t=1:2,f=0,0", "expected 3 finite numbers"),
        ("t=1:2,f=0,0,nan", "expected 3 finite numbers"),
        ("t=1:2,g=0,0,1", "is not t=T0:T1"),
        ("t=1:2,f=0,0,1,f=1,1,1", "is not t=T0:T1"),
    ],
)
def test_bad_contact_option_exits_2_with_one_line(text, message, tmp_path):
    res = CliRunner().invoke(main, ["simulate", "--preset", "thesis-sim", "-o",
                                    str(tmp_path / "x.csv"), "--contact", text])
    assert res.exit_code == 2
    assert message in res.output
    assert "Traceback" not in res.output
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"t": [3.0, 1.0], "force": [0, 0, 1]}, "key contacts[0].t: expected [t0, t1]"),
        ({"t": [1.0, 2.0]}, "key contacts[0].force: expected a force or a torque"),
        ({"t": [1.0, 2.0], "force": [0, 1]}, "key contacts[0].force: expected a list of 3"),
    ],
)
def test_bad_contact_table_names_the_key(table, message):
    raw = _exact(0.1, [table])
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
        scenario_from_dict(raw, source="s.toml")


def test_the_net_model_with_the_true_parameters_leaves_exactly_the_contact(contact_run):
    """Issue 11's use: net sensor wrench − φ θ (the estimator's own model) = −contact."""
    rec = contact_run.recording
    kin = reference_kinematics(rec)
    phi = regressor(kin.acceleration, kin.angular_velocity, kin.angular_acceleration,
                    kin.gravity)
    truth = contact_run.truth
    xs = wrench_transform(truth.rotations, truth.positions)
    net = np.einsum("nij,tnj->ti", xs, contact_run.true_wrench)  # in {1}, at its origin
    residual = net - phi @ truth.theta
    inv = rec.reference_stream.rotation.inv()
    ext = contact_run.contact_wrench
    ext_1 = np.hstack([inv.apply(ext[:, :3]), inv.apply(ext[:, 3:])])  # {1} axes
    np.testing.assert_allclose(residual, -ext_1, atol=1e-6 * np.abs(net).max())
