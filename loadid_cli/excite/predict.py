"""The predicted information of a motion: standard errors before the experiment is run.

The grasp, the noise of every sensor, a nominal load and the measurement model make an
:class:`ExcitationSetup`. For any motion of the reference frame {1}, :func:`predict` builds the
model's regressor exactly as the estimator does, whitens every channel by its noise
deviation, scales the columns by the estimator's physical scales and returns the predicted
covariance, standard errors, observability, ``σ_min`` and the index ``O`` (2.23).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import LoadidError
from ..estimators.base import QUANTITY_ROWS, inertial_quantities, make_problem, quantities_jacobian
from ..estimators.core import load_scales, parameter_scales
from ..frames import GraspGeometry, ReferenceKinematics, wrench_transform
from ..identifiability import DEFAULT_THRESHOLD, PARTICIPATION_TOLERANCE, judge_directions
from ..models import MODEL_KINDS, LinearModel, inertial_vector
from ..observability import observability_index
from ..types import STANDARD_GRAVITY, Recording, SensorStream
from .fourier import MotionSamples

__all__ = [
    "ExcitationError",
    "ExcitationSetup",
    "Prediction",
    "make_setup",
    "theta_from_load",
    "box_inertia",
    "motion_kinematics",
    "predict",
    "channel_noise_model",
    "setup_scales",
    "inertia_floor",
    "inertia_floors",
    "InertiaFloor",
]


class ExcitationError(LoadidError):
    """An excitation design cannot be set up or solved (bad limits, period, load)."""


def theta_from_load(mass: float, com: np.ndarray, inertia_com: np.ndarray) -> np.ndarray:
    """θ = (m, m c, I about the origin of {1}) from the mass, the com and the inertia about it.

    Notes
    -----
    Parallel-axis theorem: ``I_O = I_c + m (cᵀc I₃ − c cᵀ)``.
    """
    return inertial_vector(mass, com, inertia_com)


def box_inertia(mass: float, size: np.ndarray) -> np.ndarray:
    """Inertia about the centre of a uniform box of sides ``size`` (its axes = {1} axes)."""
    x, y, z = (float(v) for v in size)
    return mass / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])


@dataclass(frozen=True)
class ExcitationSetup:
    """Everything a prediction needs besides the motion.

    Attributes
    ----------
    source : str
        Where the grasp came from (a scenario or a log), for messages.
    model : LinearModel
        The measurement model (its grasp holds the sensors' relative poses).
    noise_std : ndarray, shape (N, 6)
        White-noise deviation of every wrench axis of every sensor (model's sensor order).
    theta : ndarray, shape (10,)
        Nominal inertial parameters.
    gravity : ndarray, shape (3,)
        World gravity (m/s²).
    position0 : ndarray, shape (3,)
        Origin of {1} at rest, world (m).
    rotation0 : ndarray, shape (3, 3)
        Rotation of {1} at rest.
    rate : float
        Sample rate of the log that the prediction is for (Hz).
    scales : ndarray, shape (p,)
        The estimator's physical scales of the parameters for this load and grasp (its column
        scaling, ``load_scales``).
    judge_scales : ndarray, shape (p,)
        The scales that the estimator judges a parameter's standard error against
        (``parameter_scales``): a parameter is a number when its standard error is at most
        ``threshold`` times this.
    all_sensors : tuple of str
        Every sensor of the grasp (the model may use the reference only).
    all_noise_std : ndarray, shape (N_all, 6)
    """

    source: str
    model: LinearModel
    noise_std: np.ndarray
    theta: np.ndarray
    gravity: np.ndarray
    position0: np.ndarray
    rotation0: np.ndarray
    rate: float
    scales: np.ndarray
    judge_scales: np.ndarray
    all_sensors: tuple[str, ...] = ()
    all_noise_std: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))

    @property
    def grasp(self) -> GraspGeometry:
        return self.model.grasp

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return self.model.parameter_names


def make_setup(  # noqa: PLR0913 - the grasp arrays, then keyword-only settings
    names: tuple[str, ...],
    positions: np.ndarray,
    rotations: np.ndarray,
    noise_std: np.ndarray,
    theta: np.ndarray,
    *,
    kind: str | None = None,
    offsets: bool = True,
    gravity: np.ndarray | None = None,
    pose0: tuple[np.ndarray, np.ndarray] | None = None,
    rate: float = 100.0,
    source: str = "<setup>",
) -> ExcitationSetup:
    """Build an :class:`ExcitationSetup` from the grasp and the noise.

    Parameters
    ----------
    names : tuple of str
        Sensor names, the reference first.
    positions, rotations : ndarray, shapes (N, 3) and (N, 3, 3)
        ``r_1i`` and ``R_1i`` of every sensor in {1} (the reference's are zero and identity).
    noise_std : ndarray, shape (N, 6)
        Noise deviation of every wrench axis.
    theta : ndarray, shape (10,)
        Nominal inertial parameters (:func:`theta_from_load`).
    kind : {'single', 'stacked', 'net'}, optional
        Default: ``single`` for one sensor, ``net`` for several (as ``loadid estimate``).
    offsets : bool
    gravity : ndarray, shape (3,), optional
        Default (0, 0, −9.81).
    pose0 : (position, rotation), optional
        Pose of {1} at rest (default: origin, identity).
    rate : float
        Sample rate of the predicted log (Hz).

    Raises
    ------
    ExcitationError
        For an unknown model, a bad shape, a non-positive mass or noise.
    """
    n = len(names)
    positions = np.asarray(positions, dtype=float).reshape(n, 3)
    rotations = np.asarray(rotations, dtype=float).reshape(n, 3, 3)
    noise_std = np.asarray(noise_std, dtype=float).reshape(n, 6)
    theta = np.asarray(theta, dtype=float).reshape(10)
    if kind is not None and kind not in MODEL_KINDS:
        raise ExcitationError(f"model must be one of {', '.join(MODEL_KINDS)}, not {kind!r}")
    if not theta[0] > 0:
        raise ExcitationError(f"nominal mass must be positive, not {theta[0]:g} kg")
    if not np.all(np.isfinite(noise_std)) or np.any(noise_std <= 0):
        raise ExcitationError(f"{source}: the noise deviation of every wrench axis must be "
                              "positive; a noise-free sensor has no finite standard error")
    gravity = STANDARD_GRAVITY.copy() if gravity is None else np.asarray(gravity, float)
    p0, r0 = pose0 if pose0 is not None else (np.zeros(3), np.eye(3))
    p0, r0 = np.asarray(p0, dtype=float), np.asarray(r0, dtype=float)
    rec = _static_recording(names, positions, rotations, theta, gravity, (p0, r0), rate,
                            source)
    problem = make_problem(rec, model=kind, offsets=offsets)
    model = problem.model
    full = np.concatenate([theta, np.zeros(model.n_parameters - 10)])
    order = [names.index(s) for s in model.sensors]
    return ExcitationSetup(
        source=source, model=model, noise_std=noise_std[order], theta=theta,
        gravity=gravity, position0=p0, rotation0=r0, rate=float(rate),
        scales=load_scales(problem, full), judge_scales=parameter_scales(problem, full),
        all_sensors=tuple(names), all_noise_std=noise_std,
    )


def _static_recording(names, positions, rotations, theta, gravity, pose0, rate, source
                      ) -> Recording:
    """Three samples of the load held still at the rest pose, wrenches shared by ``G⁺``.

    The model and the physical scales are then built by the estimator's own code
    (:func:`~loadid_cli.estimators.base.make_problem`,
    :func:`~loadid_cli.estimators.core.load_scales`), from what its sensors would read.
    """
    p0, r0 = pose0
    g1 = r0.T @ gravity
    net = np.concatenate([-theta[0] * g1, -np.cross(theta[1:4], g1)])
    xs = wrench_transform(rotations, positions)
    share = np.linalg.pinv(np.concatenate(list(xs), axis=1)) @ net
    t = np.arange(3) / rate
    sensors = []
    for i, (name, pos, rot) in enumerate(zip(names, positions, rotations, strict=True)):
        r_w = r0 @ rot
        sensors.append(SensorStream(
            name=name, force=np.tile(share[6 * i : 6 * i + 3], (3, 1)),
            torque=np.tile(share[6 * i + 3 : 6 * i + 6], (3, 1)),
            position=np.tile(p0 + r0 @ pos, (3, 1)),
            rotation=Rotation.from_matrix(np.stack([r_w] * 3)),
            linear_velocity=np.zeros((3, 3)), angular_velocity=np.zeros((3, 3)),
            linear_acceleration=np.zeros((3, 3)), angular_acceleration=np.zeros((3, 3)),
        ))
    return Recording(t=t, sensors=tuple(sensors), reference=names[0], gravity=gravity,
                     source=source)


def channel_noise_model(setup: ExcitationSetup) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel noise deviation of the model's measurements and their covariance.

    Returns
    -------
    sigma : ndarray, shape (r,)
        What the estimator's weights converge to (third differences of white noise).
    cov : ndarray, shape (r, r)
        The full covariance of one sample's measurement noise.

    Notes
    -----
    ``single``: ``diag(σ₁²)``; ``stacked``: ``blockdiag(diag(σᵢ²))``; ``net``:
    ``Σᵢ Xᵢ diag(σᵢ²) Xᵢᵀ`` with the wrench transforms ``Xᵢ`` of the grasp.
    """
    model = setup.model
    var = setup.noise_std**2
    if model.kind == "single":
        cov = np.diag(var[0])
    elif model.kind == "stacked":
        cov = np.zeros((6 * len(var), 6 * len(var)))
        for i, v in enumerate(var):
            cov[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] = np.diag(v)
    else:
        xs = wrench_transform(model.grasp.rotations, model.grasp.positions)
        cov = np.einsum("nij,nj,nkj->ik", xs, var, xs)
    return np.sqrt(np.diag(cov)), cov


def setup_scales(setup: ExcitationSetup) -> np.ndarray:
    """The estimator's physical scales for the nominal load (``load_scales`` of the estimator,
    from the static wrenches of the nominal load and the nominal θ as the rough estimate)."""
    return setup.scales


def motion_kinematics(motion: MotionSamples, gravity: np.ndarray) -> ReferenceKinematics:
    """The regressor's inputs for a motion of {1}: its kinematics in its own axes."""
    rt = np.swapaxes(motion.rotation, -1, -2)
    g = np.broadcast_to(np.asarray(gravity, dtype=float), motion.velocity.shape)

    def body(v: np.ndarray) -> np.ndarray:
        return np.einsum("...ij,...j->...i", rt, v)

    return ReferenceKinematics(
        acceleration=body(motion.acceleration),
        angular_velocity=body(motion.angular_velocity),
        angular_acceleration=body(motion.angular_acceleration),
        gravity=body(g),
        derived=False,
    )


@dataclass(frozen=True)
class Prediction:
    """Predicted precision of an estimate from a motion (see :func:`predict`).

    Attributes
    ----------
    parameter_names : tuple of str
    scales : ndarray, shape (p,)
        The scales the estimator judges standard errors against (``parameter_scales``).
    covariance : ndarray, shape (p, p)
        Predicted covariance of the batch estimate (physical units).
    std, relative_std : ndarray, shape (p,)
        Standard errors, and the same in units of the scales.
    observable : ndarray of bool, shape (p,)
        As the estimator judges it: no weight on an undetermined direction, and a standard
        error at most ``threshold`` scales.
    singular_values : ndarray, shape (p,)
        Of the whitened regressor with scaled columns; ``1/σ`` is a direction's relative
        standard error.
    logdet : float
        ``log det`` of the whitened, scaled information matrix.
    O : float
        The observability index (2.23) of the raw regressor (SI units, no weights).
    n_samples : int
    inertia_com_std : ndarray, shape (3, 3)
        First-order standard errors of the inertia about the centre of mass.
    largest_moment : float
        The largest principal moment of the nominal inertia about the centre of mass.
    """

    parameter_names: tuple[str, ...]
    scales: np.ndarray
    covariance: np.ndarray
    std: np.ndarray
    relative_std: np.ndarray
    observable: np.ndarray
    singular_values: np.ndarray
    logdet: float
    O: float  # noqa: E741, N815 - the report's symbol
    n_samples: int
    inertia_com_std: np.ndarray
    largest_moment: float

    @property
    def sigma_min(self) -> float:
        return float(self.singular_values[-1])

    @property
    def worst_relative_std(self) -> float:
        return float(np.max(self.relative_std))

    @property
    def worst_se(self) -> float:
        """The ``worst-se`` criterion: the largest standard error relative to its judging
        scale, over the parameters and the entries of the inertia about the com (judged
        against the inertia's scale)."""
        inertia = np.array([n.startswith("I_") for n in self.parameter_names])
        com = self.worst_inertia_std / float(np.max(self.scales[inertia])) if inertia.any() \
            else 0.0
        return max(self.worst_relative_std, com)

    @property
    def worst_inertia_std(self) -> float:
        """Largest standard error of an entry of the inertia about the com (kg·m²)."""
        return float(np.max(self.inertia_com_std))

    @property
    def unobservable(self) -> tuple[str, ...]:
        return tuple(n for n, o in zip(self.parameter_names, self.observable, strict=True)
                     if not o)

    def to_dict(self) -> dict:
        names = self.parameter_names
        return {
            "n_samples": self.n_samples,
            "std": dict(zip(names, self.std, strict=True)),
            "relative_std": dict(zip(names, self.relative_std, strict=True)),
            "scales": dict(zip(names, self.scales, strict=True)),
            "unobservable": list(self.unobservable),
            "worst_relative_std": self.worst_relative_std,
            "worst_se": self.worst_se,
            "inertia_com_std": self.inertia_com_std,
            "worst_inertia_com_std": self.worst_inertia_std,
            "largest_principal_moment": self.largest_moment,
            "sigma_min": self.sigma_min,
            "singular_values": self.singular_values,
            "logdet": self.logdet,
            "O": self.O,
        }


def inertia_com_jacobian(theta10: np.ndarray) -> np.ndarray:
    """``∂ vec(I_c) / ∂θ``, shape (9, 10), of the inertia about the com (central differences).

    Notes
    -----
    ``I_c = I_o − ((mc)ᵀ(mc) I₃ − (mc)(mc)ᵀ)/m``: an error of the first moments moves the
    inertia about the com by about ``2|c|`` times as much.
    """
    h = 1e-6 * np.maximum(np.abs(theta10), 1e-3)
    return quantities_jacobian(theta10, h)[QUANTITY_ROWS["inertia_com"]]


def _inertia_com_std(theta10: np.ndarray, cov10: np.ndarray) -> np.ndarray:
    """Delta-method standard errors of the inertia about the com."""
    jac = inertia_com_jacobian(theta10)
    var = np.einsum("ij,jk,ik->i", jac, cov10, jac)
    return np.sqrt(np.maximum(var, 0.0)).reshape(3, 3)


#: ``estimator``: each channel divided by its noise deviation, as ``loadid estimate`` does;
#: ``full``: the inverse of the full noise covariance of the channels (generalised least
#: squares, the Cramér–Rao bound of the linear model).
WEIGHTINGS = ("estimator", "full")


def information(setup: ExcitationSetup, kin: ReferenceKinematics, weighting: str = "estimator"
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Whitened information ``Σ AₖᵀAₖ``, the noise "meat" ``Σ AₖᵀC̃Aₖ`` and the raw Gram.

    ``Aₖ = W Φₖ`` with ``W = diag(1/σ)`` the estimator's channel weights and ``C̃ = W C W``
    the whitened noise covariance of one sample (not diagonal for the net model). With
    ``weighting='full'`` both are ``Σ AₖᵀC̃⁻¹Aₖ``: the information of generalised least
    squares, whose covariance is its inverse.
    """
    sigma, cov = channel_noise_model(setup)
    phi = setup.model.regressor_rows(kin)
    a = phi / sigma[None, :, None]
    ct = cov / sigma[:, None] / sigma[None, :]
    if weighting == "full":
        info = np.einsum("tmi,mn,tnj->ij", a, np.linalg.inv(ct), a)
        gram = np.einsum("tmi,tmj->ij", phi, phi)
        return info, info, gram
    info = np.einsum("tmi,tmj->ij", a, a)
    meat = np.einsum("tmi,mn,tnj->ij", a, ct, a)
    gram = np.einsum("tmi,tmj->ij", phi, phi)
    return info, meat, gram


def predict(setup: ExcitationSetup, kin: ReferenceKinematics, *,
            threshold: float = DEFAULT_THRESHOLD, weighting: str = "estimator") -> Prediction:
    """Predicted standard errors of a batch estimate from a motion's kinematics.

    Parameters
    ----------
    setup : ExcitationSetup
    kin : ReferenceKinematics
        The reference frame's kinematics at the log's samples (:func:`motion_kinematics`,
        or a real log's :func:`loadid_cli.frames.reference_kinematics`).
    threshold : float
        The estimator's threshold: the largest standard error, in units of
        ``setup.judge_scales``, of a parameter reported as a number.
    weighting : {'estimator', 'full'}
        ``estimator``: the standard errors that ``loadid estimate`` reports (per-channel
        weights, sandwich covariance). ``full``: those of generalised least squares with the
        full noise covariance of the channels, what an estimator that weights the net
        channels jointly would reach (the same as ``estimator`` for independent channels).

    Returns
    -------
    Prediction

    Notes
    -----
    With ``A = W Φ D`` (``D`` the physical scales) the estimate's covariance is the sandwich
    ``D (AᵀA)⁻¹ (Σₖ AₖᵀC̃Aₖ) (AᵀA)⁻¹ D``, which is ``D (AᵀA)⁻¹ D`` when the channels'
    noises are independent (single, stacked) and accounts for the correlation between the
    net model's channels otherwise. A parameter is observable when it has no weight on an
    undetermined direction (:func:`~loadid_cli.identifiability.judge_directions`) and its
    standard error is at most ``threshold`` times its judging scale, as the estimator
    reports it.
    """
    names = setup.parameter_names
    scales = setup_scales(setup)
    if weighting not in WEIGHTINGS:
        raise ExcitationError(f"weighting must be one of {', '.join(WEIGHTINGS)}, not "
                              f"{weighting!r}")
    info, meat, gram = information(setup, kin, weighting)
    fs = info * scales[:, None] * scales[None, :]
    ms = meat * scales[:, None] * scales[None, :]
    w, v = np.linalg.eigh(0.5 * (fs + fs.T))
    w = np.maximum(w, 0.0)
    factor = np.sqrt(w)[:, None] * v.T
    ident = judge_directions(factor / scales[None, :], scales, names, noise=1.0,
                             threshold=threshold, parameter_scales=setup.judge_scales)
    pos = w > w.max() * 1e-14 if w.max() > 0 else np.zeros_like(w, dtype=bool)
    inv = (v[:, pos] / w[pos]) @ v[:, pos].T
    cov_s = inv @ ms @ inv
    cov = scales[:, None] * cov_s * scales[None, :]
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    std[~_span(v, pos)] = np.inf  # not excited at all
    sv = np.sqrt(w[::-1])
    with np.errstate(divide="ignore"):
        logdet = float(np.sum(np.log(w))) if np.all(w > 0) else -np.inf
    n = int(kin.acceleration.shape[0])
    o_sv = np.sqrt(np.maximum(np.linalg.eigvalsh(gram)[::-1], 0.0))
    rank = int(np.sum(o_sv > o_sv[0] * max(gram.shape) * np.finfo(float).eps * n))
    ic = inertial_quantities(setup.theta)["inertia_com"]
    cov10 = np.where(np.isfinite(cov[:10, :10]), cov[:10, :10], 1e300)
    judge = setup.judge_scales
    determined = np.linalg.norm(ident.right_vectors[:, ident.rank:], axis=1) <= \
        PARTICIPATION_TOLERANCE if ident.rank < len(names) else np.ones(len(names), bool)
    return Prediction(
        parameter_names=names,
        scales=judge,
        covariance=cov,
        std=std,
        relative_std=std / judge,
        observable=determined & (std <= threshold * judge),
        singular_values=sv,
        logdet=logdet,
        O=observability_index(o_sv, n, rank),
        n_samples=n,
        inertia_com_std=_inertia_com_std(setup.theta, cov10),
        largest_moment=float(np.max(np.linalg.eigvalsh(0.5 * (ic + ic.T)))),
    )


def _span(v: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Parameters lying (to 1e-6) in the span of the excited directions ``v[:, pos]``."""
    null = v[:, ~pos]
    if null.size == 0:
        return np.ones(v.shape[0], dtype=bool)
    return np.linalg.norm(null, axis=1) < 1e-6


@dataclass(frozen=True)
class InertiaFloor:
    """Lower bounds on the standard errors of the principal-axis inertias (kg·m²).

    Attributes
    ----------
    best : ndarray, shape (3,)
        Cramér–Rao bound of ``I_xx``, ``I_yy``, ``I_zz`` each alone: every other parameter
        known, the full noise covariance of the channels (the best weighting), the whole
        ``|ω̇|`` budget on that one axis for the whole run.
    estimator : ndarray, shape (3,)
        The same with the estimator's weighting (each channel divided by its own noise
        deviation, the correlation between channels ignored).
    worst_best, worst_estimator : float
        Bounds on the largest of the three when they must be identified together: the
        three axes then share one ``|ω̇|`` budget, ``Σⱼ ω̇ⱼ² = |ω̇|² ≤ α²``.
    """

    best: np.ndarray
    estimator: np.ndarray
    worst_best: float
    worst_estimator: float

    def to_dict(self) -> dict:
        names = ("I_xx", "I_yy", "I_zz")
        return {"best_weighting": dict(zip(names, self.best, strict=True)),
                "estimator_weighting": dict(zip(names, self.estimator, strict=True)),
                "worst_of_three_best_weighting": self.worst_best,
                "worst_of_three_estimator_weighting": self.worst_estimator}


def _floor(tt: np.ndarray, omega: float, alpha: float, n_samples: int
           ) -> tuple[np.ndarray, float]:
    """Single-axis bounds and the shared-budget bound of the largest, for the metric ``tt``."""
    lam = float(np.max(np.linalg.eigvalsh(tt)))
    quad = np.sqrt(lam) * omega**2 / 2.0
    single = 1.0 / (np.sqrt(n_samples) * (np.sqrt(np.diag(tt)) * alpha + quad))
    shared = alpha / np.sqrt(np.sum(1.0 / np.diag(tt)))
    return single, float(1.0 / (np.sqrt(n_samples) * (shared + quad)))


def inertia_floors(setup: ExcitationSetup, omega: float, alpha: float, n_samples: int
                   ) -> InertiaFloor:
    """Lower bounds on the standard errors of I_xx, I_yy, I_zz under |ω| and |ω̇| limits.

    Parameters
    ----------
    setup : ExcitationSetup
    omega, alpha : float
        The limits on |ω| and |ω̇|.
    n_samples : int

    Returns
    -------
    InertiaFloor
        No motion within the limits gives a smaller standard error, even with every other
        parameter known.

    Notes
    -----
    The column of ``I_xx`` in the regressor has only torque rows, ``φ = (ω̇_x, ω_x ω_z,
    −ω_x ω_y)`` in {1} axes. With the torque block ``M`` of the inverse noise covariance
    (the best unbiased weighting), the information of ``I_xx`` alone is
    ``Σₖ φₖᵀ M φₖ ≤ (√(M_xx Σₖ ω̇ₓ²) + √(n λmax(M)) |ω|²max / 2)²`` by the triangle inequality
    in the M-norm (``|ω_x| √(ω_y² + ω_z²) ≤ |ω|²/2``), and ``Σₖ ω̇ₓ² ≤ n α²``. The bound is
    the Cramér–Rao bound of one parameter: no weighting and no motion beat it. For the three
    together, ``Σⱼ Σₖ ω̇ⱼ² ≤ n α²``: the largest of the three bounds is smallest when
    ``√(Mⱼⱼ Σₖ ω̇ⱼ²)`` is the same for all three, which gives ``α / √(Σⱼ 1/Mⱼⱼ)`` in place of
    ``√Mⱼⱼ α``. The estimator's weights are ``M = diag(1/σⱼ²)`` with ``σⱼ`` the deviation of
    the net torque channel ``j``; its standard error of one parameter from a one-axis motion
    is then ``σⱼ / √(Σₖ φₖ²)``, the ``estimator`` bound when the ``|ω|²`` terms vanish.
    """
    sigma, cov = channel_noise_model(setup)
    if setup.model.kind == "stacked":  # the rows see the inertia through G₁⁺: no bound here
        z = np.zeros(3)
        return InertiaFloor(z, z, 0.0, 0.0)
    best, worst_best = _floor(np.linalg.inv(cov)[3:, 3:], omega, alpha, n_samples)
    est, worst_est = _floor(np.diag(1.0 / sigma[3:6] ** 2), omega, alpha, n_samples)
    return InertiaFloor(best, est, worst_best, worst_est)


def inertia_floor(setup: ExcitationSetup, omega: float, alpha: float, n_samples: int
                  ) -> np.ndarray:
    """The Cramér–Rao bounds of I_xx, I_yy, I_zz each alone (``inertia_floors(...).best``)."""
    return inertia_floors(setup, omega, alpha, n_samples).best
