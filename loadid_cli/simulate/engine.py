"""The simulation loop: plant, sensors, controller and logging, and the truth of a run."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..frames import wrench_transform
from ..types import OFFSET_AXES, PARAMETER_NAMES, Recording, SensorStream, offset_names
from .control import AdaptiveController, Gains, desired_motion
from .dynamics import BodyState, ConstrainedDynamics, MultiBody, cross
from .scenario import Scenario

__all__ = ["SimulationResult", "simulate", "true_theta", "truth"]

_WRENCH = ("fx", "fy", "fz", "tx", "ty", "tz")


@dataclass(frozen=True)
class SimulationResult:
    """One simulated run.

    Attributes
    ----------
    recording : Recording
        The log at the output rate: measured wrenches (offset and noise included), poses,
        twists and (optionally) accelerations of every sensor, and the extras.
    true_wrench : ndarray, shape (T, N, 6)
        The noise-free, offset-free wrenches on the load, each in its sensor frame, at the
        samples of ``recording``.
    truth : dict
        The true parameters, keyed like ``loadid estimate --json`` (see :func:`truth`).
    tracking_rms : ndarray, shape (3,)
        RMS of ``ω − ω^d`` per world axis over the whole run at the control rate (rad/s).
    max_position_drift, max_angle_drift : float
        Largest component of a grasp constraint violation over the run (m, rad).
    internal_rms : float
        RMS over the run of the internal part ``(I − G₁⁺G₁) h`` of the true arm wrenches.
    final_estimate : dict
        The controller's last estimate, parameter name to value (empty when it is off).
    """

    recording: Recording
    true_wrench: np.ndarray
    truth: dict
    tracking_rms: np.ndarray
    max_position_drift: float
    max_angle_drift: float
    internal_rms: float
    final_estimate: dict

    @property
    def tracking_rms_norm(self) -> float:
        """RMS of ``‖ω − ω^d‖`` (rad/s)."""
        return float(np.sqrt(np.sum(self.tracking_rms**2)))


def true_theta(scenario: Scenario) -> np.ndarray:
    """θ = (m, m c, I about the origin of {1}) of the scenario's load, in {1} axes.

    Notes
    -----
    Parallel-axis theorem: ``I_O = I_c + m (cᵀc I₃ − c cᵀ)``.
    """
    m = scenario.load.mass
    c = scenario.load.com
    i_o = scenario.load.inertia_com + m * (c @ c * np.eye(3) - np.outer(c, c))
    return np.array([m, *(m * c), i_o[0, 0], i_o[0, 1], i_o[0, 2], i_o[1, 1], i_o[1, 2],
                     i_o[2, 2]])


def truth(scenario: Scenario) -> dict:
    """The true parameters of ``scenario``, with the keys of ``loadid estimate --json``.

    ``offsets`` holds, for every sensor, the constant wrench added to its logged wrench, in
    its own frame and in the logged convention (the wrench that the sensor applies to the
    load): logged = true + offset + noise. ``lumped`` is their sum moved into {1}
    (``Σ X_1i h̄_i``), the one offset that ``--model net`` can identify.
    """
    m = scenario.load.mass
    c = scenario.load.com
    theta_v = true_theta(scenario)
    i_o = scenario.load.inertia_com + m * (c @ c * np.eye(3) - np.outer(c, c))
    offsets = {a.name: a.offset.tolist() for a in scenario.arms}
    xs = wrench_transform(np.array([a.rotation for a in scenario.arms]),
                          np.array([a.position for a in scenario.arms]))
    lumped = np.einsum("nij,nj->i", xs, np.array([a.offset for a in scenario.arms]))
    offsets["lumped"] = lumped.tolist()
    theta = {name: float(v) for name, v in zip(PARAMETER_NAMES, theta_v, strict=True)}
    for a in scenario.arms:
        theta.update({n: float(v) for n, v in zip(offset_names(a.name), a.offset, strict=True)})
    theta.update({f"lumped/{ax}": float(v) for ax, v in zip(OFFSET_AXES, lumped, strict=True)})
    return {
        "reference": scenario.reference,
        "mass": float(m),
        "com": c.tolist(),
        "inertia_com": scenario.load.inertia_com.tolist(),
        "inertia_origin": i_o.tolist(),
        "offsets": offsets,
        "theta": theta,
        "offset_convention": "added to the logged wrench (the wrench applied by the sensor to "
                             "the load), sensor frame",
        "sensors": {a.name: {"position": a.position.tolist(), "rotation": a.rotation.tolist(),
                             "noise_std": a.noise_std.tolist()} for a in scenario.arms},
        "scenario": scenario.spec,
    }


def _initial_state(scenario: Scenario, dmot, body: MultiBody) -> BodyState:
    """All bodies at their grasp poses, moving with the desired twist at t = 0."""
    n = len(scenario.arms)
    r1 = scenario.initial_rotation
    p1 = scenario.initial_position
    p0 = p1 + r1 @ scenario.load.com
    p = np.empty((n + 1, 3))
    rot = np.empty((n + 1, 3, 3))
    p[0], rot[0] = p0, r1
    for i in range(n):
        p[i + 1] = p0 + r1 @ body.grasp_positions[i]
        rot[i + 1] = r1 @ body.grasp_rotations[i]
    w = np.tile(dmot.angular_velocity[0], (n + 1, 1))
    v = dmot.velocity[0] + cross(dmot.angular_velocity[0], p - dmot.position[0])
    return BodyState(p=p, R=rot, v=v, w=w)


def simulate(scenario: Scenario) -> SimulationResult:
    """Run ``scenario`` and return the log, the noise-free wrenches and the truth.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    SimulationResult

    Notes
    -----
    At every control step ``t_k = k Δt`` the controller computes the control wrenches from the
    measured state and its current estimate; the constrained dynamics are evaluated at
    ``(x_k, u_k)``, which gives the accelerations and the interaction wrenches of the sample
    ``k`` (what the sensors read at ``t_k``); the estimator is updated with that sample; the
    state is advanced to ``t_{k+1}`` by one RK4 step with ``u_k`` held. The global error of
    RK4 is of order Δt⁴. Sensor noise is drawn from ``numpy.random.default_rng(seed)``, so a
    run is reproducible bit for bit on one machine.
    """
    arms = scenario.arms
    n = len(arms)
    ctl = scenario.control
    dt = 1.0 / ctl.rate
    steps = int(round(scenario.duration * ctl.rate))
    t = np.arange(steps + 1) * dt
    c = scenario.load.com
    grasp_pos = np.array([a.position for a in arms])
    grasp_rot = np.array([a.rotation for a in arms])
    body = MultiBody(
        mass=scenario.load.mass,
        inertia=scenario.load.inertia_com,  # load axes = {1} axes at the grasp
        grasp_positions=grasp_pos - c,
        grasp_rotations=grasp_rot,
        ee_mass=np.array([a.inertia[:3] for a in arms]),
        ee_inertia=np.array([a.inertia[3:] for a in arms]),
        gravity=scenario.gravity,
        baumgarte=ctl.baumgarte,
    )
    dyn = ConstrainedDynamics(body)
    r1 = scenario.initial_rotation
    dmot = desired_motion(scenario.motion, t, scenario.initial_position
                          + r1 @ scenario.motion.point, r1)
    theta = true_theta(scenario)
    gains = Gains(
        inertia=np.array([a.inertia for a in arms]),
        damping=np.array([a.damping for a in arms]),
        stiffness=np.array([a.stiffness for a in arms]),
    )
    controller = AdaptiveController(
        scenario.arm_names, grasp_pos, grasp_rot, scenario.motion.point, gains,
        scenario.gravity, (1.0 - ctl.nominal_error) * theta, estimator=ctl.estimator,
        model=ctl.model, forgetting=ctl.forgetting, p0=ctl.p0,
    )
    rng = np.random.default_rng(scenario.seed)
    noise = rng.standard_normal((steps + 1, n, 6)) * np.array([a.noise_std for a in arms])
    offsets = np.array([a.offset for a in arms])

    state = _initial_state(scenario, dmot, body)
    every = ctl.estimator_every
    # logs at the control rate
    pos = np.empty((steps + 1, n + 1, 3))
    rots = np.empty((steps + 1, n + 1, 3, 3))
    vel = np.empty((steps + 1, n + 1, 3))
    omg = np.empty((steps + 1, n + 1, 3))
    acc = np.empty((steps + 1, n + 1, 3))
    dom = np.empty((steps + 1, n + 1, 3))
    true_w = np.empty((steps + 1, n, 6))
    theta_used = np.empty((steps + 1, 10))
    drift_p = np.empty(steps + 1)
    drift_r = np.empty(steps + 1)
    for k in range(steps + 1):
        rs = state.R[1:]
        u, _ = controller.command(dmot, k, rs, state.p[1:], state.v[1:], state.w[1:])
        theta_used[k] = controller.theta
        ev = dyn.evaluate(state, u)
        # wrench on the load, from world axes at the arm origin to the sensor frame
        hs = (ev.load_wrench.reshape(n, 2, 3) @ rs).reshape(n, 6)
        true_w[k] = hs
        pos[k], rots[k], vel[k], omg[k] = state.p, state.R, state.v, state.w
        acc[k], dom[k] = ev.linear_acceleration, ev.angular_acceleration
        drift_p[k] = np.abs(ev.position_drift).max()
        drift_r[k] = np.abs(ev.angle_drift).max()
        if k % every == every - 1 or k == steps:
            j = slice(k - k % every, k + 1)
            controller.observe(true_w[j] + offsets + noise[j], rots[j, 1], acc[j, 1],
                               omg[j, 1], dom[j, 1])
        if k < steps:
            state = dyn.rk4_step(state, u, dt, first=ev)
    return _assemble(scenario, controller, dmot, t, pos, rots, vel, omg, acc, dom, true_w,
                     offsets, noise, theta_used, drift_p, drift_r)


def _assemble(scenario, controller, dmot, t, pos, rots, vel, omg, acc, dom, true_w, offsets,
              noise, theta_used, drift_p, drift_r) -> SimulationResult:
    arms = scenario.arms
    n = len(arms)
    stride = int(round(scenario.control.rate / scenario.output.rate))
    idx = np.arange(0, t.size, stride)
    meas = true_w + offsets + noise
    sensors = []
    for i, a in enumerate(arms):
        b = i + 1
        sensors.append(SensorStream(
            name=a.name,
            force=meas[idx, i, :3].copy(),
            torque=meas[idx, i, 3:].copy(),
            position=pos[idx, b].copy(),
            rotation=Rotation.from_matrix(rots[idx, b]),
            linear_velocity=vel[idx, b].copy(),
            angular_velocity=omg[idx, b].copy(),
            linear_acceleration=acc[idx, b].copy() if scenario.output.accelerations else None,
            angular_acceleration=dom[idx, b].copy() if scenario.output.accelerations else None,
        ))
    # the actual object twist: ω of the load and the velocity of the control point
    p_point = pos[:, 1] + rots[:, 1] @ scenario.motion.point
    v_point = vel[:, 0] + np.cross(omg[:, 0], p_point - pos[:, 0])
    err = omg[:, 0] - dmot.angular_velocity
    tracking = np.sqrt(np.mean(err**2, axis=0))
    # internal wrench (2.35) of the true wrenches: the part in the null space of G₁
    g = controller.grasp
    proj = np.eye(6 * n) - controller.grasp_pinv @ g
    internal = true_w.reshape(-1, 6 * n) @ proj.T
    extras: dict[str, np.ndarray] = {}
    if scenario.output.extras:
        for j, ax in enumerate("xyz"):
            extras[f"obj.w{ax}_d"] = dmot.angular_velocity[idx, j]
            extras[f"obj.w{ax}_a"] = omg[idx, 0, j]
        for j, ax in enumerate("xyz"):
            extras[f"obj.v{ax}_d"] = dmot.velocity[idx, j]
            extras[f"obj.v{ax}_a"] = v_point[idx, j]
        for j, name in enumerate(PARAMETER_NAMES):
            extras[f"est.{name}"] = theta_used[idx, j]
        for i, a in enumerate(arms):
            for j, ax in enumerate(_WRENCH):
                extras[f"internal.{a.name}_{ax}"] = internal[idx, 6 * i + j]
    rec = Recording(
        t=t[idx].copy(),
        sensors=tuple(sensors),
        reference=scenario.reference,
        gravity=np.asarray(scenario.gravity, dtype=float).copy(),
        source=f"simulate:{scenario.name}",
        extras=extras,
        streams=tuple({"name": a.name, "type": "simulated", "count": int(idx.size),
                       "rate": scenario.output.rate} for a in arms),
    )
    final = {}
    if controller.rls is not None:
        final = dict(zip(controller.parameter_names, controller.rls.theta.tolist(), strict=True))
    return SimulationResult(
        recording=rec,
        true_wrench=true_w[idx].copy(),
        truth=truth(scenario),
        tracking_rms=tracking,
        max_position_drift=float(drift_p.max()),
        max_angle_drift=float(drift_r.max()),
        internal_rms=float(np.sqrt(np.mean(internal**2))),
        final_estimate=final,
    )
