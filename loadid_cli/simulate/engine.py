"""The simulation loop: plant, sensors, controller and logging, and the truth of a run."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..frames import wrench_transform
from ..models import INERTIA_INDEX, inertia_about_origin
from ..types import OFFSET_AXES, PARAMETER_NAMES, Recording, SensorStream, offset_names
from .control import (
    Adaptation,
    AdaptiveController,
    DesiredMotion,
    Gains,
    desired_from_trajectory,
    desired_motion,
)
from .dynamics import BodyState, ConstrainedDynamics, MultiBody, cross
from .scenario import Contact, Scenario, with_seed

__all__ = ["SimulationResult", "SimulationTruth", "simulate", "simulate_seeds", "true_theta",
           "truth", "contact_wrench", "CONTACT_COLUMNS"]

_WRENCH = ("fx", "fy", "fz", "tx", "ty", "tz")
#: Extra log columns of the external (contact) wrench on the load: world axes, at the origin of
#: the load frame {1}; present when the scenario has contacts.
CONTACT_COLUMNS: tuple[str, ...] = tuple(f"contact.{ax}" for ax in _WRENCH)
_OFFSET_CONVENTION = ("added to the logged wrench (the wrench applied by the sensor to the "
                      "load), sensor frame")


@dataclass(frozen=True)
class SimulationTruth:
    """The true parameters of a closed-loop run, in the terms of ``loadid estimate``.

    Attributes
    ----------
    reference : str
        The reference sensor {1}.
    mass : float
    com : ndarray, shape (3,)
        Centre of mass in {1} (m).
    inertia_com, inertia_origin : ndarray, shape (3, 3)
        About the centre of mass and about the origin of {1}, axes of {1} (kg·m²).
    sensors : tuple of str
        Sensor names, the reference first.
    offsets : ndarray, shape (N, 6)
        The constant wrench added to each sensor's logged wrench, in its own frame and in the
        logged convention (the wrench that the sensor applies to the load):
        logged = true + offset + noise.
    lumped_offset : ndarray, shape (6,)
        ``Σ X_1i h̄_i``: the offsets moved into {1}, the one offset that ``--model net`` can
        identify.
    positions, rotations : ndarray, shape (N, 3) and (N, 3, 3)
        The grasp: origin of each sensor in {1} and ``R_1i``.
    noise_std : ndarray, shape (N, 6)
        Deviation of each sensor's white wrench noise.
    contacts : tuple of Contact
        The external wrenches on the load.
    scenario : dict
        The scenario as a TOML-like dictionary, after overrides.
    """

    reference: str
    mass: float
    com: np.ndarray
    inertia_com: np.ndarray
    inertia_origin: np.ndarray
    sensors: tuple[str, ...]
    offsets: np.ndarray
    lumped_offset: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    noise_std: np.ndarray
    contacts: tuple[Contact, ...]
    scenario: dict

    @property
    def theta(self) -> np.ndarray:
        """θ = (m, m c, I about the origin of {1}), shape (10,) (:data:`PARAMETER_NAMES`)."""
        i_o = self.inertia_origin
        return np.array([self.mass, *(self.mass * self.com),
                         *(i_o[i, j] for i, j in INERTIA_INDEX)])

    def parameters(self) -> dict[str, float]:
        """Every true model parameter by name: θ, ``<sensor>/f_x`` …, ``lumped/f_x`` …."""
        table = {name: float(v) for name, v in zip(PARAMETER_NAMES, self.theta, strict=True)}
        for name, off in zip(self.sensors, self.offsets, strict=True):
            table.update({n: float(v) for n, v in zip(offset_names(name), off, strict=True)})
        table.update({f"lumped/{ax}": float(v)
                      for ax, v in zip(OFFSET_AXES, self.lumped_offset, strict=True)})
        return table

    def to_dict(self) -> dict:
        """The truth file's content: the keys of ``loadid estimate --json`` and the scenario.

        Keys ``reference, mass, com, inertia_com, inertia_origin, offsets`` (per sensor and
        ``lumped``), ``theta`` (:meth:`parameters`), ``offset_convention``, ``sensors``
        (position, rotation, noise_std), ``contacts`` (``t: [t0, t1]``, ``force``,
        ``torque``) and ``scenario``.
        """
        offsets = {name: off.tolist() for name, off in zip(self.sensors, self.offsets,
                                                           strict=True)}
        offsets["lumped"] = self.lumped_offset.tolist()
        return {
            "reference": self.reference,
            "mass": float(self.mass),
            "com": self.com.tolist(),
            "inertia_com": self.inertia_com.tolist(),
            "inertia_origin": self.inertia_origin.tolist(),
            "offsets": offsets,
            "theta": self.parameters(),
            "offset_convention": _OFFSET_CONVENTION,
            "sensors": {name: {"position": p.tolist(), "rotation": r.tolist(),
                               "noise_std": s.tolist()}
                        for name, p, r, s in zip(self.sensors, self.positions, self.rotations,
                                                 self.noise_std, strict=True)},
            "contacts": [{"t": [c.start, c.end], "force": c.force.tolist(),
                          "torque": c.torque.tolist()} for c in self.contacts],
            "scenario": self.scenario,
        }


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
    truth : SimulationTruth
        The true parameters (:meth:`SimulationTruth.to_dict` gives the truth file).
    tracking_rms : ndarray, shape (3,)
        RMS of ``ω − ω^d`` per world axis over the whole run at the control rate (rad/s).
    max_position_drift, max_angle_drift : float
        Largest component of a grasp constraint violation over the run (m, rad).
    internal_rms : float
        RMS over the run of the internal part ``(I − G₁⁺G₁) h`` of the true arm wrenches.
    final_estimate : dict
        The controller's last estimate, parameter name to value (empty when it is off).
    contact_wrench : ndarray, shape (T, 6)
        The external wrench on the load at the samples of ``recording`` (world axes, at the
        origin of {1}; zero without contacts).
    """

    recording: Recording
    true_wrench: np.ndarray
    truth: SimulationTruth
    tracking_rms: np.ndarray
    max_position_drift: float
    max_angle_drift: float
    internal_rms: float
    final_estimate: dict
    contact_wrench: np.ndarray

    @property
    def tracking_rms_norm(self) -> float:
        """RMS of ``‖ω − ω^d‖`` (rad/s)."""
        return float(np.sqrt(np.sum(self.tracking_rms**2)))


def true_theta(scenario: Scenario) -> np.ndarray:
    """θ = (m, m c, I about the origin of {1}) of the scenario's load, in {1} axes.

    Notes
    -----
    Parallel-axis theorem (:func:`loadid_cli.models.inertia_about_origin`):
    ``I_O = I_c + m (cᵀc I₃ − c cᵀ)``.
    """
    return truth(scenario).theta


def truth(scenario: Scenario) -> SimulationTruth:
    """The true parameters of ``scenario`` (:class:`SimulationTruth`)."""
    arms = scenario.arms
    offsets = np.array([a.offset for a in arms])
    xs = wrench_transform(np.array([a.rotation for a in arms]),
                          np.array([a.position for a in arms]))
    return SimulationTruth(
        reference=scenario.reference,
        mass=float(scenario.load.mass),
        com=scenario.load.com.copy(),
        inertia_com=scenario.load.inertia_com.copy(),
        inertia_origin=inertia_about_origin(scenario.load.mass, scenario.load.com,
                                            scenario.load.inertia_com),
        sensors=scenario.arm_names,
        offsets=offsets,
        lumped_offset=np.einsum("nij,nj->i", xs, offsets),
        positions=np.array([a.position for a in arms]),
        rotations=np.array([a.rotation for a in arms]),
        noise_std=np.array([a.noise_std for a in arms]),
        contacts=scenario.contacts,
        scenario=scenario.spec,
    )


def _initial_state(scenario: Scenario, dmot: DesiredMotion, body: MultiBody) -> BodyState:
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


def contact_wrench(contacts: tuple[Contact, ...], t: np.ndarray) -> np.ndarray:
    """The sum of the contacts acting at each time, shape (T, 6): ``(f, τ)``, world axes, at
    the origin of the load frame {1}."""
    out = np.zeros((np.size(t), 6))
    for c in contacts:
        on = c.active(t)
        out[on, :3] += c.force
        out[on, 3:] += c.torque
    return out


@dataclass(frozen=True)
class _RunLog:
    """What the loop records at every control step (body 0 the load, then the arms).

    ``pos, vel, omg, acc, dom`` have shape (K, N+1, 3), ``rots`` (K, N+1, 3, 3), world axes;
    ``true_w`` (K, N, 6) the wrenches on the load in the sensor frames; ``measured`` the same
    with offsets and noise; ``theta_used`` (K, 10) the θ̂ of the inverse dynamics; ``drift_p``
    and ``drift_r`` (K,) the largest grasp constraint violations; ``contact`` (K, 6) the
    external wrench.
    """

    t: np.ndarray
    pos: np.ndarray
    rots: np.ndarray
    vel: np.ndarray
    omg: np.ndarray
    acc: np.ndarray
    dom: np.ndarray
    true_w: np.ndarray
    measured: np.ndarray
    theta_used: np.ndarray
    drift_p: np.ndarray
    drift_r: np.ndarray
    contact: np.ndarray

    @classmethod
    def empty(cls, t: np.ndarray, n: int) -> _RunLog:
        k = t.size
        vec = (k, n + 1, 3)
        return cls(t=t, pos=np.empty(vec), rots=np.empty((k, n + 1, 3, 3)), vel=np.empty(vec),
                   omg=np.empty(vec), acc=np.empty(vec), dom=np.empty(vec),
                   true_w=np.empty((k, n, 6)), measured=np.empty((k, n, 6)),
                   theta_used=np.empty((k, 10)), drift_p=np.empty(k), drift_r=np.empty(k),
                   contact=np.zeros((k, 6)))


def _plant(scenario: Scenario) -> MultiBody:
    arms = scenario.arms
    return MultiBody(
        mass=scenario.load.mass,
        inertia=scenario.load.inertia_com,  # load axes = {1} axes at the grasp
        grasp_positions=np.array([a.position for a in arms]) - scenario.load.com,
        grasp_rotations=np.array([a.rotation for a in arms]),
        ee_mass=np.array([a.inertia[:3] for a in arms]),
        ee_inertia=np.array([a.inertia[3:] for a in arms]),
        gravity=scenario.gravity,
        baumgarte=scenario.control.baumgarte,
    )


def _controller(scenario: Scenario) -> AdaptiveController:
    arms, ctl = scenario.arms, scenario.control
    gains = Gains(
        inertia=np.array([a.inertia for a in arms]),
        damping=np.array([a.damping for a in arms]),
        stiffness=np.array([a.stiffness for a in arms]),
    )
    adaptation = (Adaptation(model=ctl.model, forgetting=ctl.forgetting, p0=ctl.p0)
                  if ctl.estimator else None)
    return AdaptiveController(
        scenario.arm_names, np.array([a.position for a in arms]),
        np.array([a.rotation for a in arms]), scenario.motion.point, gains, scenario.gravity,
        (1.0 - ctl.nominal_error) * true_theta(scenario), adaptation,
    )


def _desired(scenario: Scenario, t: np.ndarray, fast: bool = False) -> DesiredMotion:
    motion = scenario.motion
    if motion.trajectory is not None:
        return desired_from_trajectory(motion.trajectory, t, motion.point)
    r1 = scenario.initial_rotation
    return desired_motion(motion, t, scenario.initial_position + r1 @ motion.point, r1,
                          fast=fast)


def simulate(scenario: Scenario, *, fast: bool | None = None) -> SimulationResult:
    """Run ``scenario`` and return the log, the noise-free wrenches and the truth.

    Parameters
    ----------
    scenario : Scenario
    fast : bool, optional
        Run the control loop (and chain the desired rotations) compiled with numba
        (:mod:`loadid_cli.simulate.fast`) instead of the numpy reference. The default is the
        compiled loop when numba is installed. Both give the same log to rounding (about
        1e-12 relative).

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

    A contact wrench (:class:`~loadid_cli.simulate.scenario.Contact`) acts on the load in the
    dynamics, held over each step like the control, and is not known to the controller.
    """
    fast = _fast_available() if fast is None else fast
    return _run_one(scenario, _setup(scenario, fast), fast)


def simulate_seeds(scenario: Scenario, seeds: Iterable[int], *,
                   fast: bool | None = None) -> Iterator[SimulationResult]:
    """Run ``scenario`` once per seed of the sensor noise, sharing the set-up.

    The desired motion, the plant's constant matrices and the compiled kernels are made once;
    each run is that of ``simulate(with_seed(scenario, seed))`` (the same log, bit for bit).

    Parameters
    ----------
    scenario : Scenario
    seeds : iterable of int
        Non-negative seeds, run in this order.
    fast : bool, optional
        As in :func:`simulate`.

    Yields
    ------
    SimulationResult
        One per seed, as each run ends (a long batch holds one run in memory at a time).
    """
    fast = _fast_available() if fast is None else fast
    setup = _setup(scenario, fast)
    for seed in seeds:
        yield _run_one(with_seed(scenario, seed), setup, fast)


@dataclass(frozen=True)
class _Setup:
    """What a run needs that does not depend on the seed: the time base, the plant, the
    desired motion."""

    t: np.ndarray
    dyn: ConstrainedDynamics
    dmot: DesiredMotion


def _setup(scenario: Scenario, fast: bool) -> _Setup:
    rate = scenario.control.rate
    steps = int(round(scenario.duration * rate))
    t = np.arange(steps + 1) * (1.0 / rate)
    return _Setup(t=t, dyn=ConstrainedDynamics(_plant(scenario)),
                  dmot=_desired(scenario, t, fast))


def _run_one(scenario: Scenario, setup: _Setup, fast: bool) -> SimulationResult:
    n = len(scenario.arms)
    t, dyn, dmot = setup.t, setup.dyn, setup.dmot
    controller = _controller(scenario)
    rng = np.random.default_rng(scenario.seed)
    noise = rng.standard_normal((t.size, n, 6)) * np.array([a.noise_std for a in scenario.arms])
    offsets = np.array([a.offset for a in scenario.arms])
    log = _RunLog.empty(t, n)
    if scenario.contacts:
        log.contact[:] = contact_wrench(scenario.contacts, t)
    if fast:
        from .fast import run_loop

        final = run_loop(scenario, dyn, controller, dmot, log, offsets, noise,
                         _initial_state(scenario, dmot, dyn.body))
    else:
        final = _run(scenario, dyn, controller, dmot, log, offsets, noise)
    return _assemble(scenario, controller, dmot, log, final)


def _fast_available() -> bool:
    from . import fast

    return fast.AVAILABLE


def _run(scenario: Scenario, dyn: ConstrainedDynamics, controller: AdaptiveController,
         dmot: DesiredMotion, log: _RunLog, offsets: np.ndarray,
         noise: np.ndarray) -> np.ndarray | None:
    """The control loop, the numpy reference; fills ``log``.

    ``offsets`` (N, 6) and ``noise`` (K, N, 6) are added to the true wrenches to give the
    measured ones. Returns the RLS's final estimate (None with the estimator off).
    """
    steps = log.t.size - 1
    dt = 1.0 / scenario.control.rate
    every = scenario.control.estimator_every
    external = log.contact if scenario.contacts else None
    state = _initial_state(scenario, dmot, dyn.body)
    for k in range(steps + 1):
        rs = state.R[1:]
        u, _ = controller.command(dmot, k, rs, state.p[1:], state.v[1:], state.w[1:])
        log.theta_used[k] = controller.theta
        ext = None if external is None else external[k]
        ev = dyn.evaluate(state, u, ext)
        # wrench on the load, from world axes at the arm origin to the sensor frame
        hs = (ev.load_wrench.reshape(-1, 2, 3) @ rs).reshape(-1, 6)
        log.true_w[k] = hs
        log.measured[k] = hs + offsets + noise[k]
        log.pos[k], log.rots[k], log.vel[k], log.omg[k] = state.p, state.R, state.v, state.w
        log.acc[k], log.dom[k] = ev.linear_acceleration, ev.angular_acceleration
        log.drift_p[k] = np.abs(ev.position_drift).max()
        log.drift_r[k] = np.abs(ev.angle_drift).max()
        if k % every == every - 1 or k == steps:
            j = slice(k - k % every, k + 1)
            controller.observe(log.measured[j], log.rots[j, 1], log.acc[j, 1], log.omg[j, 1],
                               log.dom[j, 1])
        if k < steps:
            state = dyn.rk4_step(state, u, dt, first=ev, external=ext)
    return None if controller.rls is None else controller.rls.theta


def _sensor_streams(scenario: Scenario, log: _RunLog, idx: np.ndarray) -> list[SensorStream]:
    accelerations = scenario.output.accelerations
    sensors = []
    for i, a in enumerate(scenario.arms):
        b = i + 1
        sensors.append(SensorStream(
            name=a.name,
            force=log.measured[idx, i, :3].copy(),
            torque=log.measured[idx, i, 3:].copy(),
            position=log.pos[idx, b].copy(),
            rotation=Rotation.from_matrix(log.rots[idx, b]),
            linear_velocity=log.vel[idx, b].copy(),
            angular_velocity=log.omg[idx, b].copy(),
            linear_acceleration=log.acc[idx, b].copy() if accelerations else None,
            angular_acceleration=log.dom[idx, b].copy() if accelerations else None,
        ))
    return sensors


def _extras(scenario: Scenario, dmot: DesiredMotion, log: _RunLog, internal: np.ndarray,
            idx: np.ndarray) -> dict[str, np.ndarray]:
    extras: dict[str, np.ndarray] = {}
    if scenario.output.extras:
        # the actual object twist: ω of the load and the velocity of the control point
        pos, omg = log.pos[idx], log.omg[idx]  # only the logged samples
        p_point = pos[:, 1] + log.rots[idx, 1] @ scenario.motion.point
        v_point = log.vel[idx, 0] + np.cross(omg[:, 0], p_point - pos[:, 0])
        for j, ax in enumerate("xyz"):
            extras[f"obj.w{ax}_d"] = dmot.angular_velocity[idx, j]
            extras[f"obj.w{ax}_a"] = omg[:, 0, j]
        for j, ax in enumerate("xyz"):
            extras[f"obj.v{ax}_d"] = dmot.velocity[idx, j]
            extras[f"obj.v{ax}_a"] = v_point[:, j]
        for j, name in enumerate(PARAMETER_NAMES):
            extras[f"est.{name}"] = log.theta_used[idx, j]
        for i, a in enumerate(scenario.arms):
            for j, ax in enumerate(_WRENCH):
                extras[f"internal.{a.name}_{ax}"] = internal[idx, 6 * i + j]
    if scenario.contacts:
        for j, name in enumerate(CONTACT_COLUMNS):
            extras[name] = log.contact[idx, j].copy()
    return extras


def _assemble(scenario: Scenario, controller: AdaptiveController, dmot: DesiredMotion,
              log: _RunLog, final_theta: np.ndarray | None) -> SimulationResult:
    """The log at the output rate and the run's figures of merit."""
    arms = scenario.arms
    stride = int(round(scenario.control.rate / scenario.output.rate))
    idx = np.arange(0, log.t.size, stride)
    err = log.omg[:, 0] - dmot.angular_velocity
    tracking = np.sqrt(np.mean(err**2, axis=0))
    # internal wrench (2.35) of the true wrenches: the part in the null space of G₁
    proj = np.eye(6 * len(arms)) - controller.grasp_pinv @ controller.grasp
    internal = log.true_w.reshape(-1, 6 * len(arms)) @ proj.T
    rec = Recording(
        t=log.t[idx].copy(),
        sensors=tuple(_sensor_streams(scenario, log, idx)),
        reference=scenario.reference,
        gravity=np.asarray(scenario.gravity, dtype=float).copy(),
        source=f"simulate:{scenario.name}",
        extras=_extras(scenario, dmot, log, internal, idx),
        streams=tuple({"name": a.name, "type": "simulated", "count": int(idx.size),
                       "rate": scenario.output.rate} for a in arms),
    )
    final = {}
    if final_theta is not None:
        final = dict(zip(controller.parameter_names, final_theta.tolist(), strict=True))
    return SimulationResult(
        recording=rec,
        true_wrench=log.true_w[idx].copy(),
        truth=truth(scenario),
        tracking_rms=tracking,
        max_position_drift=float(log.drift_p.max()),
        max_angle_drift=float(log.drift_r.max()),
        internal_rms=float(np.sqrt(np.mean(internal**2))),
        final_estimate=final,
        contact_wrench=log.contact[idx].copy(),
    )
