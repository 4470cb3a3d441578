"""Sequences, tolerances and convergence times."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from loadid_cli.errors import EstimationError
from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.recursive import Trajectory
from loadid_cli.estimators.sequences import (
    Sequence,
    Tolerances,
    convergence_times,
    parse_sequence,
    reference_from_truth,
    restrict_to_sequence,
)
from tests.helpers.payload_change import thesis_sim

NAMES = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_xz", "I_yy", "I_yz", "I_zz",
         "arm1/f_x")


def test_parse_sequence():
    assert parse_sequence("static=0:50") == Sequence("static", 0.0, 50.0)
    assert parse_sequence("dynamic=50:") == Sequence("dynamic", 50.0, math.inf)
    assert parse_sequence(" all = : ") == Sequence("all", -math.inf, math.inf)
    for bad in ["static", "=0:5", "s=5", "s=a:b", "s=5:1"]:
        with pytest.raises(ValueError):
            parse_sequence(bad)


@given(st.floats(-1e6, 1e6), st.floats(1e-3, 1e6), st.text("abcxyz_", min_size=1, max_size=8))
def test_parse_sequence_round_trip(start, length, name):
    seq = parse_sequence(f"{name}={start!r}:{start + length!r}")
    assert seq.name == name and seq.start == start and seq.end == start + length


def test_tolerances_parse():
    assert Tolerances.parse("mass=0.02,com=0.001") == Tolerances(mass=0.02, com=0.001)
    assert Tolerances.parse(None) == Tolerances()
    for bad in ["mass", "speed=1", "mass=x", "com=-1"]:
        with pytest.raises(ValueError):
            Tolerances.parse(bad)


def _traj(t, rows):
    rows = np.asarray(rows, dtype=float)
    return Trajectory(NAMES, np.asarray(t, float), rows, np.zeros_like(rows),
                      np.zeros(len(t), dtype=int))


def test_convergence_time_is_the_last_exit_from_the_band():
    t = np.arange(6) * 0.5
    base = np.array([2.0, 0.2, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.1])
    rows = np.tile(base, (6, 1))
    rows[:, 0] = [1.0, 2.1, 1.9, 2.01, 2.0, 2.0]  # mass enters the 1 % band at row 3
    rows[:, 1] = rows[:, 0] * 0.1  # c_x = 0.1 throughout
    rows[:, 1][1] = 2.1 * 0.2  # c_x off at row 1 only
    rows[:, 10] = [0.1, 0.1, 0.1, 0.1, 0.1, 0.3]  # the offset leaves the band at the end
    ref = {"m": 2.0, "c_x": 0.1, "c_y": 0.0, "c_z": 0.0, "I_xx": 1.0, "I_xy": 0.0,
           "I_xz": 0.0, "I_yy": 1.0, "I_yz": 0.0, "I_zz": 1.0, "arm1/f_x": 0.1}
    conv = convergence_times(_traj(t, rows), ref, Tolerances(), t_start=0.0)
    assert conv["m"]["time"] == pytest.approx(1.5)
    assert conv["c_x"]["time"] == pytest.approx(1.0)
    assert conv["c_y"]["time"] == pytest.approx(0.0)
    assert conv["arm1/f_x"]["time"] is None
    assert conv["m"]["relative"] and not conv["c_x"]["relative"]
    ref_nan = dict(ref, I_xx=float("nan"))
    assert convergence_times(_traj(t, rows), ref_nan)["I_xx"]["time"] is None


def test_reference_from_truth_moves_the_inertia_to_the_origin():
    _, truth, _ = thesis_sim(0.01)
    names = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_xz", "I_yy", "I_yz", "I_zz",
             "arm1/f_x", "arm1/f_y", "arm1/f_z", "arm1/t_x", "arm1/t_y", "arm1/t_z")
    no_origin = {k: v for k, v in truth.items() if k != "inertia_origin"}
    ref = reference_from_truth(no_origin, names)
    th = truth["theta10"]
    for k, name in enumerate(names[4:10]):
        assert ref[name] == pytest.approx(th[4 + k])
    assert ref["c_x"] == pytest.approx(-0.5) and ref["arm1/t_z"] == pytest.approx(0.1)
    by_theta = reference_from_truth({"theta": dict(zip(names[:10], th, strict=True))}, names)
    assert by_theta["c_x"] == pytest.approx(-0.5)
    with pytest.raises(EstimationError, match="expected the keys"):
        reference_from_truth({"foo": 1}, names)


def test_empty_sequence_is_an_estimation_error():
    rec, _, _ = thesis_sim(1.0)
    prob = make_problem(rec, model="stacked")
    with pytest.raises(EstimationError, match="sequence late=5:6"):
        restrict_to_sequence(prob, Sequence("late", 5.0, 6.0))
    assert restrict_to_sequence(prob, Sequence("a", 0.0, 0.5)).n_samples == 500


def test_unobservable_quantities_have_no_convergence_time():
    t = np.arange(3) * 0.5
    rows = np.tile([2.0, 0.2, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.1], (3, 1))
    ref = {"m": 2.0, "c_x": 0.1, "c_y": 0.0, "c_z": 0.0, "I_xx": 1.0, "arm1/f_x": 0.1}
    conv = convergence_times(_traj(t, rows), ref, unobservable=("mc_y", "I_xx"))
    assert conv["c_y"]["time"] is None and conv["c_y"]["unobservable"]
    assert conv["I_xx"]["time"] is None
    assert conv["c_x"]["time"] == 0.0 and not conv["c_x"]["unobservable"]
    conv = convergence_times(_traj(t, rows), ref, unobservable=("m",))
    assert all(conv[k]["time"] is None for k in ("m", "c_x", "c_y", "c_z"))
