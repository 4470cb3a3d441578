"""The prescribed-motion generator against closed forms, finite differences and the regressor."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from loadid_cli.errors import ConfigError
from loadid_cli.frames import reference_kinematics
from loadid_cli.models import build_model
from loadid_cli.simulate.prescribed import (
    GraspPoint,
    PrescribedMotion,
    RigidLoad,
    Sinusoids,
    simulate_prescribed,
)

LOAD = RigidLoad(mass=2.5, com=[0.1, -0.05, 0.2],
                 inertia=np.array([[0.4, 0.02, -0.01], [0.02, 0.3, 0.03], [-0.01, 0.03, 0.35]]))
GRASP = (
    GraspPoint("left", [0.3, 0.1, 0.0], Rotation.from_euler("xyz", [10, -20, 30], degrees=True)),
    GraspPoint("right", [-0.3, 0.0, 0.1], Rotation.from_euler("zyx", [170, 5, -15], degrees=True)),
    GraspPoint("top", [0.0, 0.0, 0.4], Rotation.from_euler("y", 90, degrees=True)),
)
OMEGA = Sinusoids(amplitude=[0.8, 0.6, 1.0], frequency=[0.2, 0.35, 0.5], phase=[0.3, 1.0, 2.0],
                  bias=[0.05, 0.0, -0.1])
VEL = Sinusoids(amplitude=[0.2, 0.1, 0.15], frequency=[0.25, 0.4, 0.3], bias=[0.0, 0.05, 0.0])


def _sim(axes="world", linear_axes="world", **kw):
    motion = PrescribedMotion(angular=OMEGA, angular_axes=axes, linear=VEL,
                              linear_axes=linear_axes,
                              initial_rotation=Rotation.from_euler("xz", [20, -40], degrees=True),
                              initial_position=[0.5, 0.2, 1.0])
    args = {"duration": 4.0, "rate": 200.0}
    args.update(kw)
    return simulate_prescribed(LOAD, GRASP, motion, **args)


def test_single_axis_rotation_matches_closed_form():
    a, f = 0.9, 0.3
    omega = Sinusoids(amplitude=[0, 0, a], frequency=[0, 0, f])
    r0 = Rotation.from_rotvec([0.2, -0.1, 0.3])
    for axes in ("world", "body"):
        motion = PrescribedMotion(angular=omega, angular_axes=axes, initial_rotation=r0)
        rec = simulate_prescribed(LOAD, GRASP[:1], motion, duration=5.0, rate=50.0).recording
        t = rec.t
        angle = a * (1 - np.cos(2 * np.pi * f * t)) / (2 * np.pi * f)
        turn = Rotation.from_rotvec(angle[:, None] * [0, 0, 1])
        expected = (turn * r0 if axes == "world" else r0 * turn) * GRASP[0].rotation
        err = (expected.inv() * rec.sensors[0].rotation).magnitude()
        assert err.max() < 1e-9


@pytest.mark.parametrize("axes", ["world", "body"])
def test_angular_velocity_is_the_rate_of_the_orientation(axes):
    rec = _sim(axes=axes).recording
    s = rec.sensors[1]
    h = 1.0 / 200.0
    rot = s.rotation
    # central difference of the orientation: R(t+h) R(t-h)ᵀ = exp(2h S(ω_world))
    w_fd = (rot[2:] * rot[:-2].inv()).as_rotvec() / (2 * h)
    np.testing.assert_allclose(w_fd, s.angular_velocity[1:-1], atol=2e-4)
    if axes == "body":
        body = s.rotation.inv().apply(s.angular_velocity)
        grasp_body = GRASP[1].rotation.apply(body)  # back to object axes
        np.testing.assert_allclose(grasp_body, OMEGA.value(rec.t), atol=1e-9)
    else:
        np.testing.assert_allclose(s.angular_velocity, OMEGA.value(rec.t), atol=1e-12)


@pytest.mark.parametrize("axes,linear_axes", [("world", "world"), ("body", "body"),
                                              ("world", "body")])
def test_twists_and_accelerations_are_derivatives(axes, linear_axes):
    rec = _sim(axes=axes, linear_axes=linear_axes).recording
    t = rec.t
    for s in rec.sensors:
        for x, dx in ((s.position, s.linear_velocity), (s.linear_velocity, s.linear_acceleration),
                      (s.angular_velocity, s.angular_acceleration)):
            fd = np.gradient(x, t, axis=0, edge_order=2)
            np.testing.assert_allclose(fd[2:-2], dx[2:-2], atol=2e-4 * max(1.0, np.abs(dx).max()))


def test_grasp_is_rigid():
    rec = _sim(axes="body").recording
    ref = rec.sensors[0]
    for s, gp in zip(rec.sensors, GRASP, strict=True):
        rel = ref.rotation.inv() * s.rotation
        expected = GRASP[0].rotation.inv() * gp.rotation
        assert (expected.inv() * rel).magnitude().max() < 1e-9
        pos = ref.rotation.inv().apply(s.position - ref.position)
        expected_pos = GRASP[0].rotation.inv().apply(gp.position - GRASP[0].position)
        np.testing.assert_allclose(pos, np.tile(expected_pos, (len(rec.t), 1)), atol=1e-9)


def test_held_still_reads_minus_m_g():
    motion = PrescribedMotion(initial_rotation=Rotation.from_euler("y", 30, degrees=True))
    rec = simulate_prescribed(LOAD, GRASP, motion, duration=1.0, rate=10.0).recording
    total = sum(s.rotation.apply(s.force) for s in rec.sensors)
    np.testing.assert_allclose(total, -LOAD.mass * rec.gravity[None, :].repeat(len(rec.t), 0),
                               atol=1e-10)


def test_uniform_rotation_about_the_com_needs_centripetal_force():
    # constant ω about world z, com at radius r from the rotation axis through the frame origin
    r, w = 0.3, 2.0
    load = RigidLoad(mass=1.5, com=[r, 0, 0], inertia=0.1 * np.eye(3))
    motion = PrescribedMotion(angular=Sinusoids(bias=[0, 0, w]))
    rec = simulate_prescribed(load, [GraspPoint("a", [0, 0, 0])], motion, duration=2.0,
                              rate=50.0, gravity=np.zeros(3)).recording
    s = rec.sensors[0]
    f_world = s.rotation.apply(s.force)
    com_world = s.rotation.apply(np.tile([r, 0, 0], (len(rec.t), 1)))
    np.testing.assert_allclose(f_world, -load.mass * w**2 * com_world, atol=1e-9)
    # the sensor holds the com on its circle: moment about the origin balances nothing else
    np.testing.assert_allclose(s.torque, 0.0, atol=1e-9)


@pytest.mark.parametrize("kind", ["stacked", "net"])
@pytest.mark.parametrize("axes", ["world", "body"])
def test_wrenches_satisfy_the_regressor(kind, axes):
    # a second formulation: the regressor of models.py, in the reference sensor frame
    res = _sim(axes=axes, offsets=np.arange(18).reshape(3, 6) * 0.01)
    rec = res.recording
    model = build_model(rec, kind, offsets=True)
    phi, y = model.system(rec, reference_kinematics(rec))
    theta = res.truth.parameters(model.parameter_names)
    np.testing.assert_allclose(np.einsum("trp,p->tr", phi, theta), y, atol=1e-9)


def test_truth_matches_parallel_axis_theorem():
    tr = _sim().truth
    assert tr.mass == LOAD.mass
    c = tr.com
    io = tr.inertia_com + tr.mass * (c @ c * np.eye(3) - np.outer(c, c))
    np.testing.assert_allclose(io, tr.inertia_origin, atol=1e-12)
    np.testing.assert_allclose(tr.theta[1:4], tr.mass * c)
    np.testing.assert_allclose(np.linalg.eigvalsh(tr.inertia_com),
                               np.linalg.eigvalsh(LOAD.inertia), atol=1e-12)


def test_noise_and_offsets_are_as_asked():
    clean = _sim(duration=20.0, rate=100.0).recording
    noisy = _sim(duration=20.0, rate=100.0, noise_std=0.07, offsets=0.1, seed=5).recording
    for a, b in zip(clean.sensors, noisy.sensors, strict=True):
        e = b.wrench - a.wrench
        np.testing.assert_allclose(e.mean(axis=0), 0.1, atol=4 * 0.07 / np.sqrt(e.shape[0]))
        np.testing.assert_allclose(e.std(axis=0), 0.07, rtol=0.05)


def test_internal_wrench_leaves_the_net_wrench_alone():
    base = _sim().recording
    squeezed = _sim(internal_wrench=np.ones(18)).recording
    net_a = build_model(base, "net", offsets=False).measurements(base)
    net_b = build_model(squeezed, "net", offsets=False).measurements(squeezed)
    np.testing.assert_allclose(net_a, net_b, atol=1e-9)
    hint = build_model(squeezed, "stacked", offsets=False).internal_wrench(squeezed)
    assert np.abs(hint).max() > 0.1


@settings(max_examples=20, deadline=None)
@given(st.floats(0.05, 3.0), st.floats(0.05, 1.0), st.floats(-3.0, 3.0))
def test_sinusoids_rate_is_the_derivative(amp, freq, phase):
    s = Sinusoids(amplitude=[amp, 0.5 * amp, 0.0], frequency=[freq, 2 * freq, freq],
                  phase=[phase, 0.0, 1.0], bias=[1.0, 0.0, -1.0])
    t = np.linspace(0.0, 3.0, 601)
    h = 1e-6
    fd = (s.value(t + h) - s.value(t - h)) / (2 * h)
    np.testing.assert_allclose(fd, s.rate(t), atol=1e-6 * max(1.0, amp * freq * 10))


def test_bad_arguments_are_loadid_errors():
    with pytest.raises(ConfigError, match="angular_axes must be one of"):
        PrescribedMotion(angular_axes="sensor")
    with pytest.raises(ConfigError, match="mass must be positive"):
        RigidLoad(mass=0.0)
    with pytest.raises(ConfigError, match="names must be unique"):
        simulate_prescribed(LOAD, [GRASP[0], GRASP[0]], PrescribedMotion(), duration=1, rate=10)
    with pytest.raises(ConfigError, match="duration and rate must be positive"):
        simulate_prescribed(LOAD, GRASP, PrescribedMotion(), duration=0.0, rate=10)
