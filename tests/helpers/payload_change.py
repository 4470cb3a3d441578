"""Generated logs of a load held by N arms, with an optional mass added mid-run.

Everything here is computed from Newton's and Euler's equations of the load at its centre of
mass, in world axes, with analytic kinematics; the regressor under test is not used. The
orientation is ``R(t) = R_z(α) R_y(β) R_x(γ)`` with sinusoidal angle rates, so that ω and ω̇
are known in closed form. The added mass is a point mass rigidly fixed to the load from
``t_change`` on; its wrench is added by its own Newton equation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from loadid_cli.types import Recording, SensorStream

__all__ = ["Motion", "euler_motion", "generate", "thesis_sim", "payload_change_log"]

GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class Motion:
    """Kinematics of the load's centre of mass and body frame, world axes."""

    t: np.ndarray
    rotation: Rotation
    w: np.ndarray
    dw: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray


def euler_motion(
    t: np.ndarray,
    rates: tuple[float, float, float] = (1.0, 1.0, 1.0),
    periods: tuple[float, float, float] = (5.0, 3.0, 2.0),
    linear: float = 0.0,
    start: float = 0.0,
) -> Motion:
    """Angles ``γ, β, α`` (about x, y, z) whose rates are ``rate·sin(2π(t − start)/P)``.

    Before ``start`` the load is still. ``linear`` is the amplitude (m) of a smooth motion of
    the centre of mass.
    """
    t = np.asarray(t, dtype=float)
    tau = np.maximum(t - start, 0.0)
    moving = (t >= start).astype(float)
    amp = np.asarray(rates, dtype=float)
    k = 2 * np.pi / np.asarray(periods, dtype=float)
    # angle, rate and second derivative of (γ, β, α)
    ang = (amp / k) * (1.0 - np.cos(np.outer(tau, k)))
    rate = amp * np.sin(np.outer(tau, k)) * moving[:, None]
    acc = amp * k * np.cos(np.outer(tau, k)) * moving[:, None]
    gam, bet, alp = ang[:, 0], ang[:, 1], ang[:, 2]
    dg, db, da = rate[:, 0], rate[:, 1], rate[:, 2]
    ddg, ddb, dda = acc[:, 0], acc[:, 1], acc[:, 2]
    rz = Rotation.from_euler("z", alp[:, None])
    rzy = rz * Rotation.from_euler("y", bet[:, None])
    rot = rzy * Rotation.from_euler("x", gam[:, None])
    ez = np.array([0.0, 0.0, 1.0])
    u = rz.apply(np.array([0.0, 1.0, 0.0]))
    v = rzy.apply(np.array([1.0, 0.0, 0.0]))
    w = da[:, None] * ez + db[:, None] * u + dg[:, None] * v
    wz = da[:, None] * ez
    du = np.cross(wz, u)
    dv = np.cross(wz + db[:, None] * u, v)
    dw = dda[:, None] * ez + ddb[:, None] * u + db[:, None] * du + ddg[:, None] * v \
        + dg[:, None] * dv
    lk = 2 * np.pi / 4.0
    pos = linear * np.column_stack([np.sin(lk * t), np.cos(lk * t), np.sin(2 * lk * t)])
    vel = linear * np.column_stack([lk * np.cos(lk * t), -lk * np.sin(lk * t),
                                    2 * lk * np.cos(2 * lk * t)])
    accel = linear * np.column_stack([-lk**2 * np.sin(lk * t), -lk**2 * np.cos(lk * t),
                                      -4 * lk**2 * np.sin(2 * lk * t)])
    return Motion(t, rot, w, dw, pos, vel, accel)


def _truth(mass, inertia_com_body, r1_body, rot1_body, offsets, names):
    """Parameters in the frame of sensor 1 (θ about its origin, in its axes)."""
    r1 = rot1_body.as_matrix()
    c = r1.T @ (-r1_body)
    ic = r1.T @ inertia_com_body @ r1
    io = ic + mass * (c @ c * np.eye(3) - np.outer(c, c))
    theta = [mass, *(mass * c), io[0, 0], io[0, 1], io[0, 2], io[1, 1], io[1, 2], io[2, 2]]
    return {
        "mass": mass,
        "com": c.tolist(),
        "inertia_com": ic.tolist(),
        "inertia_origin": io.tolist(),
        "offsets": {n: list(map(float, o)) for n, o in zip(names, offsets, strict=True)},
        "theta10": theta,
    }


def generate(
    motion: Motion,
    *,
    mass: float,
    inertia_com: np.ndarray,
    sensor_positions: np.ndarray,
    sensor_rotations: Rotation,
    offsets: np.ndarray | None = None,
    noise_std: float = 0.0,
    added_mass: float = 0.0,
    added_at: np.ndarray | None = None,
    t_change: float = np.inf,
    rng: np.random.Generator | None = None,
    names: tuple[str, ...] | None = None,
    with_acceleration: bool = True,
) -> tuple[Recording, dict, dict]:
    """A log of the load, and its truth before and after the change.

    Parameters
    ----------
    motion : Motion
    mass : float
        Mass of the load (kg).
    inertia_com : ndarray, shape (3, 3)
        About the centre of mass, body axes.
    sensor_positions : ndarray, shape (N, 3)
        Sensor origins relative to the centre of mass, body axes.
    sensor_rotations : Rotation
        N rotations from each sensor frame to the body frame.
    offsets : ndarray, shape (N, 6)
        Constant sensor offsets added to the wrenches (sensor axes).
    noise_std : float
        Deviation of the white noise on every wrench component.
    added_mass, added_at, t_change
        A point mass ``added_mass`` at body point ``added_at`` from ``t_change`` on.

    Returns
    -------
    recording : Recording
    truth_before, truth_after : dict
        ``mass``, ``com``, ``inertia_com``, ``inertia_origin``, ``offsets``, ``theta10`` in the
        frame of the first sensor.

    Notes
    -----
    The net wrench on the load at its centre of mass (world axes) is
    ``F = m (a_c − g)``, ``N = I ω̇ + ω × I ω``, plus ``F₂ = m₂ (a₂ − g)`` and
    ``r₂ × F₂`` for the point mass. It is shared by the sensors with the minimum-norm split
    ``h = Gᵀ(GGᵀ)⁻¹ w`` of the grasp map ``G = [[I, 0], [S(rᵢ), I]]`` (no internal wrench),
    then expressed in each sensor's frame.
    """
    rng = rng or np.random.default_rng(0)
    t = motion.t
    pos_b = np.asarray(sensor_positions, dtype=float)
    n_s = pos_b.shape[0]
    names = names or tuple(f"arm{i + 1}" for i in range(n_s))
    offsets = np.zeros((n_s, 6)) if offsets is None else np.asarray(offsets, dtype=float)
    rot = motion.rotation
    rmat = rot.as_matrix()
    i_world = rmat @ inertia_com @ rmat.transpose(0, 2, 1)
    w, dw = motion.w, motion.dw
    force = mass * (motion.acc - GRAVITY)
    moment = np.einsum("tij,tj->ti", i_world, dw) + np.cross(
        w, np.einsum("tij,tj->ti", i_world, w))
    if added_mass:
        on = (t >= t_change)[:, None]
        r2 = rot.apply(np.asarray(added_at, dtype=float))
        a2 = motion.acc + np.cross(dw, r2) + np.cross(w, np.cross(w, r2))
        f2 = added_mass * (a2 - GRAVITY) * on
        force = force + f2
        moment = moment + np.cross(r2, f2)
    r_world = np.stack([rot.apply(pos_b[i]) for i in range(n_s)], axis=1)  # (T, N, 3)
    big_t = t.size
    g = np.zeros((big_t, 6, 6 * n_s))
    for i in range(n_s):
        x, y, z = r_world[:, i, 0], r_world[:, i, 1], r_world[:, i, 2]
        s = np.zeros((big_t, 3, 3))
        s[:, 0, 1], s[:, 0, 2], s[:, 1, 0] = -z, y, z
        s[:, 1, 2], s[:, 2, 0], s[:, 2, 1] = -x, -y, x
        g[:, :3, 6 * i : 6 * i + 3] = np.eye(3)
        g[:, 3:, 6 * i : 6 * i + 3] = s
        g[:, 3:, 6 * i + 3 : 6 * i + 6] = np.eye(3)
    wrench = np.concatenate([force, moment], axis=1)
    ggt = np.matmul(g, g.transpose(0, 2, 1))
    h = np.einsum("tji,tj->ti", g, np.linalg.solve(ggt, wrench[..., None])[..., 0])
    h = h.reshape(big_t, n_s, 6)
    sensors = []
    for i in range(n_s):
        rot_i = rot * sensor_rotations[i]
        r = r_world[:, i]
        f = rot_i.inv().apply(h[:, i, :3]) + offsets[i, :3]
        m = rot_i.inv().apply(h[:, i, 3:]) + offsets[i, 3:]
        if noise_std:
            f = f + rng.normal(scale=noise_std, size=f.shape)
            m = m + rng.normal(scale=noise_std, size=m.shape)
        acc_i = motion.acc + np.cross(dw, r) + np.cross(w, np.cross(w, r))
        sensors.append(SensorStream(
            name=names[i], force=f, torque=m, position=motion.pos + r, rotation=rot_i,
            linear_velocity=motion.vel + np.cross(w, r), angular_velocity=w.copy(),
            linear_acceleration=acc_i if with_acceleration else None,
            angular_acceleration=dw.copy() if with_acceleration else None,
        ))
    rec = Recording(t=t, sensors=tuple(sensors), reference=names[0], gravity=GRAVITY.copy(),
                    source="<payload-change>")
    before = _truth(mass, inertia_com, pos_b[0], sensor_rotations[0], offsets, names)
    after = before
    if added_mass:
        at = np.asarray(added_at, dtype=float)
        m_new = mass + added_mass
        com_new = added_mass * at / m_new  # body frame, from the old centre of mass
        d_old = -com_new
        d_add = at - com_new
        i_new = (inertia_com + mass * (d_old @ d_old * np.eye(3) - np.outer(d_old, d_old))
                 + added_mass * (d_add @ d_add * np.eye(3) - np.outer(d_add, d_add)))
        after = _truth(m_new, i_new, pos_b[0] - com_new, sensor_rotations[0], offsets, names)
    return rec, before, after


def thesis_sim(
    duration: float = 10.0,
    rate: float = 1000.0,
    *,
    rng: np.random.Generator | None = None,
    noise_variance: float = 0.005,
    offset: float = 0.1,
    start: float = 0.0,
    rates: tuple[float, float, float] = (1.0, 1.0, 1.0),
    added_mass: float = 0.0,
    added_at: tuple[float, float, float] = (0.2, 0.1, 0.05),
    t_change: float = np.inf,
    with_acceleration: bool = True,
):
    """The report's simulation (2.3.1): 2 arms, m = 3 kg, c = (−0.5, 0, 0) m, I = 10 I₃.

    Arm 2 holds the other end of the load, 1 m from arm 1, its frame turned by π about z
    (non-aligned frames). ω has sinusoids of periods 5, 3 and 2 s on the three axes, the
    wrench noise has variance ``noise_variance`` and every offset component is ``offset``.
    """
    t = np.arange(int(round(duration * rate))) / rate
    motion = euler_motion(t, rates=rates, start=start)
    return generate(
        motion,
        mass=3.0,
        inertia_com=10.0 * np.eye(3),
        sensor_positions=np.array([[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]),
        sensor_rotations=Rotation.from_euler("z", [[0.0], [np.pi]]),
        offsets=np.full((2, 6), offset),
        noise_std=float(np.sqrt(noise_variance)),
        added_mass=added_mass,
        added_at=np.asarray(added_at),
        t_change=t_change,
        rng=rng,
        with_acceleration=with_acceleration,
    )


def payload_change_log(rng: np.random.Generator, duration: float = 36.0,
                       t_change: float = 30.0, added_mass: float = 1.0, rate: float = 1000.0):
    """The thesis simulation with ``added_mass`` kg fixed to the load at ``t_change``."""
    return thesis_sim(duration, rate, rng=rng, added_mass=added_mass, t_change=t_change)
