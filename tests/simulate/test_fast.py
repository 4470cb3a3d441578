"""The compiled loop (numba) gives the numpy reference's log, to 1e-9, in every configuration."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from loadid_cli.simulate import fast
from loadid_cli.simulate.engine import CONTACT_COLUMNS, simulate
from loadid_cli.simulate.scenario import scenario_from_dict

from .conftest import preset_dict

pytestmark = pytest.mark.skipif(not fast.AVAILABLE, reason="numba is not installed")

#: relative to the largest magnitude of each logged quantity
TOL = 1e-9


def _same_log(a, b):
    ra, rb = a.recording, b.recording
    np.testing.assert_array_equal(ra.t, rb.t)
    for sa, sb in zip(ra.sensors, rb.sensors, strict=True):
        for name in ("force", "torque", "position", "linear_velocity", "angular_velocity",
                     "linear_acceleration", "angular_acceleration"):
            x, y = getattr(sa, name), getattr(sb, name)
            np.testing.assert_allclose(x, y, rtol=0, atol=TOL * max(1.0, np.abs(y).max()),
                                       err_msg=f"{sa.name}.{name}")
        np.testing.assert_allclose(sa.rotation.as_matrix(), sb.rotation.as_matrix(), rtol=0,
                                   atol=TOL)
    assert ra.extras.keys() == rb.extras.keys()
    for key in rb.extras:
        y = rb.extras[key]
        np.testing.assert_allclose(ra.extras[key], y, rtol=0,
                                   atol=TOL * max(1.0, np.abs(y).max()), err_msg=key)
    np.testing.assert_allclose(a.true_wrench, b.true_wrench, rtol=0,
                               atol=TOL * np.abs(b.true_wrench).max())
    assert a.final_estimate.keys() == b.final_estimate.keys()
    for key, value in b.final_estimate.items():
        assert a.final_estimate[key] == pytest.approx(value, rel=TOL, abs=TOL)
    np.testing.assert_allclose(a.tracking_rms, b.tracking_rms, rtol=1e-7)
    assert a.max_position_drift == pytest.approx(b.max_position_drift, rel=1e-3, abs=1e-14)


def _raw(name="thesis-sim", duration=0.4, **sections):
    raw = copy.deepcopy(preset_dict(name))
    raw["duration"] = duration
    for section, values in sections.items():
        raw.setdefault(section, {}).update(values)
    return raw


CASES = {
    "net, estimator on": _raw(),
    "estimator off": _raw(control={"estimator": False}),
    "stacked, forgetting, every 5": _raw(control={"model": "stacked", "forgetting": 0.999,
                                                  "estimator_every": 5}),
    "experiment preset": _raw("thesis-experiment", duration=0.3, motion={"start": 0.1}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_fast_loop_equals_the_numpy_reference(case):
    sc = scenario_from_dict(CASES[case], source=f"<{case}>")
    _same_log(simulate(sc, fast=True), simulate(sc, fast=False))


def test_fast_loop_with_contacts_and_three_arms():
    raw = _raw(duration=0.3)
    raw["arms"] = raw["arms"] + [{"name": "arm3", "position": [-0.5, 0.6, 0.1],
                                  "rotation_rotvec_deg": [90.0, 0.0, 0.0]}]
    raw["contacts"] = [{"t": [0.1, 0.2], "force": [0.0, 0.0, -10.0], "torque": [0.2, 0, 0]}]
    sc = scenario_from_dict(raw, source="<three arms>")
    a, b = simulate(sc, fast=True), simulate(sc, fast=False)
    _same_log(a, b)
    assert set(CONTACT_COLUMNS) <= set(a.recording.extras)


def test_fast_is_the_default_when_numba_is_installed(monkeypatch):
    sc = scenario_from_dict(_raw(duration=0.05), source="<default>")
    called = []
    real = fast.run_loop

    def spy(*args, **kwargs):
        called.append(True)
        return real(*args, **kwargs)

    monkeypatch.setattr(fast, "run_loop", spy)
    simulate(sc)
    assert called == [True]
    monkeypatch.setattr(fast, "AVAILABLE", False)
    simulate(sc)
    assert called == [True]  # without numba the numpy reference runs


def test_compiled_desired_rotations_equal_the_numpy_ones():
    """The compiled RK4 chain of the desired rotations (Newton–Schulz projection) against
    ``desired_motion``'s numpy matrix products and SVD, over 20 000 steps of fast rotation."""
    from loadid_cli.simulate.control import desired_motion
    from loadid_cli.simulate.scenario import Sine

    raw = _raw(duration=1.0)
    motion = scenario_from_dict(raw, source="<rotations>").motion
    fast_axes = tuple(Sine(amplitude=a, period=T, phase=0.3) for a, T in ((1.5, 1.4), (2.0, 0.8),
                                                                          (0.8, 0.35)))
    motion = dataclasses.replace(motion, angular=fast_axes)
    t = np.arange(20_001) * 1e-3
    r0 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    want = desired_motion(motion, t, np.zeros(3), r0).rotation
    got = desired_motion(motion, t, np.zeros(3), r0, fast=True).rotation
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got @ np.swapaxes(got, 1, 2), np.broadcast_to(np.eye(3), got.shape),
                               rtol=0, atol=1e-14)
    assert np.all(np.linalg.det(got) > 0)
    assert np.abs(want[-1] - r0).max() > 0.1  # it did rotate
