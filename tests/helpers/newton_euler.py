"""An independent Newton–Euler generator of sensor logs for the tests.

The load's wrench is computed at its centre of mass in world axes (Newton and Euler's
equations, not the regressor under test), split over the sensors with arbitrary internal
wrenches, then expressed in each sensor's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from loadid_cli.types import Recording, SensorStream


@dataclass(frozen=True)
class Load:
    mass: float
    inertia_body: np.ndarray  # about the com, body axes
    # sensor poses in the body (com) frame
    sensor_positions: np.ndarray  # (N, 3)
    sensor_rotations: Rotation  # N rotations sensor -> body


def random_load(rng: np.random.Generator, n_sensors: int) -> Load:
    a = rng.normal(size=(3, 3))
    principal = rng.uniform(0.05, 0.4, size=3)
    principal[2] = min(principal[2], principal[0] + principal[1] - 0.01)
    q, _ = np.linalg.qr(a)
    inertia = q @ np.diag(principal) @ q.T
    pos = rng.normal(scale=0.3, size=(n_sensors, 3))
    rots = Rotation.random(n_sensors, random_state=int(rng.integers(2**31)))
    return Load(float(rng.uniform(1.0, 5.0)), inertia, pos, rots)


def truth(load: Load, offsets: np.ndarray | None = None) -> dict:
    """The true parameters in the reference (first) sensor frame."""
    r1 = load.sensor_rotations[0].as_matrix()  # sensor1 -> body
    c = r1.T @ (-load.sensor_positions[0])
    ic = r1.T @ load.inertia_body @ r1
    io = ic + load.mass * (c @ c * np.eye(3) - np.outer(c, c))
    theta = np.r_[load.mass, load.mass * c, io[0, 0], io[0, 1], io[0, 2], io[1, 1], io[1, 2],
                  io[2, 2]]
    return {"mass": load.mass, "com": c, "inertia_com": ic, "inertia_origin": io,
            "theta10": theta, "offsets": offsets}


def _sensor_wrenches(load, rot0, w, dw, acc_c, gravity, internal_scale, rng,
                     distribution="random"):
    """World-frame force and moment (about each sensor origin) of every sensor, (T, N, 3).

    ``distribution="random"`` splits the net wrench with arbitrary internal wrenches;
    ``"pinv"`` gives the minimum-norm split (world axes, about the com), as the stacked
    model (2.11) assumes.
    """
    n = load.sensor_positions.shape[0]
    big_i = rot0.as_matrix() @ load.inertia_body @ rot0.as_matrix().transpose(0, 2, 1)
    force = load.mass * (acc_c - gravity)  # Newton: sum of sensor forces + m g = m a
    moment = np.einsum("tij,tj->ti", big_i, dw) + np.cross(w, np.einsum("tij,tj->ti", big_i, w))
    r_world = np.stack([rot0.apply(load.sensor_positions[i]) for i in range(n)], axis=1)
    if distribution == "pinv":
        # the grasp matrix of every sample, (T, 6, 6N): f_i at r_i gives the moment r_i × f_i
        t_count = w.shape[0]
        g = np.zeros((t_count, 6, 6 * n))
        for i in range(n):
            r = r_world[:, i]
            rx = np.zeros((t_count, 3, 3))  # rx @ f == r × f
            rx[:, 0, 1], rx[:, 0, 2] = -r[:, 2], r[:, 1]
            rx[:, 1, 0], rx[:, 1, 2] = r[:, 2], -r[:, 0]
            rx[:, 2, 0], rx[:, 2, 1] = -r[:, 1], r[:, 0]
            g[:, :3, 6 * i : 6 * i + 3] = np.eye(3)
            g[:, 3:, 6 * i : 6 * i + 3] = rx
            g[:, 3:, 6 * i + 3 : 6 * i + 6] = np.eye(3)
        h = np.einsum("tij,tj->ti", np.linalg.pinv(g), np.c_[force, moment]).reshape(t_count, n, 6)
        return h[:, :, :3], h[:, :, 3:], r_world
    forces = np.repeat(force[:, None, :] / n, n, axis=1)
    if internal_scale and n > 1:
        internal = rng.normal(scale=internal_scale, size=forces.shape)
        internal -= internal.mean(axis=1, keepdims=True)
        forces = forces + internal
    moments = np.zeros_like(forces)
    if n > 1:
        moments[:, :-1] = rng.normal(scale=0.5, size=moments[:, :-1].shape)
    # Euler about the com: sum_i (n_i + r_i x f_i) = I dw + w x I w
    rem = moment - np.sum(moments[:, :-1] + np.cross(r_world[:, :-1], forces[:, :-1]), axis=1)
    moments[:, -1] = rem - np.cross(r_world[:, -1], forces[:, -1])
    return forces, moments, r_world


def random_states(rng: np.random.Generator, t: np.ndarray):
    """Independent random states per sample: rotation, ω, ω̇, com acceleration."""
    n = t.size
    rot0 = Rotation.random(n, random_state=int(rng.integers(2**31)))
    return rot0, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3))


def make_recording(
    load: Load,
    t: np.ndarray,
    rot0: Rotation,
    w: np.ndarray,
    dw: np.ndarray,
    acc_c: np.ndarray,
    *,
    vel_c: np.ndarray | None = None,
    pos_c: np.ndarray | None = None,
    offsets: np.ndarray | None = None,
    noise_std: float = 0.0,
    internal_scale: float = 0.0,
    gravity: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    with_acceleration: bool = True,
    names: tuple[str, ...] | None = None,
    distribution: str = "random",
) -> Recording:
    rng = rng or np.random.default_rng(0)
    gravity = np.array([0.0, 0.0, -9.81]) if gravity is None else gravity
    n = load.sensor_positions.shape[0]
    names = names or tuple(f"arm{i + 1}" for i in range(n))
    forces, moments, r_world = _sensor_wrenches(load, rot0, w, dw, acc_c, gravity,
                                                internal_scale, rng, distribution)
    pos_c = np.zeros_like(w) if pos_c is None else pos_c
    vel_c = np.zeros_like(w) if vel_c is None else vel_c
    sensors = []
    for i in range(n):
        rot_i = rot0 * load.sensor_rotations[i]
        r = r_world[:, i]
        f = rot_i.inv().apply(forces[:, i])
        m = rot_i.inv().apply(moments[:, i])
        if offsets is not None:
            f = f + offsets[i, :3]
            m = m + offsets[i, 3:]
        if noise_std:
            f = f + rng.normal(scale=noise_std, size=f.shape)
            m = m + rng.normal(scale=noise_std, size=m.shape)
        acc_i = acc_c + np.cross(dw, r) + np.cross(w, np.cross(w, r))
        sensors.append(SensorStream(
            name=names[i], force=f, torque=m, position=pos_c + r, rotation=rot_i,
            linear_velocity=vel_c + np.cross(w, r), angular_velocity=w.copy(),
            linear_acceleration=acc_i if with_acceleration else None,
            angular_acceleration=dw.copy() if with_acceleration else None,
        ))
    return Recording(t=t, sensors=tuple(sensors), reference=names[0], gravity=gravity,
                     source="<newton-euler>")


def _quat_product(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton products p ⊗ q of quaternions (x, y, z, w): the rotation q, then p."""
    pv, pw, qv, qw = p[..., :3], p[..., 3:], q[..., :3], q[..., 3:]
    return np.concatenate([pw * qv + qw * pv + np.cross(pv, qv),
                           pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)], axis=-1)


#: steps composed one after the other inside a block (see :func:`_left_products`)
_BLOCK = 64


def _left_products(steps: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of identity, q₁, q₂q₁, q₃q₂q₁, … for the rows q_j of ``steps``.

    A blocked prefix product: the steps are cut into blocks of :data:`_BLOCK`; the running
    products inside every block are formed at once for all blocks (one vectorised product per
    position in a block), then each block's products are composed with the product of the
    blocks before it (itself such a prefix product of the block totals, recursively). That is
    a few passes over the steps instead of n Python steps, or the log₂(n) passes of the
    doubling scan this replaced; the rounding grows with the block length and log n, and the
    products are renormalised after each level.
    """
    q = np.asarray(steps, dtype=float)
    n = q.shape[0]
    if n <= _BLOCK:
        out = q.copy()
        for j in range(1, n):
            out[j] = _quat_product(out[j], out[j - 1])
        return np.vstack([[0.0, 0.0, 0.0, 1.0], out])
    m = -(-n // _BLOCK)
    blocks = np.zeros((m, _BLOCK, 4))
    blocks[..., 3] = 1.0  # identity past the last step
    blocks.reshape(-1, 4)[:n] = q
    for j in range(1, _BLOCK):
        blocks[:, j] = _quat_product(blocks[:, j], blocks[:, j - 1])
    blocks /= np.linalg.norm(blocks, axis=-1, keepdims=True)
    # before[k]: the product of every block before block k (identity for the first)
    before = _left_products(blocks[:, -1])[:-1]
    out = _quat_product(blocks, before[:, None, :]).reshape(-1, 4)[:n]
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return np.vstack([[0.0, 0.0, 0.0, 1.0], out])


def smooth_motion(t: np.ndarray, amplitude=(1.0, 1.0, 1.0), periods=(5.0, 3.0, 2.0),
                  linear=0.0):
    """A consistent smooth trajectory: ω = a sin(2πt/P) in world axes, integrated finely.

    Returns rot0, w, dw, acc_c, vel_c, pos_c sampled at ``t``.
    """
    amp = np.asarray(amplitude, float)
    per = np.asarray(periods, float)
    k = 2 * np.pi / per
    w = amp * np.sin(np.outer(t, k))
    dw = amp * k * np.cos(np.outer(t, k))
    # integrate the orientation with a fine substep (exponential map of the mean ω): every
    # substep's rotation at once, then their product in time order
    sub = 20
    ts = np.linspace(t[:-1], t[1:], sub + 1, axis=1)  # (n - 1, sub + 1)
    a, b = ts[:, :-1], ts[:, 1:]
    wm = amp * np.sin(k * (0.5 * (a + b))[..., None])  # mean ω of each substep
    steps = Rotation.from_rotvec((wm * (b - a)[..., None]).reshape(-1, 3)).as_quat()
    rot0 = Rotation.from_quat(_left_products(steps)[::sub])
    lin_k = 2 * np.pi / 4.0
    pos_c = linear * np.column_stack([np.sin(lin_k * t), np.cos(lin_k * t), np.sin(2 * lin_k * t)])
    vel_c = linear * np.column_stack([lin_k * np.cos(lin_k * t), -lin_k * np.sin(lin_k * t),
                                      2 * lin_k * np.cos(2 * lin_k * t)])
    acc_c = linear * np.column_stack([-lin_k**2 * np.sin(lin_k * t), -lin_k**2 * np.cos(lin_k * t),
                                      -4 * lin_k**2 * np.sin(2 * lin_k * t)])
    return rot0, w, dw, acc_c, vel_c, pos_c
