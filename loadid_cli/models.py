"""Linear regression models of a rigid load held by one or several F/T sensors.

The Newton–Euler equations of the load, written at the reference sensor's origin and in its
axes, are linear in the ten inertial parameters (2.4–2.6)::

    h = φ(p̈, ω, ω̇, g) θ,   θ = (m, m c_x, m c_y, m c_z, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)

The report writes θ with ``c`` in place of ``m c``; the equations are linear only in the first
moments ``m c``, and ``c = (m c)/m`` is recovered afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import OptionError
from .frames import GraspGeometry, ReferenceKinematics, grasp_geometry
from .types import OFFSET_AXES, PARAMETER_NAMES, Recording, offset_names

__all__ = [
    "MODEL_KINDS",
    "regressor",
    "BASIS_SIZE",
    "regressor_basis",
    "basis_coefficients",
    "LinearModel",
    "build_model",
    "default_model_kind",
    "INERTIA_INDEX",
    "parallel_axis_shift",
    "inertia_about_com",
    "inertia_about_origin",
    "inertia_matrix",
    "inertia_vector",
    "inertial_vector",
]

#: ``(i, j)`` of the six inertia parameters ``I_xx, I_xy, I_xz, I_yy, I_yz, I_zz`` in θ[4:10].
INERTIA_INDEX: tuple[tuple[int, int], ...] = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))

MODEL_KINDS = ("single", "stacked", "net")
_WRENCH_AXES = ("fx", "fy", "fz", "tx", "ty", "tz")


def parallel_axis_shift(mass: float, com: np.ndarray) -> np.ndarray:
    """``m (cᵀc I₃ − c cᵀ)``: what the parallel-axis theorem (2.2) adds to ``I_c`` at the origin.

    Parameters
    ----------
    mass : float
    com : ndarray, shape (..., 3)
        Centre of mass from the origin (m); a batch of them gives a batch of shifts.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    c = np.asarray(com, dtype=float)
    cc = np.einsum("...i,...i->...", c, c)[..., None, None]
    return np.asarray(mass, dtype=float)[..., None, None] * (
        cc * np.eye(3) - c[..., :, None] * c[..., None, :])


def inertia_about_origin(mass: float, com: np.ndarray, inertia_com: np.ndarray) -> np.ndarray:
    """The inertia about the origin from the inertia about the centre of mass.

    Notes
    -----
    Parallel-axis theorem (2.2): ``I_o = I_c + m (cᵀc I₃ − c cᵀ)``.
    """
    return np.asarray(inertia_com, dtype=float) + parallel_axis_shift(mass, com)


def inertia_about_com(mass: float, com: np.ndarray, inertia_origin: np.ndarray) -> np.ndarray:
    """The inertia about the centre of mass from the inertia about the origin.

    Notes
    -----
    Parallel-axis theorem (2.2): ``I_c = I_o − m (cᵀc I₃ − c cᵀ)``; with the first moments
    ``h = m c`` this is ``I_o − (hᵀh I₃ − h hᵀ)/m``.
    """
    return np.asarray(inertia_origin, dtype=float) - parallel_axis_shift(mass, com)


def inertia_matrix(six: np.ndarray) -> np.ndarray:
    """The symmetric 3×3 inertia from ``(I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)`` (θ[4:10]).

    A stack of them, shape (..., 6), gives a stack of matrices, shape (..., 3, 3).
    """
    six = np.asarray(six, dtype=float)
    return six[..., [0, 1, 2, 1, 3, 4, 2, 4, 5]].reshape(*six.shape[:-1], 3, 3)


def inertia_vector(inertia: np.ndarray) -> np.ndarray:
    """``(I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)`` of a 3×3 inertia (upper triangle)."""
    a = np.asarray(inertia, dtype=float)
    return np.array([a[i, j] for i, j in INERTIA_INDEX])


def inertial_vector(mass: float, com: np.ndarray, inertia_com: np.ndarray) -> np.ndarray:
    """The ten inertial parameters θ = (m, m c, I_o) of a body given about its centre of mass."""
    c = np.asarray(com, dtype=float)
    io = inertia_about_origin(mass, c, inertia_com)
    return np.concatenate([[float(mass)], float(mass) * c, inertia_vector(io)])


def regressor(
    acceleration: np.ndarray,
    angular_velocity: np.ndarray,
    angular_acceleration: np.ndarray,
    gravity: np.ndarray,
) -> np.ndarray:
    """The single-sensor regressor φ of (2.5), shape (T, 6, 10).

    Parameters
    ----------
    acceleration : ndarray, shape (T, 3)
        Acceleration ``p̈`` of the sensor origin, sensor axes (m/s²).
    angular_velocity, angular_acceleration : ndarray, shape (T, 3)
        ``ω`` and ``ω̇`` of the load, sensor axes.
    gravity : ndarray, shape (T, 3)
        Gravity in sensor axes (m/s²).

    Returns
    -------
    ndarray, shape (T, 6, 10)
        Rows ``(f_x, f_y, f_z, n_x, n_y, n_z)`` of the wrench that the sensor applies to the
        load, columns in the order of :data:`loadid_cli.types.PARAMETER_NAMES`.

    Notes
    -----
    With ``a = p̈ - g`` and the inertia ``I`` about the sensor origin (2.2)–(2.3)::

        f = m a + (S(ω̇) + S(ω) S(ω)) (m c)
        n = I ω̇ + ω × (I ω) + (m c) × a = ([.ω̇] + S(ω)[.ω]) vech(I) - S(a) (m c)

    References
    ----------
    .. [1] C. G. Atkeson, C. H. An, J. M. Hollerbach, "Estimation of inertial parameters of
       manipulator loads and links", IJRR 5(3), 1986.
    """
    a = np.asarray(acceleration, dtype=float) - np.asarray(gravity, dtype=float)
    w = np.asarray(angular_velocity, dtype=float)
    dw = np.asarray(angular_acceleration, dtype=float)
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    bx, by, bz = dw[..., 0], dw[..., 1], dw[..., 2]
    phi = np.zeros(a.shape[:-1] + (6, 10))
    phi[..., 0, 0], phi[..., 1, 0], phi[..., 2, 0] = ax, ay, az
    # S(ω̇) + S(ω)² with S(ω)² = ω ωᵀ − |ω|² I₃
    wxx, wyy, wzz = wx * wx, wy * wy, wz * wz
    phi[..., 0, 1] = -(wyy + wzz)
    phi[..., 0, 2] = wx * wy - bz
    phi[..., 0, 3] = wx * wz + by
    phi[..., 1, 1] = wx * wy + bz
    phi[..., 1, 2] = -(wxx + wzz)
    phi[..., 1, 3] = wy * wz - bx
    phi[..., 2, 1] = wx * wz - by
    phi[..., 2, 2] = wy * wz + bx
    phi[..., 2, 3] = -(wxx + wyy)
    # −S(a)
    phi[..., 3, 2], phi[..., 3, 3] = az, -ay
    phi[..., 4, 1], phi[..., 4, 3] = -az, ax
    phi[..., 5, 1], phi[..., 5, 2] = ay, -ax
    # [.ω̇] + S(ω)[.ω], columns (I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)
    phi[..., 3, 4:] = np.stack([bx, by - wx * wz, bz + wx * wy, -wy * wz,
                                wyy - wzz, wy * wz], axis=-1)
    phi[..., 4, 4:] = np.stack([wx * wz, bx + wy * wz, wzz - wxx, by, bz - wx * wy,
                                -wx * wz], axis=-1)
    phi[..., 5, 4:] = np.stack([-wx * wy, wxx - wyy, bx - wy * wz, wx * wy, by + wx * wz,
                                bz], axis=-1)
    return phi


#: Number of kinematic basis functions ``u`` of :func:`regressor_basis`.
BASIS_SIZE = 12


def regressor_basis(
    acceleration: np.ndarray,
    angular_velocity: np.ndarray,
    angular_acceleration: np.ndarray,
    gravity: np.ndarray,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """The twelve functions of the kinematics that every entry of φ is a combination of.

    Parameters
    ----------
    acceleration, angular_velocity, angular_acceleration, gravity : ndarray, shape (T, 3)
        As for :func:`regressor`.
    out : ndarray, shape (T, ≥12), optional
        Written in its first twelve columns (a view of a larger buffer is fine).

    Returns
    -------
    ndarray, shape (T, 12)
        ``u = (a_x, a_y, a_z, ω̇_x, ω̇_y, ω̇_z, ω_x², ω_y², ω_z², ω_xω_y, ω_xω_z, ω_yω_z)`` with
        ``a = p̈ − g``.

    Notes
    -----
    The regressor (2.5) is linear in ``a`` and ``ω̇`` and quadratic in ``ω``, so
    ``φ_k = L u_k`` with a constant (6, 10, 12) tensor ``L`` of small integers
    (:func:`basis_coefficients`). Sums over samples of products of regressor rows and
    measurements are then linear maps of the second moments of ``[u, h, 1]``: the batch
    estimator accumulates a 25 × 25 matrix for two sensors instead of the regressor.
    """
    a = np.asarray(acceleration, dtype=float)
    u = np.empty(a.shape[:-1] + (BASIS_SIZE,)) if out is None else out[..., :BASIS_SIZE]
    np.subtract(a, gravity, out=u[..., 0:3])
    u[..., 3:6] = angular_acceleration
    w = np.asarray(angular_velocity, dtype=float)
    np.multiply(w, w, out=u[..., 6:9])
    np.multiply(w[..., 0], w[..., 1], out=u[..., 9])
    np.multiply(w[..., 0], w[..., 2], out=u[..., 10])
    np.multiply(w[..., 1], w[..., 2], out=u[..., 11])
    return u


def _basis_coefficients() -> np.ndarray:
    """``L`` of ``φ = L u``, read off :func:`regressor` itself (it is exact in small integers).

    ``a`` and ``ω̇`` enter linearly: unit vectors give their columns; ``ω`` quadratically:
    ``ω = e_i`` gives the ``ω_i²`` column and ``ω = e_i + e_j`` minus both gives ``ω_iω_j``.
    """
    eye, zero = np.eye(3), np.zeros((1, 3))

    def phi(acc=zero, w=zero, dw=zero):
        return regressor(acc, w, dw, zero)[0]

    cols = [phi(acc=eye[i : i + 1]) for i in range(3)]
    cols += [phi(dw=eye[i : i + 1]) for i in range(3)]
    sq = [phi(w=eye[i : i + 1]) for i in range(3)]
    cols += sq
    for i, j in ((0, 1), (0, 2), (1, 2)):
        cols.append(phi(w=eye[i : i + 1] + eye[j : j + 1]) - sq[i] - sq[j])
    return np.stack(cols, axis=-1)


_BASIS = _basis_coefficients()


def basis_coefficients() -> np.ndarray:
    """The constant tensor ``L`` (6, 10, 12) with ``φ_k = L u_k`` (:func:`regressor_basis`)."""
    return _BASIS.copy()


def _wrenches(recording: Recording, names: tuple[str, ...], index: slice | np.ndarray,
              channel_major: bool = False) -> np.ndarray:
    """``[f₁ τ₁ f₂ τ₂ …]`` of the sensors ``names`` at ``index``, (T, 6N), written once;
    with ``channel_major`` the transpose of a C-ordered (6N, T) array (the same numbers)."""
    sensors = [recording.sensor(n) for n in names]
    first = sensors[0].force[index]
    shape = (first.shape[0], 6 * len(sensors))
    h = np.empty(shape[::-1]).T if channel_major else np.empty(shape)
    for i, s in enumerate(sensors):
        h[:, 6 * i : 6 * i + 3] = first if i == 0 else s.force[index]
        h[:, 6 * i + 3 : 6 * i + 6] = s.torque[index]
    return h


def default_model_kind(n_sensors: int) -> str:
    """``single`` for one sensor, ``net`` for several (unbiased by internal wrenches)."""
    return "single" if n_sensors == 1 else "net"


@dataclass(frozen=True)
class LinearModel:
    """A linear measurement model ``y_k = Φ_k θ + e_k`` built from a recording.

    Attributes
    ----------
    kind : {'single', 'stacked', 'net'}
        ``single``: the reference sensor alone (2.4, 2.8). ``stacked``: every sensor's wrench
        in its own frame, ``h = G₁⁺ φ θ + h̄`` (2.11), which assumes no internal wrench.
        ``net``: the sum of all wrenches moved into the reference frame, ``G₁ h = φ θ + h̄₀``;
        internal wrenches cancel, and only the lumped offset ``h̄₀ = G₁ h̄`` is identifiable.
    reference : str
        Reference sensor; θ is about its origin, in its axes.
    sensors : tuple of str
        Sensors used, the reference first.
    offsets : bool
        Whether offset parameters are appended.
    parameter_names, output_names : tuple of str
        Names of the columns of Φ and of the rows of y.
    grasp : GraspGeometry
        Relative poses of the sensors used by the wrench transforms.
    """

    kind: str
    reference: str
    sensors: tuple[str, ...]
    offsets: bool
    parameter_names: tuple[str, ...]
    output_names: tuple[str, ...]
    grasp: GraspGeometry

    @property
    def n_parameters(self) -> int:
        return len(self.parameter_names)

    @property
    def n_outputs(self) -> int:
        return len(self.output_names)

    @property
    def offset_groups(self) -> tuple[str, ...]:
        """Owners of offset parameters: sensor names, or ``('lumped',)`` for ``net``."""
        if not self.offsets:
            return ()
        return ("lumped",) if self.kind == "net" else self.sensors

    def measurements(self, recording: Recording, index: slice | np.ndarray = slice(None),
                     *, channel_major: bool = False):
        """The measurement vectors ``y``, shape (T, n_outputs).

        With ``channel_major`` the single and stacked models' ``y`` is Fortran-ordered (each
        channel contiguous: what the noise estimate and the internal-wrench check read, where
        a channel of a C-ordered array is a strided walk over all of it); the same numbers.
        """
        h = _wrenches(recording, self.sensors, index, channel_major)
        if self.kind != "net":  # single: the reference's wrench; stacked: all of them
            return h
        xs = self.grasp.transforms
        return sum(h[:, 6 * i : 6 * i + 6] @ x.T
                   for i, x in zip(range(len(self.sensors)), xs, strict=True))

    def regressor_rows(
        self,
        kinematics: ReferenceKinematics,
        index: slice | np.ndarray = slice(None),
        sigma: np.ndarray | None = None,
    ) -> np.ndarray:
        """The model's regressor Φ over the samples ``index``, (T, n_outputs, n_parameters).

        Parameters
        ----------
        kinematics : ReferenceKinematics
        index : slice or ndarray, optional
            The samples.
        sigma : ndarray, shape (n_outputs,), optional
            When given, row ``j`` of every Φ_k is divided by ``sigma[j]`` (the whitened
            regressor of a weighted fit), at no extra pass over Φ.

        Notes
        -----
        Every entry of φ is a fixed combination of the twelve basis functions ``u`` of
        :func:`regressor_basis` (``φ_k = L u_k``), and so is ``G₁⁺ φ`` of the stacked model
        (2.11), the measured wrenches being the minimum-norm distribution of the net wrench.
        Φ is therefore one matrix product ``u B`` with ``B = (G₁⁺) L`` (one GEMM over all
        samples instead of a 6 × 10 product per sample), plus the constant offset columns.
        ``tests/test_models.py`` checks it against :func:`regressor` and the explicit
        ``G₁⁺ φ``.
        """
        return self.rows_from_basis(self.basis_functions(kinematics, index), sigma)

    def rows_from_basis(self, u: np.ndarray, sigma: np.ndarray | None = None) -> np.ndarray:
        """:meth:`regressor_rows` of the samples whose basis functions are ``u`` (T, 12)."""
        coef, scale = self.regressor_coefficients(sigma)
        m, p = self.n_outputs, self.n_parameters
        phi = np.empty((u.shape[0], m, p))  # owned, so that callers may work on it in place
        np.matmul(u, coef.reshape(BASIS_SIZE, m * p), out=phi.reshape(u.shape[0], m * p))
        if self.offsets:
            phi[:, np.arange(m), 10 + np.arange(m)] = scale
        return phi

    def regressor_coefficients(self, sigma: np.ndarray | None = None
                               ) -> tuple[np.ndarray, np.ndarray]:
        """``C`` (12, n_outputs, n_parameters) and ``s`` (n_outputs,) with, for every sample,
        ``Φ_k[j, q] = Σ_a u_ka C[a, j, q]`` (``q`` < 10) and ``Φ_k[j, 10 + j] = s_j`` (the
        offsets), rows divided by ``sigma`` when given (:meth:`regressor_rows`)."""
        m, p = self.n_outputs, self.n_parameters
        coef = np.zeros((BASIS_SIZE, m, p))
        coef[:, :, :10] = self._linear().transpose(2, 0, 1)
        scale = np.ones(m) if sigma is None else 1.0 / np.asarray(sigma, dtype=float)
        coef *= scale[None, :, None]
        return coef, scale

    def predict(
        self,
        kinematics: ReferenceKinematics,
        theta: np.ndarray,
        index: slice | np.ndarray = slice(None),
    ) -> np.ndarray:
        """The model's measurements ``Φ_k θ`` over the samples ``index``, (T, n_outputs).

        Notes
        -----
        ``Φ_k θ = (B θ)ᵀ u_k`` (see :meth:`regressor_rows`): a (T, 12) by (12, n_outputs)
        product, without forming Φ, whose (T, n_outputs, n_parameters) array is 20 times
        larger.
        """
        theta = np.asarray(theta, dtype=float)
        u = self.basis_functions(kinematics, index)
        out = u @ np.einsum("jps,p->sj", self._linear(), theta[:10])
        if self.offsets:
            out += theta[10:]
        return out

    def basis_functions(self, kinematics: ReferenceKinematics,
                        index: slice | np.ndarray = slice(None)) -> np.ndarray:
        """The twelve basis functions ``u`` (T, 12) of the samples ``index``
        (:func:`regressor_basis`): every regressor row is a linear map of them."""
        return regressor_basis(
            kinematics.acceleration[index],
            kinematics.angular_velocity[index],
            kinematics.angular_acceleration[index],
            kinematics.gravity[index],
        )

    def _linear(self) -> np.ndarray:
        """``L`` (6, 10, 12) of :func:`regressor_basis`, or ``G₁⁺ L`` (6N, 10, 12), stacked."""
        if self.kind == "stacked":
            return np.einsum("ja,aps->jps", np.linalg.pinv(self.grasp.grasp_matrix), _BASIS)
        return _BASIS

    def with_kind(self, kind: str) -> LinearModel:
        """The model of another ``kind`` on the same sensors, grasp and offsets choice."""
        if kind not in MODEL_KINDS:
            raise OptionError(f"model must be one of {MODEL_KINDS}, not {kind!r}")
        return _assemble(kind, self.reference, self.offsets, self.grasp)

    def basis_maps(self, n_wrench_sensors: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Linear maps from ``z = [u, h, 1]`` to the model's regressor rows and measurements.

        Parameters
        ----------
        n_wrench_sensors : int, optional
            Number of wrenches in ``h``: those of :attr:`grasp` ``.names`` in order, force
            then torque (default all of them).

        Returns
        -------
        b : ndarray, shape (n_outputs, n_parameters, d)
            Row ``j`` of the regressor is ``Φ_kj = b[j] z_k``.
        q : ndarray, shape (n_outputs, d)
            Measurement ``j`` is ``y_kj = q[j] · z_k``.

        Notes
        -----
        ``u`` is :func:`regressor_basis` (12 functions of the kinematics), ``h`` the stacked
        wrenches and the constant 1 carries the offsets; ``d = 12 + 6 N + 1``.
        """
        n_all = len(self.grasp.names) if n_wrench_sensors is None else n_wrench_sensors
        d = BASIS_SIZE + 6 * n_all + 1
        m, p = self.n_outputs, self.n_parameters
        lin = self._linear()
        b = np.zeros((m, p, d))
        b[:, :10, :BASIS_SIZE] = lin
        if self.offsets:
            b[np.arange(m), 10 + np.arange(m), d - 1] = 1.0
        q = np.zeros((m, d))
        h0 = BASIS_SIZE
        if self.kind == "net":
            q[:, h0 : h0 + 6 * len(self.sensors)] = self.grasp.grasp_matrix
        else:
            q[:, h0 : h0 + m] = np.eye(m)
        return b, q

    def system(
        self,
        recording: Recording,
        kinematics: ReferenceKinematics,
        index: slice | np.ndarray = slice(None),
    ) -> tuple[np.ndarray, np.ndarray]:
        """Regressor and measurements over the samples ``index``.

        Returns
        -------
        phi : ndarray, shape (T, n_outputs, n_parameters)
        y : ndarray, shape (T, n_outputs)
        """
        return self.regressor_rows(kinematics, index), self.measurements(recording, index)

    def internal_wrench(
        self, recording: Recording, index: slice | np.ndarray = slice(None)
    ) -> np.ndarray:
        """The part of the stacked sensor wrenches in the null space of G₁, shape (T, 6N).

        Notes
        -----
        ``(I - G₁⁺ G₁) h`` is the internal (squeezing) wrench that no net wrench explains. The
        stacked model (2.11) is unbiased only if it is constant (then the offsets absorb it).
        """
        return _wrenches(recording, self.sensors, index) @ self.internal_projection().T

    def internal_projection(self) -> np.ndarray:
        """``I − G₁⁺ G₁`` (6N, 6N): the map of the stacked wrenches to their internal part
        (:meth:`internal_wrench`)."""
        g = self.grasp.grasp_matrix
        return np.eye(g.shape[1]) - np.linalg.pinv(g) @ g


def build_model(
    recording: Recording,
    kind: str | None = None,
    offsets: bool = True,
    grasp: GraspGeometry | None = None,
) -> LinearModel:
    """Build the model ``kind`` for ``recording`` (default: :func:`default_model_kind`).

    Parameters
    ----------
    recording : Recording
    kind : {'single', 'stacked', 'net'}, optional
    offsets : bool
        Append the offset parameters (2.8): six per sensor, or six lumped ones for ``net``.
    grasp : GraspGeometry, optional
        Relative poses to use; measured from the recording by default.
    """
    n = len(recording.sensors)
    kind = kind or default_model_kind(n)
    if kind not in MODEL_KINDS:
        raise OptionError(f"model must be one of {MODEL_KINDS}, not {kind!r}")
    return _assemble(kind, recording.reference, offsets, grasp or grasp_geometry(recording))


def _assemble(kind: str, reference: str, offsets: bool, grasp: GraspGeometry) -> LinearModel:
    """The :class:`LinearModel` of ``kind`` on the sensors of ``grasp``."""
    sensors = grasp.names if kind != "single" else grasp.names[:1]
    if kind == "single":
        outputs = tuple(f"{sensors[0]}.{a}" for a in _WRENCH_AXES)
    elif kind == "stacked":
        outputs = tuple(f"{s}.{a}" for s in sensors for a in _WRENCH_AXES)
    else:
        outputs = tuple(f"net.{a}" for a in _WRENCH_AXES)
    names = PARAMETER_NAMES
    if offsets:
        if kind == "net":
            names = names + tuple(f"lumped/{a}" for a in OFFSET_AXES)
        else:
            names = names + tuple(x for s in sensors for x in offset_names(s))
    return LinearModel(
        kind=kind,
        reference=reference,
        sensors=sensors,
        offsets=offsets,
        parameter_names=names,
        output_names=outputs,
        grasp=grasp,
    )
