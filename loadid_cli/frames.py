"""Rigid-body kinematics: skew matrices, wrench transforms, grasp geometry, derivatives.

Everything here works on numpy arrays and scipy ``Rotation`` objects. The convention for a
pose is ``(p, R)``: the origin of a frame in world coordinates and the rotation from that frame
to the world.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._parallel import for_each, ordered_map
from .types import Recording

if TYPE_CHECKING:  # an annotation only: frames imports no scipy (start-up time)
    from scipy.spatial.transform import Rotation

__all__ = [
    "skew",
    "wrench_transform",
    "GraspGeometry",
    "grasp_geometry",
    "DerivativeSettings",
    "derivative",
    "savgol_derivative_matrix",
    "savgol_derivative",
    "ReferenceKinematics",
    "reference_kinematics",
    "rotate",
    "SLIP_TOLERANCE_M",
    "SLIP_TOLERANCE_RAD",
]

#: A relative sensor pose that moves more than this from its mean is reported as a slip.
SLIP_TOLERANCE_M = 5e-3
SLIP_TOLERANCE_RAD = np.deg2rad(1.0)


# S(v) = Σ_k v_k E_k with the generators E_k of so(3): ``v @ _SO3_GENERATORS`` is S(v)
# flattened, one matrix product (exact: every entry is ±v_k or 0) for one vector or a batch
_SO3_GENERATORS = np.zeros((3, 3, 3))
_SO3_GENERATORS[0, 1, 2], _SO3_GENERATORS[0, 2, 1] = -1.0, 1.0
_SO3_GENERATORS[1, 0, 2], _SO3_GENERATORS[1, 2, 0] = 1.0, -1.0
_SO3_GENERATORS[2, 0, 1], _SO3_GENERATORS[2, 1, 0] = -1.0, 1.0
_SO3_GENERATORS = _SO3_GENERATORS.reshape(3, 9)


def rotate(rotation: Rotation | np.ndarray, v: np.ndarray, inverse: bool = False) -> np.ndarray:
    """``rotation.apply(v, inverse=inverse)`` by the rotation matrices, for any float ``v``.

    Parameters
    ----------
    rotation : scipy.spatial.transform.Rotation or ndarray, shape (3, 3) or (N, 3, 3)
        One rotation or N, or their matrices (``rotation.as_matrix()``), so that a caller
        rotating several vectors by the same long series computes the matrices once.
    v : array_like, shape (3,) or (N, 3)
        Read-only arrays are fine.
    inverse : bool
        Apply ``Rᵀ`` instead of ``R``.

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
        The rotated vectors (a new array).

    Notes
    -----
    ``(R v)_i = Σ_j R_ij v_j`` and ``(Rᵀ v)_i = Σ_j R_ji v_j``, summed over ``j`` in order as
    scipy's compiled ``Rotation.apply`` does (the tests compare the two), but as one ``einsum``
    over the whole series: on the 600,000 poses of a 10-minute log ``apply`` takes about
    three times as long. ``apply`` also refuses read-only arrays, which a log's columns often
    are (pandas' copy-on-write blocks of a large CSV, ``numpy.frombuffer`` of a message).
    """
    m = rotation if isinstance(rotation, np.ndarray) else rotation.as_matrix()
    mat = "...ji" if inverse else "...ij"
    return np.einsum(f"{mat},...j->...i", m, np.asarray(v, dtype=float))


def _rotate_back_into(m: np.ndarray, v: np.ndarray, out: np.ndarray,
                     scratch: np.ndarray) -> None:
    """``out = rotate(m, v, inverse=True)`` for a block of matrices ``m`` (T, 3, 3) and ``v``
    (T, 3) or (3,), with ``scratch`` a float64 array of T elements.

    The same numbers as :func:`rotate` (whose einsum sums ``R_ji v_j`` over ``j`` in order,
    as the products here do; the tests compare them bit for bit), and faster on blocks of a
    few ten thousand samples, whose columns stay in cache between the products (on a whole
    long log, read from memory three times, the einsum is faster: :func:`rotate` is kept for
    those).
    """
    comp = v if v.ndim == 1 else v.T  # comp[j]: v_j, a number or a series (a view)
    for i in range(3):
        o = out[:, i]
        np.multiply(m[:, 0, i], comp[0], out=o)
        for j in (1, 2):
            np.multiply(m[:, j, i], comp[j], out=scratch)
            o += scratch


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix ``S(v)`` with ``S(v) @ u == cross(v, u)``; works on (..., 3)."""
    v = np.asarray(v, dtype=float)
    return (v @ _SO3_GENERATORS).reshape(v.shape[:-1] + (3, 3))


def wrench_transform(rotation: np.ndarray, position: np.ndarray) -> np.ndarray:
    """The 6×6 map of a wrench from a frame {i} into a frame {1}.

    Parameters
    ----------
    rotation : ndarray, shape (..., 3, 3)
        ``R_1i``, rotation from {i} to {1}.
    position : ndarray, shape (..., 3)
        ``r_1i``, origin of {i} in {1}.

    Returns
    -------
    ndarray, shape (..., 6, 6)

    Notes
    -----
    A wrench ``(f_i, n_i)`` acting at the origin of {i} is the wrench
    ``f = R f_i``, ``n = R n_i + r × (R f_i)`` about the origin of {1}::

        X = [[R, 0], [S(r) R, R]]

    This is the full transform that the grasp matrix (2.10) of the report writes only for
    aligned frames.
    """
    rotation = np.asarray(rotation, dtype=float)
    out = np.zeros(rotation.shape[:-2] + (6, 6))
    out[..., :3, :3] = rotation
    out[..., 3:, 3:] = rotation
    out[..., 3:, :3] = skew(position) @ rotation
    return out


@dataclass(frozen=True)
class GraspGeometry:
    """Constant relative poses of the sensors with respect to the reference sensor.

    Attributes
    ----------
    names : tuple of str
        Sensor names, the reference first.
    rotations : ndarray, shape (N, 3, 3)
        ``R_1i``, from sensor {i} to the reference {1}.
    positions : ndarray, shape (N, 3)
        ``r_1i``, origin of {i} in {1} (m).
    max_position_deviation, max_angle_deviation : ndarray, shape (N,)
        Largest departure of the logged relative pose from its mean (m, rad).
    """

    names: tuple[str, ...]
    rotations: np.ndarray
    positions: np.ndarray
    max_position_deviation: np.ndarray
    max_angle_deviation: np.ndarray

    @property
    def transforms(self) -> np.ndarray:
        """Wrench transforms ``X_1i`` of every sensor into the reference frame, (N, 6, 6)."""
        return wrench_transform(self.rotations, self.positions)

    @property
    def grasp_matrix(self) -> np.ndarray:
        """The grasp matrix ``G_1 = [X_11 … X_1N]`` (2.9–2.10), shape (6, 6N)."""
        return np.concatenate(list(self.transforms), axis=1)

    def slips(
        self, position_tol: float = SLIP_TOLERANCE_M, angle_tol: float = SLIP_TOLERANCE_RAD
    ) -> list[str]:
        """One message per sensor whose relative pose moved beyond the tolerances."""
        out = []
        for name, dp, da in zip(
            self.names[1:], self.max_position_deviation[1:], self.max_angle_deviation[1:],
            strict=True,
        ):
            if dp > position_tol or da > angle_tol:
                out.append(
                    f"grasp of {name} relative to {self.names[0]} is not rigid: its relative pose "
                    f"moves by up to {dp * 1e3:.1f} mm and {np.rad2deg(da):.2f} deg "
                    f"(tolerance {position_tol * 1e3:.1f} mm, {np.rad2deg(angle_tol):.1f} deg)"
                )
        return out


def _conj_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``conj(a) ⊗ b`` of quaternions stored as rows (x, y, z, w), shape (4, T) each."""
    x1, y1, z1, w1 = a
    x2, y2, z2, w2 = b
    return np.stack([w1 * x2 - x1 * w2 - y1 * z2 + z1 * y2,
                     w1 * y2 + x1 * z2 - y1 * w2 - z1 * x2,
                     w1 * z2 - x1 * y2 + y1 * x2 - z1 * w2,
                     w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2])


def _rotate_back(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(q)ᵀ v`` for unit quaternions ``q`` (4, T) and vectors ``v`` (3, T), as rows.

    With ``u`` the vector part of ``q`` and ``t = 2 u × v``: ``R(q)ᵀ v = v − w t + u × t``.
    """
    u, w = q[:3], q[3]
    t = 2.0 * _cross_rows(u, v)
    return v - w * t + _cross_rows(u, t)


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` of vectors stored as rows (3, T) (``np.cross(..., axis=0)`` copies both
    inputs into (T, 3) first)."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _quat_rows(rotation: Rotation, sl: slice) -> np.ndarray:
    """The quaternions (x, y, z, w) of the samples ``sl`` as rows, (4, T) contiguous."""
    q = rotation.as_quat()[None, :][sl] if rotation.single else rotation[sl].as_quat()
    return np.ascontiguousarray(q.T)


def _mean_matrix(gram: np.ndarray) -> np.ndarray:
    """The mean of ``R(q_k)`` over samples from ``gram = mean(q_k q_kᵀ)`` (4 × 4, x y z w):
    every entry of ``R(q)`` is a quadratic form of ``q``."""
    (xx, xy, xz, xw), (_, yy, yz, yw), (_, _, zz, zw), (_, _, _, ww) = gram
    return np.array([
        [ww + xx - yy - zz, 2 * (xy - zw), 2 * (xz + yw)],
        [2 * (xy + zw), ww - xx + yy - zz, 2 * (yz - xw)],
        [2 * (xz - yw), 2 * (yz + xw), ww - xx - yy + zz],
    ])


def _trace_form(m: np.ndarray) -> np.ndarray:
    """The symmetric ``K`` (4 × 4, x y z w) with ``tr(mᵀ R(q)) = qᵀ K q`` for unit ``q``
    (every entry of ``R(q)`` is a quadratic form of ``q``, see :func:`_mean_matrix`)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    return np.array([
        [m00 - m11 - m22, m01 + m10, m02 + m20, m21 - m12],
        [m01 + m10, m11 - m00 - m22, m12 + m21, m02 - m20],
        [m02 + m20, m12 + m21, m22 - m00 - m11, m10 - m01],
        [m21 - m12, m02 - m20, m10 - m01, m00 + m11 + m22],
    ])


#: Samples per block of :func:`grasp_geometry` and :func:`reference_kinematics` (their
#: temporaries then fit in cache).
_BLOCK = 1 << 15


def _blocks(n: int) -> list[slice]:
    """The blocks of :data:`_BLOCK` samples of ``n``, for the worker threads."""
    return [slice(a, min(a + _BLOCK, n)) for a in range(0, n, _BLOCK)]


def grasp_geometry(recording: Recording) -> GraspGeometry:
    """Measure the relative poses of all sensors from the logged poses.

    The relative pose of a rigid grasp is constant; it is estimated as the mean over the log
    (chordal mean of the rotations), and the largest departure from it is kept for the slip
    check. The reference sensor's own relative pose is the identity, exactly.

    Notes
    -----
    The relative rotations are quaternion products ``q₁ᵢ = q̄₁ ⊗ qᵢ`` (``R₁ᵢ = R₁ᵀ Rᵢ``) on
    columns, in blocks of samples on the worker threads (``loadid_cli._parallel``), their
    sums taken in the blocks' order: composing scipy Rotations, or multiplying a 3 × 3 matrix
    per sample, is several times slower on long logs. The chordal mean is the rotation
    nearest (Frobenius) to the mean matrix, which is linear in the mean of ``q qᵀ``. Its
    quaternion ``p`` is the top
    eigenvector of the 4 × 4 ``K`` with ``tr(Mᵀ R(q)) = qᵀ K q`` (3 at ``q = p``), and the
    angle of a sample from it is ``θ = 2 atan2(|v|, |w|)`` of ``p̄ ⊗ q = (v, w)``: accurate
    for the small angles of a rigid grasp, where ``arccos`` of the trace only resolves about
    1e-8 rad.
    """
    sensors = recording.ordered_sensors()
    ref = sensors[0]
    n = 1 if ref.rotation.single else len(ref.rotation)
    # blocks of samples on the worker threads: their temporaries stay in cache
    blocks = _blocks(n)
    rots, poss = [np.eye(3)], [np.zeros(3)]
    dps, das = [0.0], [0.0]
    for s in sensors[1:]:

        def relative(sl: slice, s=s) -> tuple[np.ndarray, np.ndarray]:
            qr = _quat_rows(ref.rotation, sl)
            q = _conj_mul(qr, _quat_rows(s.rotation, sl))
            rel_pos = _rotate_back(qr, np.ascontiguousarray((s.position[sl]
                                                             - ref.position[sl]).T))
            return q, rel_pos

        parts = list(ordered_map(relative, blocks))
        gram = sum(q @ q.T for q, _ in parts) / n  # summed in the blocks' order
        mean_pos = sum(p.sum(axis=1) for _, p in parts) / n
        u, _, vt = np.linalg.svd(_mean_matrix(gram))
        mean_rot = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
        # the mean's quaternion: the top eigenvector of K (qᵀKq = tr(Mᵀ R(q)) is 3 at q = p);
        # the angles by atan2 of p̄ ⊗ q, accurate also for the small angles of a rigid grasp
        p_mean = np.linalg.eigh(_trace_form(mean_rot))[1][:, -1][:, None]

        def departures(part: tuple[np.ndarray, np.ndarray], mean_pos: np.ndarray = mean_pos,
                       p_mean: np.ndarray = p_mean) -> tuple[float, float]:
            q, rel_pos = part
            dev = rel_pos - mean_pos[:, None]
            e = _conj_mul(p_mean, q)
            half = np.arctan2(np.sqrt(np.einsum("it,it->t", e[:3], e[:3])), np.abs(e[3]))
            return float(np.max(np.einsum("it,it->t", dev, dev))), float(np.max(half))

        worst = list(ordered_map(departures, parts))
        rots.append(mean_rot)
        poss.append(mean_pos)
        dps.append(float(np.sqrt(np.max([d for d, _ in worst]))))  # np.max: NaN propagates
        das.append(2.0 * float(np.max([a for _, a in worst])))
    return GraspGeometry(
        names=tuple(s.name for s in sensors),
        rotations=np.array(rots),
        positions=np.array(poss),
        max_position_deviation=np.array(dps),
        max_angle_deviation=np.array(das),
    )


@dataclass(frozen=True)
class DerivativeSettings:
    """Savitzky–Golay differentiation of a twist into accelerations.

    Attributes
    ----------
    window : float
        Window length in seconds; rounded to an odd number of samples, at least ``order + 2``
        (and 5). The default 0.05 s is 51 samples at 1 kHz and 5 at 100 Hz.
    order : int
        Polynomial order (default 3: exact on cubics, so the bias on a sinusoid of period P is
        of relative order ``(2π window / P)^4``).
    """

    window: float = 0.05
    order: int = 3

    def samples(self, dt: float, n: int) -> int:
        ratio = self.window / dt
        # a window longer than the log (also 1e308 s, whose ratio overflows) is the whole log
        w = n if not ratio < n else int(round(ratio))
        w = max(w, self.order + 2, 5)
        if w % 2 == 0:
            w += 1
        if w > n:
            w = n if n % 2 == 1 else n - 1
        return w


#: Largest interpolation grid of :func:`derivative`, in multiples of the number of samples.
_MAX_GRID_FACTOR = 4


def savgol_derivative_matrix(window: int, order: int) -> np.ndarray:
    """The Savitzky–Golay first-derivative operator of one window, shape (window, window).

    Row ``i`` gives the derivative (per sample step) at the window's sample ``i`` of the
    polynomial of degree ``order`` fitted by least squares to the window's samples: the middle
    row is the filter of the interior, the others are the edges (scipy's ``mode='interp'``).

    Parameters
    ----------
    window : int
        Odd number of samples.
    order : int
        Polynomial degree, below ``window``.

    Notes
    -----
    With the positions ``s_j = (j − h)/h`` of the window (``h = window // 2``, scaled to
    [−1, 1] so that the Vandermonde matrix ``V_jk = s_j^k`` stays well conditioned), the fitted
    coefficients are ``V⁺ x`` and the derivative at every position is ``V' V⁺ x / h`` with
    ``V'_jk = k s_j^(k−1)`` (Savitzky and Golay 1964). scipy's ``savgol_filter`` computes the
    same operator (tests/test_frames.py compares them); it is built here because importing
    ``scipy.signal`` takes about a second, more than differentiating an hour-long log.

    References
    ----------
    .. [1] A. Savitzky, M. J. E. Golay, "Smoothing and differentiation of data by simplified
       least squares procedures", Analytical Chemistry 36(8), 1964.
    """
    h = window // 2
    s = (np.arange(window) - h) / max(h, 1)
    k = np.arange(order + 1)
    vander = s[:, None] ** k
    dvander = np.zeros_like(vander)
    dvander[:, 1:] = k[1:] * s[:, None] ** (k[1:] - 1)
    return dvander @ np.linalg.pinv(vander) / max(h, 1)


def savgol_derivative(x: np.ndarray, window: int, order: int, dt: float) -> np.ndarray:
    """Savitzky–Golay derivative of the columns of uniformly sampled ``x``.

    Parameters
    ----------
    x : ndarray, shape (T, k)
        Samples at the spacing ``dt``, ``T ≥ window``.
    window, order : int
        As for :func:`savgol_derivative_matrix`.
    dt : float
        Sample spacing (s).

    Returns
    -------
    ndarray, shape (T, k)
        The filter inside, the fitted polynomials of the first and last ``window`` samples at
        the ends: ``scipy.signal.savgol_filter(x, window, order, deriv=1, delta=dt, axis=0,
        mode='interp')``.
    """
    n, h = x.shape[0], window // 2
    m = savgol_derivative_matrix(window, order) / dt
    out = np.empty(x.shape)

    def inside(j: int) -> None:  # a column per worker thread, into its own column of out
        out[h : n - h, j] = np.correlate(x[:, j], m[h], mode="valid")

    for_each(inside, range(x.shape[1]))
    out[:h] = m[:h] @ x[:window]
    out[n - h :] = m[h + 1 :] @ x[n - window :]
    return out


def derivative(t: np.ndarray, x: np.ndarray, settings: DerivativeSettings) -> np.ndarray:
    """Time derivative of ``x`` (T, k) by a Savitzky–Golay filter.

    Notes
    -----
    A Savitzky–Golay filter fits a polynomial of order ``order`` over a sliding window by least
    squares and differentiates it (:func:`savgol_derivative_matrix`, the operator of
    ``scipy.signal.savgol_filter(..., deriv=1, mode='interp')``); for white noise of
    deviation σ on ``x`` the derivative noise falls as ``window^(-3/2)``. The filter assumes
    equal spacing: when the stamps jitter by more than 0.1 % the signal is interpolated onto a
    uniform grid, differentiated there and interpolated back. The grid is at most ``4 T``
    samples long: across long gaps in the stamps its spacing grows beyond the median step (a
    coarser derivative there, rather than a grid that a single gap of days in a log would make
    too large for memory).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    n = t.shape[0]
    if n < 5:
        return np.gradient(x, t, axis=0)
    dts = np.diff(t)
    dt = float(np.median(dts))
    uniform = np.max(np.abs(dts - dt)) <= 1e-3 * dt
    w = settings.samples(dt, n)
    order = min(settings.order, w - 1)
    if uniform:
        return savgol_derivative(x, w, order, dt)
    dt = max(dt, float(t[-1] - t[0]) / (_MAX_GRID_FACTOR * n))
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    w = settings.samples(dt, grid.size)
    order = min(settings.order, w - 1)
    xg = np.column_stack([np.interp(grid, t, x[:, j]) for j in range(x.shape[1])])
    dg = savgol_derivative(xg, w, order, dt)
    return np.column_stack([np.interp(t, grid, dg[:, j]) for j in range(x.shape[1])])


@dataclass(frozen=True)
class ReferenceKinematics:
    """Kinematics of the reference sensor frame, expressed in its own axes.

    Attributes
    ----------
    acceleration : ndarray, shape (T, 3)
        Acceleration of the reference origin ``p̈_1`` (m/s²), sensor axes.
    angular_velocity, angular_acceleration : ndarray, shape (T, 3)
        ``ω`` and ``ω̇`` (rad/s, rad/s²), sensor axes.
    gravity : ndarray, shape (T, 3)
        Gravity ``Rᵀ g`` in sensor axes (m/s²).
    derived : bool
        True when the accelerations were computed from the twist.
    """

    acceleration: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray
    gravity: np.ndarray
    derived: bool


def reference_kinematics(
    recording: Recording, settings: DerivativeSettings | None = None
) -> ReferenceKinematics:
    """Kinematics of the reference frame for the regressor, in sensor axes.

    Missing accelerations are differentiated from the world-frame twist, which is the true
    time derivative (differentiating a body-frame twist would miss the ``ω ×`` terms).
    """
    settings = settings or DerivativeSettings()
    ref = recording.reference_stream
    derived = ref.linear_acceleration is None or ref.angular_acceleration is None
    acc = ref.linear_acceleration
    dw = ref.angular_acceleration
    if acc is None:
        acc = derivative(recording.t, ref.linear_velocity, settings)
    if dw is None:
        dw = derivative(recording.t, ref.angular_velocity, settings)
    # v in sensor axes is Rᵀ v: in blocks of samples on the worker threads, the matrices of
    # a block once for its four vectors (those of the whole log would be 72 bytes a sample)
    rot = ref.rotation
    vectors = (acc, ref.angular_velocity, dw, np.asarray(recording.gravity, dtype=float))
    if rot.single:
        acc, w, dw, g = (rotate(rot, v, inverse=True) for v in vectors)
    else:
        n = len(rot)
        acc, w, dw, g = (np.empty((n, 3)) for _ in vectors)

        def local(sl: slice) -> None:
            m = rot[sl].as_matrix()
            scratch = np.empty(m.shape[0])
            for v, out in zip(vectors, (acc, w, dw, g), strict=True):
                _rotate_back_into(m, v if v.ndim == 1 else v[sl], out[sl], scratch)

        for_each(local, _blocks(n))
    return ReferenceKinematics(acceleration=acc, angular_velocity=w, angular_acceleration=dw,
                               gravity=g, derived=derived)
