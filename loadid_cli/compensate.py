"""Payload compensation: the external (contact) wrench on the load from F/T logs.

Given the identified payload (θ and the sensor offsets), the wrench that the payload alone
needs at every sample is predicted with the estimator's own regressor (2.5) and conventions, and
the measured wrench is subtracted from it. What remains is the wrench that something else (a
contact, a hand, the environment) applies to the load.

Conventions
-----------
The measured wrench ``h_i`` of sensor ``i`` is the wrench that the sensor applies to the load, in
its own frame, with the offset ``h̄_i`` added (:mod:`loadid_cli.types`). For a free load::

    G₁ (h − h̄) = φ θ          (2.9–2.11: net wrench at the reference origin, reference axes)

With an external wrench ``w`` on the load (about the reference origin, in reference axes)
Newton–Euler gives ``G₁ (h − h̄) + w = φ θ``, so::

    w = φ θ + G₁ h̄ − G₁ h                       (net external wrench, always defined)
    w_i = (G₁⁺ φ θ)_i + h̄_i − h_i               (per sensor, stacked model 2.11)

``Σ X_1i w_i = w`` since ``G₁ G₁⁺ = I``. ``w`` needs only the lumped offset ``G₁ h̄``; the
per-sensor ``w_i`` need every sensor's offset and the distribution ``G₁⁺`` of the payload's
wrench (the minimum-norm split of the stacked model); they also carry the internal (squeezing)
wrench, which cancels in ``w``. For one sensor ``w`` is the sensor's compensated reading:
the contact wrench on the tool, as a gravity-compensation node reports it.
"""

from __future__ import annotations

import json
import math
import struct
import tomllib
from collections.abc import Iterator
from collections.abc import Mapping as _MappingABC
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import DataFormatError, EstimationError, OptionError
from .frames import (
    DerivativeSettings,
    GraspGeometry,
    grasp_geometry,
    reference_kinematics,
)
from .models import MODEL_KINDS, inertial_vector, regressor
from .priors import read_urdf
from .types import OFFSET_AXES, PARAMETER_NAMES, STANDARD_GRAVITY, Recording

__all__ = [
    "WRENCH_AXES",
    "PayloadParameters",
    "read_parameters",
    "Compensation",
    "compensate_recording",
    "ignored_reference",
    "predicted_net_wrench",
    "compensate",
    "Compensator",
    "net_noise_std",
    "external_columns",
    "write_compensated_csv",
    "write_recording_csv",
    "write_compensated_mcap",
]

WRENCH_AXES = ("fx", "fy", "fz", "tx", "ty", "tz")
_STATIC_NAMES = ("m", "mc_x", "mc_y", "mc_z")


# ------------------------------------------------------------------------------------------
# Parameters
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PayloadParameters:
    """The payload and the sensor offsets used to compensate a log.

    Attributes
    ----------
    theta : ndarray, shape (10,)
        ``(m, m c, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)`` about the reference sensor's origin, in
        its axes; NaN where the source says the parameter is unobservable (``null``).
    offsets : dict of str to ndarray, shape (6,)
        Offsets by owner: sensor names, and/or ``lumped`` (``G₁ h̄``, reference frame).
    reference : str or None
        The reference sensor θ is expressed in (None: the log's).
    model : str or None
        ``single``, ``stacked`` or ``net`` when the source is an estimate.
    sensors : tuple of str
        Sensors named by the source (empty when it names none).
    source : str
        The file read, for messages.
    combinations : tuple of (dict, float)
        ``identifiable_combinations`` of an estimate: weights by parameter name and value, the
        combinations of unobservable parameters that the data determine.
    """

    theta: np.ndarray
    offsets: dict[str, np.ndarray] = field(default_factory=dict)
    reference: str | None = None
    model: str | None = None
    sensors: tuple[str, ...] = ()
    source: str = "<memory>"
    combinations: tuple[tuple[dict[str, float], float], ...] = ()

    @classmethod
    def from_dict(cls, data: _MappingABC[str, Any], source: str = "<memory>"
                  ) -> PayloadParameters:
        """From the object of ``loadid estimate --json``, a report's ``results.json`` or a
        simulator's truth file (the same keys).

        Raises
        ------
        DataFormatError
            A missing or malformed key, named with ``source``.
        """
        if not isinstance(data, _MappingABC):
            raise DataFormatError(f"{source}: expected a JSON object with the keys of "
                                  "`loadid estimate --json`")
        theta_d = data.get("theta")
        if theta_d is not None and not isinstance(theta_d, _MappingABC):
            raise DataFormatError(f"{source}: key theta must be an object of parameter name → "
                                  f"number or null ({', '.join(PARAMETER_NAMES)}), not "
                                  f"{type(theta_d).__name__}")
        if isinstance(theta_d, _MappingABC):
            missing = [n for n in PARAMETER_NAMES if n not in theta_d]
            if missing:
                raise DataFormatError(f"{source}: key theta lacks {', '.join(missing)}; "
                                      f"expected {', '.join(PARAMETER_NAMES)}")
            theta = np.array([_number(theta_d[n], source, f"theta.{n}") for n in PARAMETER_NAMES])
            offsets = _offsets_from_theta(theta_d, source)
        else:
            theta = _theta_from_quantities(data, source)
            offsets = {}
        if not offsets and isinstance(data.get("offsets"), _MappingABC):
            offsets = {str(k): _vector(v, 6, source, f"offsets.{k}")
                       for k, v in data["offsets"].items()}
        sensors = data.get("sensors") or []
        if isinstance(sensors, _MappingABC):
            sensors = tuple(sensors)
        elif isinstance(sensors, list) and all(isinstance(s, str) for s in sensors):
            sensors = tuple(sensors)
        else:
            raise DataFormatError(f"{source}: key sensors must be a list of sensor names")
        ref = data.get("reference")
        if ref is not None and not isinstance(ref, str):
            raise DataFormatError(f"{source}: key reference must be a sensor name, not {ref!r}")
        model = data.get("model")
        if model is not None and model not in MODEL_KINDS:
            raise DataFormatError(f"{source}: key model is {model!r}; expected one of "
                                  f"{', '.join(MODEL_KINDS)} (or no key)")
        out = cls(theta=theta, offsets=offsets,
                  reference=None if ref is None else str(ref),
                  model=None if model is None else str(model),
                  sensors=sensors, source=source,
                  combinations=_combinations(data.get("identifiable_combinations") or [],
                                             source))
        _check_combination_names(out)
        return out

    def values(self) -> dict[str, float]:
        """Every parameter by name: θ, then the offsets (``<owner>/f_x`` …)."""
        out = dict(zip(PARAMETER_NAMES, (float(x) for x in self.theta), strict=True))
        for owner, v in self.offsets.items():
            out.update(zip((f"{owner}/{a}" for a in OFFSET_AXES), (float(x) for x in v),
                           strict=True))
        return out

    def filled(self) -> tuple[PayloadParameters, list[str]]:
        """The parameters with every unobservable (NaN) one set from the identifiable
        combinations, and a warning naming them (empty when none is unobservable).

        Notes
        -----
        With the known parameters moved to the right-hand side, the combinations are
        ``W θ_u = v``; ``θ_u = W⁺ v`` is the minimum-norm solution. A direction that no
        combination fixes is set to 0: the data of the fit did not excite it, so it changes
        the prediction only on motion unlike the fit's. A held-out check
        (:func:`loadid_cli.validate.validate_recording`) says whether that holds.
        """
        vals = self.values()
        unknown = [n for n, v in vals.items() if not math.isfinite(v)]
        if not unknown:
            return self, []
        rows, rhs = [], []
        for weights, value in self.combinations:
            row = [weights.get(n, 0.0) for n in unknown]
            known = sum(w * vals[n] for n, w in weights.items() if n not in unknown)
            if any(row) and math.isfinite(known):
                rows.append(row)
                rhs.append(value - known)
        fill = (np.linalg.pinv(np.array(rows)) @ np.array(rhs) if rows
                else np.zeros(len(unknown)))
        vals.update(zip(unknown, (float(x) for x in fill), strict=True))
        theta = np.array([vals[n] for n in PARAMETER_NAMES])
        offsets = {o: np.array([vals[f"{o}/{a}"] for a in OFFSET_AXES]) for o in self.offsets}
        warn = (f"{self.source}: unobservable {', '.join(unknown)} set from "
                f"{len(rows)} identifiable combination(s) (minimum norm) for the prediction; "
                "it holds on motion like the fit's")
        return replace(self, theta=theta, offsets=offsets), [warn]

    def quantity(self, name: str) -> float:
        """The parameter ``name`` of θ (``m``, ``mc_x`` …)."""
        return float(self.theta[PARAMETER_NAMES.index(name)])

    def scaled(self, factor: float) -> PayloadParameters:
        """The same parameters with θ multiplied by ``factor`` (offsets unchanged)."""
        return replace(self, theta=self.theta * factor)


def _number(v: Any, src: str, key: str) -> float:
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise DataFormatError(f"{src}: key {key} must be a number or null, not {v!r}")
    if not math.isfinite(v):
        # NaN/Infinity are not JSON; null is how an unobservable parameter is written
        raise DataFormatError(f"{src}: key {key} is {v!r}; expected a finite number, or null "
                              "for an unobservable parameter")
    return float(v)


def _vector(v: Any, n: int, src: str, key: str) -> np.ndarray:
    if not isinstance(v, list | tuple) or len(v) != n:
        raise DataFormatError(f"{src}: key {key} must be a list of {n} numbers")
    return np.array([_number(x, src, f"{key}[{i}]") for i, x in enumerate(v)])


def _combinations(items: Any, src: str) -> tuple[tuple[dict[str, float], float], ...]:
    if not isinstance(items, list):
        raise DataFormatError(f"{src}: key identifiable_combinations must be a list")
    out = []
    for k, c in enumerate(items):
        key = f"identifiable_combinations[{k}]"
        if not isinstance(c, _MappingABC) or not isinstance(c.get("weights"), _MappingABC):
            raise DataFormatError(f"{src}: {key} must be an object with weights and value")
        weights = {str(n): _number(w, src, f"{key}.weights.{n}") for n, w in
                   c["weights"].items()}
        value = _number(c.get("value"), src, f"{key}.value")
        if not (weights and all(map(math.isfinite, weights.values()))
                and math.isfinite(value)):
            raise DataFormatError(f"{src}: {key} must have numeric weights and a numeric value "
                                  "(a combination that the data determine)")
        out.append((weights, value))
    return tuple(out)


def _check_combination_names(params: PayloadParameters) -> None:
    known = params.values()
    for k, (weights, _) in enumerate(params.combinations):
        unknown = [n for n in weights if n not in known]
        if unknown:
            raise DataFormatError(
                f"{params.source}: identifiable_combinations[{k}] weighs {', '.join(unknown)}, "
                f"which is not a parameter; expected names of theta ({', '.join(known)})")


def _offsets_from_theta(theta_d: _MappingABC[str, Any], src: str) -> dict[str, np.ndarray]:
    owners: dict[str, dict[str, float]] = {}
    for key, v in theta_d.items():
        owner, slash, axis = str(key).rpartition("/")
        if slash and axis in OFFSET_AXES:
            owners.setdefault(owner, {})[axis] = _number(v, src, f"theta.{key}")
    out = {}
    for owner, axes in owners.items():
        missing = [a for a in OFFSET_AXES if a not in axes]
        if missing:
            names = ", ".join(f"{owner}/{a}" for a in missing)
            raise DataFormatError(f"{src}: key theta lacks {names}")
        out[owner] = np.array([axes[a] for a in OFFSET_AXES])
    return out


def _theta10(mass: float, com: np.ndarray, inertia_com: np.ndarray) -> np.ndarray:
    # parallel-axis theorem (2.2), in models
    return inertial_vector(mass, com, inertia_com)


def _matrix3(v: Any, src: str, key: str) -> np.ndarray:
    if not isinstance(v, list | tuple) or len(v) != 3:
        raise DataFormatError(f"{src}: key {key} must be a 3×3 list of numbers")
    return np.array([_vector(r, 3, src, f"{key}[{i}]") for i, r in enumerate(v)])


def _theta_from_quantities(data: _MappingABC[str, Any], src: str) -> np.ndarray:
    if "mass" not in data or "com" not in data:
        raise DataFormatError(f"{src}: expected key theta, or mass, com and inertia_com "
                              "(the keys of `loadid estimate --json`)")
    mass = _number(data["mass"], src, "mass")
    com = _vector(data["com"], 3, src, "com")
    if "inertia_com" in data:
        return _theta10(mass, com, _matrix3(data["inertia_com"], src, "inertia_com"))
    if "inertia_origin" in data:
        io = _matrix3(data["inertia_origin"], src, "inertia_origin")
        return np.r_[mass, mass * com, io[0, 0], io[0, 1], io[0, 2], io[1, 1], io[1, 2], io[2, 2]]
    raise DataFormatError(f"{src}: expected key inertia_com (3×3, about the centre of mass)")


# `inertia` and `weight` are the keys of a `--prior` TOML file (loadid_cli.priors), so that one
# payload file serves both; the weight of a prior does not apply to a prediction
_TOML_KEYS = {"reference", "urdf", "mass", "com", "inertia_com", "inertia", "offsets", "weight"}


def _read_toml(path: Path) -> PayloadParameters:
    src = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as err:
        raise DataFormatError(f"{src}: cannot read ({err})") from err
    except tomllib.TOMLDecodeError as err:
        raise DataFormatError(f"{src}: not TOML ({err})") from err
    unknown = sorted(set(data) - _TOML_KEYS)
    if unknown:
        raise DataFormatError(f"{src}: unknown key(s) {', '.join(unknown)}; expected "
                              f"{', '.join(sorted(_TOML_KEYS))}")
    if "inertia" in data:
        if "inertia_com" in data:
            raise DataFormatError(f"{src}: give inertia_com or inertia (the same), not both")
        data["inertia_com"] = _prior_inertia(data.pop("inertia"), src)
    if "urdf" in data:
        if any(k in data for k in ("mass", "com", "inertia_com")):
            raise DataFormatError(f"{src}: give urdf or mass/com/inertia_com, not both")
        if not isinstance(data["urdf"], str):
            raise DataFormatError(f"{src}: key urdf must be a file name (relative to the TOML "
                                  f"file), not {data['urdf']!r}")
        theta = read_urdf(path.parent / data["urdf"]).theta10()
    else:
        theta = _theta_from_quantities(data, src)
    offs = data.get("offsets", {})
    if not isinstance(offs, dict):
        raise DataFormatError(f"{src}: [offsets] must map sensor names (or lumped) to 6 numbers")
    offsets = {str(k): _vector(v, 6, src, f"offsets.{k}") for k, v in offs.items()}
    ref = data.get("reference")
    return PayloadParameters(theta=theta, offsets=offsets,
                             reference=None if ref is None else str(ref), source=src)


def _prior_inertia(v: Any, src: str) -> Any:
    """``inertia`` of a prior file: 3×3, or ``[ixx, ixy, ixz, iyy, iyz, izz]``, as 3×3."""
    if isinstance(v, list) and len(v) == 6:
        ixx, ixy, ixz, iyy, iyz, izz = (_number(x, src, f"inertia[{i}]") for i, x in
                                        enumerate(v))
        return [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]
    if not (isinstance(v, list) and len(v) == 3):
        raise DataFormatError(f"{src}: key inertia must be a 3×3 list of numbers or "
                              "[ixx, ixy, ixz, iyy, iyz, izz] (kg m², about the com)")
    return v


def read_parameters(path: str | Path) -> PayloadParameters:
    """Read payload parameters from ``path``.

    Parameters
    ----------
    path : str or Path
        ``loadid estimate --json`` output, a report's ``results.json`` or a truth file
        (``.json``); a URDF ``<inertial>`` (``.urdf``, ``.xml``: the link frame is the reference
        sensor's, offsets zero); or a TOML file with ``reference``, ``urdf = "FILE"`` (relative
        to the TOML) or ``mass``, ``com``, ``inertia_com``, and an ``[offsets]`` table
        (``<sensor> = [fx, fy, fz, tx, ty, tz]`` or ``lumped = [...]``). A ``--prior`` TOML
        file is read too: ``inertia`` (3×3 or six entries) stands for ``inertia_com`` and
        ``weight`` is ignored.

    Raises
    ------
    DataFormatError
        Unreadable file, unknown format or a malformed key (named).
    """
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise DataFormatError(f"{src}: no such parameter file")
    suffix = path.suffix.lower()
    if suffix in (".urdf", ".xml"):
        return PayloadParameters(theta=read_urdf(path).theta10(), source=src)
    if suffix == ".toml":
        return _read_toml(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as err:
        raise DataFormatError(f"{src}: cannot read ({err})") from err
    except json.JSONDecodeError as err:
        raise DataFormatError(f"{src}: not JSON (line {err.lineno}: {err.msg}); expected "
                              "`loadid estimate --json` output, a URDF or a TOML file") from err
    return PayloadParameters.from_dict(data, src)


# ------------------------------------------------------------------------------------------
# Compensation of a recording
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Compensation:
    """The external wrench over a recording.

    Attributes
    ----------
    t : ndarray, shape (T,)
    reference : str
    sensors : tuple of str
        The sensors used, the reference first.
    external : ndarray, shape (T, 6)
        Net external wrench on the load (environment → load) about the reference origin, in
        reference axes: ``φ θ + G₁ h̄ − G₁ h``.
    predicted, measured : ndarray, shape (T, 6)
        ``φ θ + G₁ h̄`` and ``G₁ h`` (same frame).
    per_sensor : dict of str to ndarray (T, 6), or None
        ``(G₁⁺ φ θ)_i + h̄_i − h_i`` in each sensor's frame; None without per-sensor offsets.
    predicted_sensor : dict of str to ndarray (T, 6), or None
        ``(G₁⁺ φ θ)_i + h̄_i``.
    grasp : GraspGeometry
    static_only : bool
        Only gravity and offsets were removed.
    derived : bool
        The accelerations were differentiated from the twist.
    warnings : tuple of str
    """

    t: np.ndarray
    reference: str
    sensors: tuple[str, ...]
    external: np.ndarray
    predicted: np.ndarray
    measured: np.ndarray
    per_sensor: dict[str, np.ndarray] | None
    predicted_sensor: dict[str, np.ndarray] | None
    grasp: GraspGeometry
    static_only: bool
    derived: bool
    warnings: tuple[str, ...] = ()


def ignored_reference(params: PayloadParameters, reference: str | None) -> list[str]:
    """A warning when a ``--reference`` differs from the parameters' reference sensor.

    θ is about the parameters' reference sensor, so that sensor stays the reference
    (:func:`compensate_recording`); the option cannot apply.
    """
    if reference is None or params.reference in (None, reference):
        return []
    return [f"{params.source}: θ is expressed in the frame of {params.reference}; "
            f"--reference {reference} ignored"]


def _left_out(recording: Recording, params: PayloadParameters) -> list[str]:
    """A warning when the log has sensors that the (multi-sensor) parameters do not name."""
    if params.model == "single" or not params.sensors:
        return []
    extra = [s for s in recording.sensor_names if s not in params.sensors]
    if not extra:
        return []
    return [f"{recording.source}: sensor(s) {', '.join(extra)} are not in {params.source} "
            f"(sensors: {', '.join(params.sensors)}) and are left out; if they hold the "
            "load too, the payload's wrench is not balanced by the sensors used (parameters "
            "of another setup?)"]


def _used_recording(recording: Recording, params: PayloadParameters) -> Recording:
    names = recording.sensor_names
    ref = params.reference or recording.reference
    if ref not in names:
        raise DataFormatError(
            f"{params.source}: reference {ref!r} is not a sensor of {recording.source} "
            f"(sensors: {', '.join(names)}); θ is expressed in the reference sensor's frame"
        )
    if params.model == "single":
        use = (ref,)
    elif params.sensors:
        missing = [s for s in params.sensors if s not in names]
        if missing:
            raise DataFormatError(
                f"{params.source}: sensor(s) {', '.join(missing)} of the parameters are not in "
                f"{recording.source} (sensors: {', '.join(names)})")
        use = tuple(params.sensors)
    else:
        use = names
    rec = recording.with_reference(ref)
    return replace(rec, sensors=tuple(s for s in rec.sensors if s.name in use))


def _offsets(params: PayloadParameters, grasp: GraspGeometry
             ) -> tuple[np.ndarray, dict[str, np.ndarray] | None, list[str]]:
    """Lumped offset ``G₁ h̄`` and the per-sensor offsets (or None), with warnings."""
    names = grasp.names
    offs = params.offsets
    per = {n: offs[n] for n in names if n in offs}
    warns: list[str] = []
    if len(per) == len(names):
        lumped = sum(x @ per[n] for n, x in zip(names, grasp.transforms, strict=True))
        per_out: dict[str, np.ndarray] | None = per
    elif "lumped" in offs:
        lumped, per_out = offs["lumped"], None
        if len(names) == 1:
            per_out = {names[0]: lumped}
    elif not offs:
        lumped, per_out = np.zeros(6), {n: np.zeros(6) for n in names}
        warns.append(f"{params.source}: no sensor offsets given; zero offsets assumed")
    else:
        missing = [n for n in names if n not in offs]
        raise DataFormatError(
            f"{params.source}: offsets for sensor(s) {', '.join(missing)} missing; expected "
            "every sensor's offsets or the lumped offset")
    bad = [] if np.all(np.isfinite(lumped)) else ["lumped" if per_out is None else "offsets"]
    if per_out is not None:
        bad = [n for n, v in per_out.items() if not np.all(np.isfinite(v))]
    if bad:
        raise EstimationError(
            f"{params.source}: offsets of {', '.join(bad)} are unobservable (null); the prediction "
            "needs them (estimate them on a log that determines them)")
    return np.asarray(lumped, dtype=float), per_out, warns


def _check_theta(params: PayloadParameters, static_only: bool) -> np.ndarray:
    need = _STATIC_NAMES if static_only else PARAMETER_NAMES
    bad = [n for n in need if not np.isfinite(params.quantity(n))]
    if bad:
        hint = "" if static_only or any(n in _STATIC_NAMES for n in bad) else \
            "; --static-only needs only m and mc"
        raise EstimationError(
            f"{params.source}: parameter(s) {', '.join(bad)} are unobservable (null); the "
            f"prediction needs them{hint} (or --fill-unobservable: set them from the "
            "identifiable combinations)")
    theta = params.theta.copy()
    if static_only:
        theta[4:] = 0.0
    return theta


def predicted_net_wrench(
    theta10: np.ndarray,
    acceleration: np.ndarray,
    angular_velocity: np.ndarray,
    angular_acceleration: np.ndarray,
    gravity: np.ndarray,
) -> np.ndarray:
    """The payload's wrench ``φ θ`` (2.4), shape (T, 6), inputs in reference-sensor axes.

    Parameters are those of :func:`loadid_cli.models.regressor`; θ has the ten inertial
    parameters.
    """
    phi = regressor(acceleration, angular_velocity, angular_acceleration, gravity)
    return phi @ np.asarray(theta10, dtype=float)


def compensate_recording(
    recording: Recording,
    params: PayloadParameters,
    *,
    static_only: bool = False,
    derivative: DerivativeSettings | None = None,
    fill_unobservable: bool = False,
) -> Compensation:
    """Remove the payload's wrench from every sample of ``recording``.

    Parameters
    ----------
    recording : Recording
    params : PayloadParameters
    static_only : bool
        Remove only gravity and the offsets (for logs without good twist data).
    derivative : DerivativeSettings, optional
        Savitzky–Golay settings for missing accelerations, as in ``estimate``.
    fill_unobservable : bool
        Set unobservable parameters from the identifiable combinations
        (:meth:`PayloadParameters.filled`, with a warning) instead of failing.

    Returns
    -------
    Compensation

    Raises
    ------
    DataFormatError
        The reference or a sensor of ``params`` is not in the log, or offsets are missing.
    EstimationError
        A parameter that the prediction needs is unobservable (null).

    Notes
    -----
    See the module docstring: ``w = φ θ + G₁ h̄ − G₁ h`` and, with every sensor's offset,
    ``w_i = (G₁⁺ φ θ)_i + h̄_i − h_i``. The kinematics are those of the estimator
    (:func:`loadid_cli.frames.reference_kinematics`); with ``static_only`` the regressor is
    evaluated at zero acceleration and twist.
    """
    fill_warn: list[str] = []
    if fill_unobservable:
        params, fill_warn = params.filled()
    rec = _used_recording(recording, params)
    theta = _check_theta(params, static_only)
    grasp = grasp_geometry(rec)
    warns = (list(rec.warnings) + _left_out(recording, params)
             + (grasp.slips() if len(grasp.names) > 1 else []) + fill_warn)
    lumped, per_off, w_off = _offsets(params, grasp)
    warns += w_off
    ref = rec.reference_stream
    g_s = ref.rotation.inv().apply(np.tile(np.asarray(rec.gravity, float), (rec.n_samples, 1)))
    if static_only:
        zero = np.zeros_like(g_s)
        phi_theta = predicted_net_wrench(theta, zero, zero, zero, g_s)
        derived = False
    else:
        kin = reference_kinematics(rec, derivative)
        phi_theta = predicted_net_wrench(theta, kin.acceleration, kin.angular_velocity,
                                         kin.angular_acceleration, kin.gravity)
        derived = kin.derived
    xs = grasp.transforms
    h = {s.name: np.hstack([s.force, s.torque]) for s in rec.sensors}
    measured = sum(h[n] @ x.T for n, x in zip(grasp.names, xs, strict=True))
    predicted = phi_theta + lumped
    per_sensor = pred_sensor = None
    if per_off is not None:
        share = phi_theta @ np.linalg.pinv(grasp.grasp_matrix).T  # (T, 6N): G₁⁺ φ θ
        pred_sensor = {n: share[:, 6 * k:6 * k + 6] + per_off[n]
                       for k, n in enumerate(grasp.names)}
        per_sensor = {n: pred_sensor[n] - h[n] for n in grasp.names}
    return Compensation(
        t=rec.t, reference=rec.reference, sensors=grasp.names,
        external=predicted - measured, predicted=predicted, measured=measured,
        per_sensor=per_sensor, predicted_sensor=pred_sensor, grasp=grasp,
        static_only=static_only, derived=derived, warnings=tuple(warns))


def net_noise_std(grasp: GraspGeometry, sensor_std: _MappingABC[str, np.ndarray]) -> np.ndarray:
    """Deviation of the net wrench ``G₁ h`` per axis from independent sensor noise.

    ``Σ = Σᵢ X_1i diag(σᵢ²) X_1iᵀ``; returns ``sqrt(diag Σ)``, shape (6,).
    """
    cov = np.zeros((6, 6))
    for n, x in zip(grasp.names, grasp.transforms, strict=True):
        cov += x @ np.diag(np.asarray(sensor_std[n], float) ** 2) @ x.T
    return np.sqrt(np.diag(cov))


# ------------------------------------------------------------------------------------------
# Controller API
# ------------------------------------------------------------------------------------------


def _as_params(params: PayloadParameters | _MappingABC[str, Any]) -> PayloadParameters:
    return params if isinstance(params, PayloadParameters) else PayloadParameters.from_dict(params)


def _rotation_matrices(pose: Any) -> np.ndarray:
    if isinstance(pose, Rotation):
        return pose.as_matrix()
    r = np.asarray(pose, dtype=float)
    if r.shape[-2:] != (3, 3):
        raise OptionError("pose must be a scipy Rotation or rotation matrices (..., 3, 3), "
                         "sensor → world")
    return r


def _api_offsets(p: PayloadParameters, grasp: GraspGeometry | None, n: int) -> np.ndarray:
    if grasp is None:
        if p.reference is not None and p.reference in p.offsets:
            return np.asarray(p.offsets[p.reference], float)
        if len(p.offsets) == 1:
            return np.asarray(next(iter(p.offsets.values())), float)
        if not p.offsets:
            return np.zeros(6)
        raise OptionError("several sensors' offsets: pass the wrenches (..., N, 6) and grasp")
    if grasp.names and len(grasp.names) != n:
        raise OptionError(f"grasp has {len(grasp.names)} sensors, the wrench {n}")
    lumped, _, _ = _offsets(p, grasp)
    return lumped


def compensate(
    params: PayloadParameters | _MappingABC[str, Any],
    wrench: np.ndarray,
    pose: Any,
    twist: np.ndarray | None = None,
    accel: np.ndarray | None = None,
    *,
    gravity: np.ndarray = STANDARD_GRAVITY,
    grasp: GraspGeometry | None = None,
    static_only: bool = False,
) -> np.ndarray:
    """External wrench on the load, vectorised over samples.

    Parameters
    ----------
    params : PayloadParameters or dict
        The payload (``loadid estimate --json`` as a dict is accepted).
    wrench : ndarray, shape (..., 6) or (..., N, 6)
        Measured ``(f, n)`` that the reference sensor (or each of the N sensors, in the order of
        ``grasp.names``) applies to the load, in its own frame.
    pose : scipy Rotation or ndarray (..., 3, 3)
        Orientation of the reference sensor, sensor → world.
    twist : ndarray, shape (..., 6), optional
        ``(v, ω)`` of the reference sensor origin, world axes (only ω is used).
    accel : ndarray, shape (..., 6), optional
        ``(p̈, ω̇)`` of the reference sensor origin, world axes. Required unless
        ``static_only``.
    gravity : ndarray, shape (3,)
        World gravity (m/s²).
    grasp : GraspGeometry, optional
        Relative sensor poses, for wrenches of several sensors.
    static_only : bool
        Remove only gravity and offsets.

    Returns
    -------
    ndarray, shape (..., 6)
        ``φ θ + G₁ h̄ − G₁ h`` about the reference origin, in reference axes.

    Raises
    ------
    OptionError
        Inconsistent shapes, or missing ``accel`` without ``static_only`` (a ``ValueError``).
    EstimationError
        A parameter that the prediction needs is unobservable (null).
    """
    p = _as_params(params)
    theta = _check_theta(p, static_only)
    h = np.asarray(wrench, dtype=float)
    rot = _rotation_matrices(pose)
    rt = np.swapaxes(rot, -1, -2)
    if grasp is not None and h.ndim >= 2 and h.shape[-2] == len(grasp.names):
        measured = np.einsum("nij,...nj->...i", grasp.transforms, h)
        n = h.shape[-2]
    else:
        measured, n = h, 1
    lumped = _api_offsets(p, grasp, n)
    g_s = np.einsum("...ji,j->...i", rot, np.asarray(gravity, float))
    if static_only:
        zero = np.zeros_like(g_s)
        acc = w = dw = zero
    else:
        if twist is None or accel is None:
            raise OptionError("twist and accel are needed unless static_only=True")
        tw = np.asarray(twist, float)
        ac = np.asarray(accel, float)
        w = np.einsum("...ij,...j->...i", rt, tw[..., 3:])
        acc = np.einsum("...ij,...j->...i", rt, ac[..., :3])
        dw = np.einsum("...ij,...j->...i", rt, ac[..., 3:])
    return predicted_net_wrench(theta, acc, w, dw, g_s) + lumped - measured


class Compensator:
    """Per-sample compensation for a control loop (plain floats, no array overhead).

    ``Compensator(params)(wrench, rotation, twist, accel)`` returns the same six numbers as
    :func:`compensate` for one sample, in a few microseconds.

    Parameters
    ----------
    params : PayloadParameters or dict
    gravity : sequence of 3 floats
        World gravity (m/s²).
    static_only : bool
        Remove only gravity and offsets (twist and accel are then ignored).
    offset : sequence of 6 floats, optional
        The offset of the reference sensor (default: from ``params``).

    Notes
    -----
    With ``a = Rᵀ(p̈ − g)``, ``ω`` and ``ω̇`` in sensor axes, the Newton–Euler form of (2.5)::

        f = m a + ω̇ × (m c) + ω × (ω × (m c))
        n = I ω̇ + ω × (I ω) + (m c) × a

    which is ``φ θ`` written without the regressor (a second formulation, tested against it).
    """

    __slots__ = ("_m", "_mc", "_inertia", "_off", "_g", "_static")

    def __init__(self, params: PayloadParameters | _MappingABC[str, Any], *,
                 gravity: Any = tuple(STANDARD_GRAVITY), static_only: bool = False,
                 offset: Any = None) -> None:
        p = _as_params(params)
        theta = _check_theta(p, static_only)
        self._m = float(theta[0])
        self._mc = tuple(float(x) for x in theta[1:4])
        ixx, ixy, ixz, iyy, iyz, izz = (float(x) for x in theta[4:10])
        self._inertia = ((ixx, ixy, ixz), (ixy, iyy, iyz), (ixz, iyz, izz))
        off = _api_offsets(p, None, 1) if offset is None else np.asarray(offset, float)
        if off.shape != (6,):
            raise OptionError("offset must be six numbers")
        self._off = tuple(float(x) for x in off)
        self._g = tuple(float(x) for x in gravity)
        self._static = bool(static_only)

    def __call__(self, wrench: Any, rotation: Any, twist: Any = None, accel: Any = None
                 ) -> np.ndarray:
        """External wrench ``(f, n)`` of one sample, shape (6,).

        Parameters
        ----------
        wrench : sequence of 6 floats
            Measured wrench of the reference sensor on the load, sensor frame.
        rotation : 3×3 (nested sequences or ndarray)
            Sensor → world.
        twist, accel : sequences of 6 floats
            ``(v, ω)`` and ``(p̈, ω̇)``, world axes.
        """
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = (
            rotation.tolist() if isinstance(rotation, np.ndarray) else rotation)
        gx, gy, gz = self._g
        if self._static or accel is None:
            if not self._static:
                raise OptionError("twist and accel are needed unless static_only=True")
            wx = wy = wz = bx = by = bz = 0.0
            px = py = pz = 0.0
        else:
            tw = twist.tolist() if isinstance(twist, np.ndarray) else twist
            ac = accel.tolist() if isinstance(accel, np.ndarray) else accel
            px, py, pz, ux, uy, uz = ac
            _, _, _, vx, vy, vz = tw
            # Rᵀ v: sensor axes
            wx = r00 * vx + r10 * vy + r20 * vz
            wy = r01 * vx + r11 * vy + r21 * vz
            wz = r02 * vx + r12 * vy + r22 * vz
            bx = r00 * ux + r10 * uy + r20 * uz
            by = r01 * ux + r11 * uy + r21 * uz
            bz = r02 * ux + r12 * uy + r22 * uz
        dx, dy, dz = px - gx, py - gy, pz - gz
        ax = r00 * dx + r10 * dy + r20 * dz
        ay = r01 * dx + r11 * dy + r21 * dz
        az = r02 * dx + r12 * dy + r22 * dz
        m = self._m
        cx, cy, cz = self._mc
        (ixx, ixy, ixz), (_, iyy, iyz), (_, _, izz) = self._inertia
        # ω × (m c), then ω × (ω × m c)
        ex, ey, ez = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
        fx = m * ax + (by * cz - bz * cy) + (wy * ez - wz * ey)
        fy = m * ay + (bz * cx - bx * cz) + (wz * ex - wx * ez)
        fz = m * az + (bx * cy - by * cx) + (wx * ey - wy * ex)
        jx = ixx * wx + ixy * wy + ixz * wz
        jy = ixy * wx + iyy * wy + iyz * wz
        jz = ixz * wx + iyz * wy + izz * wz
        nx = ixx * bx + ixy * by + ixz * bz + (wy * jz - wz * jy) + (cy * az - cz * ay)
        ny = ixy * bx + iyy * by + iyz * bz + (wz * jx - wx * jz) + (cz * ax - cx * az)
        nz = ixz * bx + iyz * by + izz * bz + (wx * jy - wy * jx) + (cx * ay - cy * ax)
        o = self._off
        h0, h1, h2, h3, h4, h5 = wrench.tolist() if isinstance(wrench, np.ndarray) else wrench
        return np.array([fx + o[0] - h0, fy + o[1] - h1, fz + o[2] - h2,
                         nx + o[3] - h3, ny + o[4] - h4, nz + o[5] - h5])


# ------------------------------------------------------------------------------------------
# Writing compensated logs
# ------------------------------------------------------------------------------------------


def external_columns(comp: Compensation) -> dict[str, np.ndarray]:
    """The columns added to a CSV log: ``<sensor>.fx_ext …`` and, for several sensors,
    ``net.fx_ext …`` (reference frame). Per-sensor columns need per-sensor offsets."""
    out: dict[str, np.ndarray] = {}
    if comp.per_sensor is not None:
        for name in comp.sensors:
            for k, a in enumerate(WRENCH_AXES):
                out[f"{name}.{a}_ext"] = comp.per_sensor[name][:, k]
    if len(comp.sensors) > 1 or comp.per_sensor is None:
        for k, a in enumerate(WRENCH_AXES):
            out[f"net.{a}_ext"] = comp.external[:, k]
    return out


def _format_column(values: np.ndarray, matched: np.ndarray, pos: np.ndarray) -> list[str]:
    out = [""] * matched.size
    for i in np.flatnonzero(matched):
        v = values[pos[i]]
        out[i] = f"{v:.10g}" if math.isfinite(v) else ""
    return out


def write_compensated_csv(
    log: str | Path, comp: Compensation, output: str | Path, *,
    time_column: str = "t", time_scale: float = 1.0,
) -> int:
    """Copy the CSV ``log`` to ``output`` with the columns of :func:`external_columns` added.

    Every input cell is copied as text; a row that is not in the compensated samples (dropped
    with ``--drop-nan``) gets empty new cells. Written atomically.

    Returns
    -------
    int
        The number of rows that received values.

    Raises
    ------
    DataFormatError
        No time column, a new column already present, or no row matching the samples.
    """
    import pandas as pd

    from ._atomic import atomic_path

    src = str(log)
    try:
        df = pd.read_csv(log, dtype=str, keep_default_na=False)
    except (OSError, ValueError, pd.errors.ParserError) as err:
        raise DataFormatError(f"{src}: cannot be read again as CSV ({err})") from err
    col = time_column if time_column in df.columns else ("__time" if "__time" in df.columns
                                                         else None)
    if col is None:
        raise DataFormatError(f"{src}: no time column {time_column!r} to match the rows")
    new = external_columns(comp)
    clash = [c for c in new if c in df.columns]
    if clash:
        raise DataFormatError(f"{src}: already has column(s) {', '.join(clash[:6])}; compensate "
                              "the original log")
    times = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=float) * time_scale
    pos = np.clip(np.searchsorted(comp.t, times), 0, comp.t.size - 1)
    lower = np.clip(pos - 1, 0, comp.t.size - 1)
    nearer = np.abs(comp.t[lower] - times) < np.abs(comp.t[pos] - times)
    pos = np.where(nearer, lower, pos)
    with np.errstate(invalid="ignore"):
        matched = np.abs(comp.t[pos] - times) <= 1e-9 * np.maximum(1.0, np.abs(times))
    if not np.any(matched):
        raise DataFormatError(f"{src}: no row's {col} matches a compensated sample")
    extra = pd.DataFrame({c: _format_column(v, matched, pos) for c, v in new.items()},
                         index=df.index)
    with atomic_path(output) as tmp:
        pd.concat([df, extra], axis=1).to_csv(tmp, index=False)
    return int(matched.sum())


def write_recording_csv(recording: Recording, comp: Compensation, output: str | Path) -> None:
    """A canonical CSV of ``recording`` (as ``write_csv``) with the external columns added."""
    from .io import write_csv

    pos = np.searchsorted(comp.t, recording.t).clip(0, comp.t.size - 1)
    ok = np.abs(comp.t[pos] - recording.t) <= 1e-9 * np.maximum(1.0, np.abs(recording.t))
    cols = {k: np.where(ok, v[pos], np.nan) for k, v in external_columns(comp).items()}
    write_csv(replace(recording, extras={**recording.extras, **cols}), output)


def _frame_ids(payloads: list[bytes]) -> list[str]:
    """``header.frame_id`` of CDR WrenchStamped payloads."""
    out = []
    for p in payloads:
        order = ">" if p[1] == 0 else "<"
        (n,) = struct.unpack(order + "I", p[12:16])
        out.append(p[16:16 + max(n - 1, 0)].decode("utf-8", "replace"))
    return out


@dataclass
class _TopicPlan:
    """The external messages to insert after the messages of one source topic."""

    new_topic: str
    after: dict[int, tuple[int, bytes]]  # k-th source message → (header stamp ns, payload)


def _records(path: Path, warnings: list[str] | None = None) -> Iterator[Any]:
    """The records of an MCAP file in file order (chunks decompressed); a damaged or truncated
    file gives every record before the damage, with a warning."""
    from mcap.exceptions import McapError
    from mcap.stream_reader import StreamReader

    damage: tuple[type[BaseException], ...] = (McapError, EOFError, struct.error, ValueError,
                                               RuntimeError)  # lz4.frame raises RuntimeError
    try:
        from zstandard import ZstdError
        damage += (ZstdError,)  # a corrupt zstd chunk
    except ImportError:
        pass
    count = 0
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh).records:
                count += 1
                yield rec
        except damage as err:
            if count == 0:
                raise DataFormatError(f"{path}: not a readable MCAP file ({type(err).__name__}: "
                                      f"{err})") from err
            if warnings is not None:
                warnings.append(f"{path}: damaged after {count} record(s) "
                                f"({type(err).__name__}); copied every complete record before it")


def _wrench_messages(path: Path, topic: str) -> tuple[list[int], list[bytes], str]:
    from mcap.records import Channel, Message

    ids: set[int] = set()
    encoding = "cdr"
    logs, data = [], []
    for rec in _records(path):
        if isinstance(rec, Channel) and rec.topic == topic:
            ids.add(rec.id)
            encoding = rec.message_encoding
        elif isinstance(rec, Message) and rec.channel_id in ids:
            logs.append(rec.log_time)
            data.append(bytes(rec.data))
    return logs, data, encoding


def _decode_wrenches(src: str, topic: str, data: list[bytes], encoding: str
                     ) -> tuple[dict[str, np.ndarray], list[str]]:
    """Stamps, forces and torques, and the frame ids, of WrenchStamped messages."""
    if encoding == "json":
        from .io.decode_json import decode_json

        try:
            frames = [str(json.loads(d).get("header", {}).get("frame_id", "")) for d in data]
        except (ValueError, AttributeError) as err:
            raise DataFormatError(f"{src}: topic {topic}: a message is not a JSON object "
                                  "(expected geometry_msgs/msg/WrenchStamped)") from err
        return decode_json("geometry_msgs/WrenchStamped", data), frames
    from .io.decode_cdr import decode_cdr

    lengths = np.array([len(d) for d in data], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    u8 = np.frombuffer(b"".join(data), dtype=np.uint8)
    try:
        return (decode_cdr("geometry_msgs/msg/WrenchStamped", u8, offsets, lengths),
                _frame_ids(data))
    except (ValueError, struct.error) as err:
        raise DataFormatError(f"{src}: topic {topic}: {err}; expected CDR- or JSON-encoded "
                              "geometry_msgs/msg/WrenchStamped") from err


def _encode(stamps: np.ndarray, frames: list[str], values: np.ndarray) -> list[bytes]:
    from .io.mcap_write import encode_stamped

    out: list[bytes] = [b""] * len(frames)
    for fid in set(frames):
        sel = np.flatnonzero(np.array(frames) == fid)
        rows = encode_stamped(stamps[sel], fid, values[sel])
        for i, r in zip(sel.tolist(), rows, strict=True):
            out[i] = r.tobytes()
    return out


def _plan_mcap(log: Path, recording: Recording, comp: Compensation, time_source: str,
               signs: dict[str, float]) -> tuple[list[tuple[str, _TopicPlan]], list[str]]:
    src = str(log)
    metas = {m.get("arm"): m for m in recording.streams if m.get("role") == "wrench"}
    plans: list[tuple[str, _TopicPlan]] = []
    warns: list[str] = []
    t0, t1 = float(comp.t[0]), float(comp.t[-1])
    for name in comp.sensors:
        meta = metas.get(name)
        if meta is None:
            raise DataFormatError(f"{src}: no wrench topic recorded for sensor {name}")
        topic, origin = meta["topic"], int(meta.get("time_origin_ns", 0))
        logs, data, encoding = _wrench_messages(log, topic)
        dec, frames = _decode_wrenches(src, topic, data, encoding)
        stamp = dec["stamp"].astype(np.int64)
        use = np.asarray(logs, np.int64) if time_source == "log" or not np.any(stamp) else stamp
        t_msg = (use - origin).astype(float) * 1e-9
        h = signs.get(name, 1.0) * np.hstack([dec["force"], dec["torque"]])
        inside = (t_msg >= t0 - 1e-9) & (t_msg <= t1 + 1e-9) & np.all(np.isfinite(h), axis=1)
        if comp.per_sensor is not None and comp.predicted_sensor is not None:
            pred = np.column_stack([np.interp(t_msg, comp.t, comp.predicted_sensor[name][:, k])
                                    for k in range(6)])
            ext = pred - h
            payload = _encode(stamp, frames, ext)
            plans.append((topic, _TopicPlan(f"/{name}/wrench_external", {
                int(k): (int(stamp[k]), payload[k]) for k in np.flatnonzero(inside)})))
        elif name == comp.reference:
            warns.append(f"{src}: the parameters have only the lumped offset; per-arm "
                         "/<arm>/wrench_external topics need every sensor's offsets (a stacked "
                         "estimate); wrote /net/wrench_external only")
        if name == comp.reference and len(comp.sensors) > 1:
            pos = np.clip(np.searchsorted(comp.t, t_msg), 0, comp.t.size - 1)
            hit = inside & (np.abs(comp.t[pos] - t_msg) <= 1e-9 * np.maximum(1.0, np.abs(t_msg)))
            payload = _encode(stamp, frames, comp.external[pos])
            plans.append((topic, _TopicPlan("/net/wrench_external", {
                int(k): (int(stamp[k]), payload[k]) for k in np.flatnonzero(hit)})))
    return plans, warns


class _Copier:
    """Writes the records of one MCAP file into another, registering schemas and channels
    once (the summary section repeats them), and adds the external messages."""

    def __init__(self, writer: Any, src: str, plans: list[tuple[str, _TopicPlan]]) -> None:
        self.w = writer
        self.src = src
        self.by_topic: dict[str, list[_TopicPlan]] = {}
        for topic, plan in plans:
            self.by_topic.setdefault(topic, []).append(plan)
        self.new_topics = {p.new_topic for _, p in plans}
        self.schemas: dict[int, Any] = {}
        self.schema_ids: dict[int, int] = {0: 0}
        self.channels: dict[int, Any] = {}
        self.chan_ids: dict[int, int] = {}
        self.new_chan: dict[str, int] = {}
        self.seq: dict[str, int] = {}
        self.count: dict[int, int] = {}
        self.ws_schema: int | None = None

    def _channel_id(self, cid: int) -> int:
        if cid not in self.chan_ids:
            ch = self.channels[cid]
            if ch.topic in self.new_topics:
                raise DataFormatError(f"{self.src}: already has topic {ch.topic}; compensate "
                                      "the original log")
            if ch.schema_id not in self.schema_ids:
                sc = self.schemas[ch.schema_id]
                self.schema_ids[ch.schema_id] = self.w.register_schema(sc.name, sc.encoding,
                                                                       sc.data)
            self.chan_ids[cid] = self.w.register_channel(
                ch.topic, ch.message_encoding, self.schema_ids[ch.schema_id], dict(ch.metadata))
        return self.chan_ids[cid]

    def _external(self, plan: _TopicPlan, msg: Any, k: int) -> None:
        from .io.mcap_write import MSGDEFS

        item = plan.after.get(k)
        if item is None:
            return
        if plan.new_topic not in self.new_chan:
            if self.ws_schema is None:
                self.ws_schema = self.w.register_schema(
                    "geometry_msgs/msg/WrenchStamped", "ros2msg",
                    MSGDEFS["geometry_msgs/msg/WrenchStamped"].encode())
            self.new_chan[plan.new_topic] = self.w.register_channel(plan.new_topic, "cdr",
                                                                    self.ws_schema)
        n = self.seq.get(plan.new_topic, 0)
        self.seq[plan.new_topic] = n + 1
        self.w.add_message(self.new_chan[plan.new_topic], msg.log_time, item[1],
                           msg.publish_time, n)

    def add(self, rec: Any) -> None:
        from mcap.records import Attachment, Channel, Message, Metadata, Schema

        if isinstance(rec, Schema):
            self.schemas.setdefault(rec.id, rec)
        elif isinstance(rec, Channel):
            self.channels.setdefault(rec.id, rec)
        elif isinstance(rec, Message):
            self.w.add_message(self._channel_id(rec.channel_id), rec.log_time, rec.data,
                               rec.publish_time, rec.sequence)
            plans = self.by_topic.get(self.channels[rec.channel_id].topic)
            if plans:
                k = self.count.get(rec.channel_id, 0)
                self.count[rec.channel_id] = k + 1
                for plan in plans:
                    self._external(plan, rec, k)
        elif isinstance(rec, Attachment):
            self.w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type,
                                  rec.data)
        elif isinstance(rec, Metadata):
            self.w.add_metadata(rec.name, dict(rec.metadata))


def write_compensated_mcap(
    log: str | Path, recording: Recording, comp: Compensation, output: str | Path, *,
    time_source: str = "header", signs: dict[str, float] | None = None,
) -> list[str]:
    """Copy the MCAP ``log`` to ``output`` and add the external-wrench topics.

    Every schema, channel, message (data, log and publish times, sequence), attachment and
    metadata record of the input is copied unchanged, in file order. ``/<arm>/wrench_external``
    (``geometry_msgs/msg/WrenchStamped``: the per-sensor external wrench in the sensor frame)
    follows every message of the arm's wrench topic, with its log and publish times, header
    stamp and frame id; ``/net/wrench_external`` (several arms: the net external wrench about
    the reference origin, reference axes) follows the reference arm's wrench messages. A
    damaged or truncated file is copied up to the damage, with a warning.

    Parameters
    ----------
    log : path
    recording : Recording
        As read from ``log`` (its ``streams`` name the wrench topics).
    comp : Compensation
    output : path
    time_source : {'header', 'log'}
        As in the mapping: how the reader put the messages on the time base.
    signs : dict, optional
        ``-1`` for sensors whose wrench is declared ``on-sensor``.

    Returns
    -------
    list of str
        Warnings.

    Raises
    ------
    DataFormatError
        Undecodable wrench messages, an unreadable file, or an external topic already present.
    """
    from mcap.records import Header
    from mcap.writer import Writer

    from ._atomic import atomic_path

    log = Path(log)
    plans, warns = _plan_mcap(log, recording, comp, time_source, signs or {})
    with atomic_path(output) as tmp, open(tmp, "wb") as out:
        w = Writer(out)
        copier = _Copier(w, str(log), plans)
        started = False
        for rec in _records(log, warns):
            if isinstance(rec, Header):
                w.start(profile=rec.profile, library=rec.library)
                started = True
            elif started:
                copier.add(rec)
        if not started:
            raise DataFormatError(f"{log}: no MCAP header record")
        w.finish()
    return warns
