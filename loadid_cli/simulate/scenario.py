"""Simulation scenarios: a TOML file (or a built-in preset) parsed into frozen dataclasses.

A scenario holds everything one run of :func:`loadid_cli.simulate.simulate` needs: the load,
the grasps, the impedance gains of each arm, the sensor noise and offsets, the desired motion
(the excitation), the controller and the output rate. ``docs/simulate.md`` lists every key.

All geometry is given in the frame of the reference end-effector {1} (the first arm) at the
grasp, as the report does: ``c`` is the centre of mass seen from {1}, every other arm is placed
by the position of its origin and its orientation relative to {1}.
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..types import STANDARD_GRAVITY
from .trajectory import Trajectory, read_trajectory

__all__ = [
    "ScenarioError",
    "Sine",
    "LoadSpec",
    "ArmSpec",
    "MotionSpec",
    "ControlSpec",
    "OutputSpec",
    "Contact",
    "Scenario",
    "Overrides",
    "SCENARIO_PRESETS",
    "EXCITATIONS",
    "preset_path",
    "load_scenario",
    "with_seed",
    "scenario_from_dict",
]

#: Names of the built-in scenario presets (``loadid_cli/simulate/presets/<name>.toml``); the
#: excitation study's presets are :data:`loadid_cli.study.PRESETS`.
SCENARIO_PRESETS: tuple[str, ...] = ("thesis-sim", "thesis-experiment")
#: The excitation cases of the report's study (2.3.1): which axes of ω^d keep their sinusoid.
EXCITATIONS: dict[str, tuple[bool, bool, bool]] = {
    "xyz": (True, True, True),
    "yz": (False, True, True),
    "z": (False, False, True),
    "none": (False, False, False),
}
_AXES = ("x", "y", "z")
#: Column prefixes of the log that an arm may not take as its name.
_RESERVED_NAMES = ("t", "obj", "est", "internal", "contact")
_MAX_ARMS = 4


class ScenarioError(ConfigError):
    """A scenario file, preset or override is malformed (exit code 2)."""


@dataclass(frozen=True)
class Sine:
    """One axis of a desired velocity: ``amplitude · sin(2π (t − start)/period + phase)``.

    Zero before ``start`` (a static phase) and when ``amplitude`` is zero. ``period`` is in
    seconds, ``phase`` in radians; ``amplitude`` in m/s or rad/s.
    """

    amplitude: float = 0.0
    period: float = 1.0
    phase: float = 0.0

    def evaluate(self, t: np.ndarray, start: float) -> tuple[np.ndarray, np.ndarray]:
        """Value and time derivative at the times ``t``."""
        t = np.asarray(t, dtype=float)
        if self.amplitude == 0.0:
            z = np.zeros_like(t)
            return z, z.copy()
        on = t >= start
        w = 2.0 * math.pi / self.period
        arg = w * (t - start) + self.phase
        return (
            np.where(on, self.amplitude * np.sin(arg), 0.0),
            np.where(on, self.amplitude * w * np.cos(arg), 0.0),
        )


@dataclass(frozen=True)
class LoadSpec:
    """The rigid load, seen from the reference end-effector {1} at the grasp.

    Attributes
    ----------
    mass : float
        kg.
    com : ndarray, shape (3,)
        Centre of mass in {1} (m).
    inertia_com : ndarray, shape (3, 3)
        Inertia about the centre of mass, in the axes of {1} (kg·m²).
    """

    mass: float
    com: np.ndarray
    inertia_com: np.ndarray


@dataclass(frozen=True)
class ArmSpec:
    """One end-effector: its grasp, its impedance and its F/T sensor.

    Attributes
    ----------
    name : str
        Sensor name, the log's column prefix.
    position : ndarray, shape (3,)
        Origin of this end-effector's frame in {1} (m); zero for the reference arm.
    rotation : ndarray, shape (3, 3)
        ``R_1i``, from this end-effector's frame to {1}; identity for the reference arm.
    inertia, damping, stiffness : ndarray, shape (6,)
        Diagonal impedance ``M_i, D_i, K_i`` of (2.39) in the end-effector's axes: three
        translational entries (kg, N·s/m, N/m) then three rotational (kg·m², N·m·s/rad, N·m/rad).
    offset : ndarray, shape (6,)
        Constant sensor offset added to the logged wrench, sensor frame (N, N·m).
    noise_std : ndarray, shape (6,)
        Standard deviation of the white Gaussian noise of each wrench axis.
    """

    name: str
    position: np.ndarray
    rotation: np.ndarray
    inertia: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    offset: np.ndarray
    noise_std: np.ndarray


@dataclass(frozen=True)
class MotionSpec:
    """The desired object motion: a twist of the object's control point, world axes.

    Attributes
    ----------
    start : float
        Time at which the sinusoids start (s); the load is held still before (static phase).
    point : ndarray, shape (3,)
        The control point in {1}, by default the centre of the grasp points (the report's
        "geometric centre"), whose desired linear velocity is ``linear``.
    linear, angular : tuple of three Sine
        Desired linear velocity of the point and angular velocity of the load, world axes.
    trajectory : Trajectory or None
        When given, the desired motion of {1} read from a file, followed instead of the
        sinusoids (``motion.trajectory``, ``loadid simulate --trajectory``).
    """

    start: float
    point: np.ndarray
    linear: tuple[Sine, Sine, Sine]
    angular: tuple[Sine, Sine, Sine]
    trajectory: Trajectory | None = None


@dataclass(frozen=True)
class ControlSpec:
    """The controller and its adaptive law.

    Attributes
    ----------
    rate : float
        Control and integration rate (Hz).
    estimator : bool
        Run the RLS estimator in the loop and feed its estimate to the inverse dynamics.
    model : {'net', 'stacked'}
        Measurement model of the estimator in the loop (see ``docs/simulate.md``).
    forgetting : float
        RLS forgetting factor λ per control step.
    p0 : float
        RLS initial covariance ``p0 · I``.
    nominal_error : float
        The controller's nominal (initial) parameters are ``(1 − nominal_error) · θ``.
    baumgarte : float
        Baumgarte rate α (1/s) of the constraint stabilisation ``c̈ + 2α ċ + α² c = 0``.
    estimator_every : int
        The RLS takes every control sample; the θ̂ used by the inverse dynamics is refreshed
        every ``estimator_every`` steps (1: at the control rate; larger is faster).
    """

    rate: float
    estimator: bool
    model: str
    forgetting: float
    p0: float
    nominal_error: float
    baumgarte: float
    estimator_every: int


@dataclass(frozen=True)
class OutputSpec:
    """What is logged.

    Attributes
    ----------
    rate : float
        Log rate (Hz); the control rate must be a multiple of it.
    accelerations : bool
        Log the accelerations ``ax ay az dwx dwy dwz`` of each sensor origin.
    extras : bool
        Log the object twist, the controller's estimate and the internal wrench.
    stream_rates : dict of str to float
        MCAP only: publication rate per role (``wrench``, ``pose``, ``twist``, ``accel``) or
        per ``<arm>.<role>``, each at most ``rate`` (``[output.rates]``).
    """

    rate: float
    accelerations: bool
    extras: bool
    stream_rates: dict


@dataclass(frozen=True)
class Contact:
    """An external wrench on the load, unknown to the controller, during ``[start, end)``.

    Attributes
    ----------
    start, end : float
        The time window (s).
    force, torque : ndarray, shape (3,)
        World axes, acting at the origin of the load frame {1} (N, N·m).
    """

    start: float
    end: float
    force: np.ndarray
    torque: np.ndarray

    def active(self, t: np.ndarray) -> np.ndarray:
        """Whether the contact acts at each of the times ``t``."""
        t = np.asarray(t, dtype=float)
        return (t >= self.start) & (t < self.end)


@dataclass(frozen=True)
class Scenario:
    """One complete simulation set-up (see the module docstring).

    Attributes
    ----------
    name, description : str
    duration : float
        Simulated time (s).
    seed : int
        Seed of ``numpy.random.default_rng`` for the sensor noise.
    gravity : ndarray, shape (3,)
        World gravity (m/s²).
    initial_position : ndarray, shape (3,)
        Origin of {1} in the world at t = 0 (m).
    initial_rotation : ndarray, shape (3, 3)
        Rotation of {1} to the world at t = 0.
    load : LoadSpec
    arms : tuple of ArmSpec
        The first arm is the reference {1}.
    motion : MotionSpec
    control : ControlSpec
    output : OutputSpec
    spec : dict
        The scenario as a plain TOML-like dictionary, after overrides (for the truth file).
    contacts : tuple of Contact
        External wrenches on the load (``[[contacts]]``, ``loadid simulate --contact``).
    """

    name: str
    description: str
    duration: float
    seed: int
    gravity: np.ndarray
    initial_position: np.ndarray
    initial_rotation: np.ndarray
    load: LoadSpec
    arms: tuple[ArmSpec, ...]
    motion: MotionSpec
    control: ControlSpec
    output: OutputSpec
    spec: dict
    contacts: tuple[Contact, ...] = ()

    @property
    def reference(self) -> str:
        return self.arms[0].name

    @property
    def arm_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.arms)


# -- parsing ------------------------------------------------------------------------------------

def preset_path(name: str) -> Path:
    """The TOML file of the built-in preset ``name``."""
    if name not in SCENARIO_PRESETS:
        raise ScenarioError(f"unknown preset {name!r}; expected one of "
                            f"{', '.join(SCENARIO_PRESETS)}")
    return Path(str(resources.files("loadid_cli.simulate") / "presets" / f"{name}.toml"))


@dataclass(frozen=True)
class Overrides:
    """Command-line changes to a scenario (``None``: keep the scenario's value).

    Attributes
    ----------
    duration : float, optional
        ``duration`` (s). With a trajectory, at most its duration (the default).
    seed : int, optional
        ``seed``.
    excite : {'xyz', 'yz', 'z', 'none'}, optional
        Keep the angular sinusoids on these axes only (:data:`EXCITATIONS`).
    estimator : bool, optional
        ``control.estimator``.
    nominal_error : float, optional
        ``control.nominal_error``.
    output_rate : float, optional
        ``output.rate`` (Hz).
    contacts : tuple of dict
        Appended to ``[[contacts]]``: tables ``{"t": [t0, t1], "force": [..], "torque": [..]}``.
    trajectory : str or Path, optional
        A trajectory CSV file (:mod:`loadid_cli.simulate.trajectory`) followed instead of the
        sinusoids (``motion.trajectory``).
    """

    duration: float | None = None
    seed: int | None = None
    excite: str | None = None
    estimator: bool | None = None
    nominal_error: float | None = None
    output_rate: float | None = None
    contacts: tuple[dict, ...] = ()
    trajectory: str | Path | None = None


def load_scenario(
    source: str | Path, overrides: Overrides | None = None, /, **changes: Any
) -> Scenario:
    """Read a scenario TOML file or a preset name and apply the command-line overrides.

    Parameters
    ----------
    source : str or Path
        A preset name (:data:`SCENARIO_PRESETS`) or the path of a TOML file.
    overrides : Overrides, optional
        The changes to apply.
    **changes
        Fields of :class:`Overrides` given as keywords instead (``duration=2.0``).

    Returns
    -------
    Scenario
        With a trajectory, the run lasts the trajectory's duration unless ``duration`` is
        given.

    Raises
    ------
    ScenarioError
        The file is missing, not TOML, a key is missing or has the wrong type, or the
        overrides contradict each other.
    DataFormatError
        The trajectory file cannot be read.
    """
    ov = overrides if overrides is not None else Overrides(**changes)
    text_src = str(source)
    path = preset_path(text_src) if text_src in SCENARIO_PRESETS else Path(source)
    raw = copy.deepcopy(_read_toml(path))
    traj = _apply_overrides(raw, ov)
    return scenario_from_dict(raw, source=str(path), trajectory=traj)


def with_seed(scenario: Scenario, seed: int) -> Scenario:
    """``scenario`` with the noise seed ``seed`` (also in its :attr:`~Scenario.spec`).

    Raises
    ------
    ScenarioError
        A seed that is not a non-negative integer.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ScenarioError(f"seed: expected a non-negative integer, not {seed!r}")
    return replace(scenario, seed=int(seed), spec={**scenario.spec, "seed": int(seed)})


def _apply_overrides(raw: dict, ov: Overrides) -> Trajectory | None:
    """Write ``ov`` into the TOML dictionary ``raw``; the trajectory read, if any."""
    if ov.duration is not None:
        raw["duration"] = float(ov.duration)
    if ov.seed is not None:
        raw["seed"] = int(ov.seed)
    for key, value in (("estimator", ov.estimator), ("nominal_error", ov.nominal_error)):
        if value is not None:
            raw.setdefault("control", {})[key] = value
    if ov.output_rate is not None:
        raw.setdefault("output", {})["rate"] = float(ov.output_rate)
    if ov.contacts:
        raw["contacts"] = [*raw.get("contacts", []), *ov.contacts]
    if ov.excite is not None:
        if ov.excite not in EXCITATIONS:
            raise ScenarioError(f"excitation {ov.excite!r} is not one of "
                                f"{', '.join(EXCITATIONS)}")
        if ov.trajectory is not None:
            raise ScenarioError("--excite selects axes of the scenario's sinusoids; it does "
                                "not apply to --trajectory")
        raw.setdefault("motion", {})["excite"] = ov.excite
    if ov.trajectory is None:
        return None
    traj = read_trajectory(ov.trajectory)
    raw.setdefault("motion", {})["trajectory"] = str(ov.trajectory)
    if ov.duration is None:
        raw["duration"] = traj.duration
    return traj


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as err:
        raise ScenarioError(f"{path}: no such scenario file") from err
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{path}: not a valid TOML scenario ({err})") from err
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read the scenario ({err})") from err


class _Reader:
    """Typed access to a TOML table, with error messages naming the file and the key."""

    def __init__(self, table: Any, where: str, source: str) -> None:
        if not isinstance(table, dict):
            raise ScenarioError(f"{source}: [{where}] must be a table")
        self.table, self.where, self.source = table, where, source

    def _name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str, expected: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: key {self._name(key)}: expected {expected}")

    def number(self, key: str, default: float | None = None, *, positive: bool = False,
               nonneg: bool = False) -> float:
        v = self.table.get(key, default)
        if v is None:
            raise self.fail(key, "a number (missing)")
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.fail(key, f"a finite number, not {v!r}")
        if positive and v <= 0:
            raise self.fail(key, f"a positive number, not {v!r}")
        if nonneg and v < 0:
            raise self.fail(key, f"a number >= 0, not {v!r}")
        return float(v)

    def boolean(self, key: str, default: bool) -> bool:
        v = self.table.get(key, default)
        if not isinstance(v, bool):
            raise self.fail(key, f"true or false, not {v!r}")
        return v

    def string(self, key: str, default: str | None = None,
               choices: tuple[str, ...] | None = None) -> str:
        v = self.table.get(key, default)
        if not isinstance(v, str):
            raise self.fail(key, "a string" + ("" if v is None else f", not {v!r}"))
        if choices is not None and v not in choices:
            raise self.fail(key, f"one of {', '.join(choices)}, not {v!r}")
        return v

    def vector(self, key: str, n: int, default: Any = None, *, nonneg: bool = False,
               broadcast: bool = False) -> np.ndarray:
        v = self.table.get(key, default)
        if v is None:
            raise self.fail(key, f"a list of {n} numbers (missing)")
        if broadcast and isinstance(v, int | float) and not isinstance(v, bool):
            v = [v] * n
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError) as err:
            raise self.fail(key, f"a list of {n} numbers, not {v!r}") from err
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise self.fail(key, f"a list of {n} finite numbers, not {v!r}")
        if nonneg and np.any(arr < 0):
            raise self.fail(key, f"{n} numbers >= 0, not {v!r}")
        return arr

    def matrix(self, key: str) -> np.ndarray:
        v = self.table.get(key)
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError) as err:
            raise self.fail(key, "a 3×3 matrix (list of three rows)") from err
        if arr.shape == (3,):
            arr = np.diag(arr)
        if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
            raise self.fail(key, "a 3×3 matrix (list of three rows) or 3 principal moments")
        return arr

    def rotation(self, key: str) -> np.ndarray:
        """A rotation given as ``rotvec_deg = [..]`` (axis × angle, degrees) or a 3×3 matrix."""
        from scipy.spatial.transform import Rotation  # here: ``simulate --help`` needs no scipy

        if f"{key}_matrix" in self.table:
            m = self.matrix(f"{key}_matrix")
            if not np.allclose(m @ m.T, np.eye(3), atol=1e-6) or np.linalg.det(m) < 0:
                raise self.fail(f"{key}_matrix", "a proper rotation matrix")
            return Rotation.from_matrix(m).as_matrix()
        rv = self.vector(f"{key}_rotvec_deg", 3, default=[0.0, 0.0, 0.0])
        return Rotation.from_rotvec(rv, degrees=True).as_matrix()

    def sub(self, key: str) -> _Reader:
        return _Reader(self.table.get(key, {}), self._name(key), self.source)


def _sines(r: _Reader, mask: tuple[bool, bool, bool]) -> tuple[Sine, Sine, Sine]:
    out = []
    for axis, keep in zip(_AXES, mask, strict=True):
        t = r.sub(axis)
        period = t.number("period", 1.0, positive=True)
        if "angle_deg" in t.table:
            # an angle amplitude a: ω = a·(2π/T)·sin(2πt/T), so the angle swings by ±a about
            # its mean (the report's "a·ω·sin(ωt)" of 2.3.2)
            amp = math.radians(t.number("angle_deg")) * 2.0 * math.pi / period
        else:
            amp = t.number("amplitude", 0.0)
        out.append(Sine(amp if keep else 0.0, period, t.number("phase", 0.0)))
    return (out[0], out[1], out[2])


def _check_inertia(source: str, inertia: np.ndarray) -> None:
    if not np.allclose(inertia, inertia.T, atol=1e-12 * max(1.0, np.abs(inertia).max())):
        raise ScenarioError(f"{source}: key load.inertia_com: must be symmetric")
    ev = np.linalg.eigvalsh(inertia)
    if ev[0] <= 0:
        raise ScenarioError(f"{source}: key load.inertia_com: must be positive definite "
                            f"(principal moments {ev.round(6).tolist()})")
    if ev[2] > ev[0] + ev[1] + 1e-12 * ev[2]:
        raise ScenarioError(f"{source}: key load.inertia_com: principal moments "
                            f"{ev.round(6).tolist()} violate the triangle inequality")


def _parse_load(top: _Reader, source: str) -> LoadSpec:
    load_t = top.sub("load")
    load = LoadSpec(
        mass=load_t.number("mass", positive=True),
        com=load_t.vector("com", 3),
        inertia_com=load_t.matrix("inertia_com"),
    )
    _check_inertia(source, load.inertia_com)
    return load


def _parse_arm(r: _Reader) -> ArmSpec:
    name = r.string("name")
    if not name or any(c in name for c in ". ,") or name in _RESERVED_NAMES:
        raise r.fail("name", f"a name without dots, commas or spaces, not one of "
                             f"{', '.join(_RESERVED_NAMES)}, not {name!r}")
    if "noise_variance" in r.table:
        std = np.sqrt(r.vector("noise_variance", 6, nonneg=True, broadcast=True))
    else:
        std = r.vector("noise_std", 6, default=0.0, nonneg=True, broadcast=True)
    arm = ArmSpec(
        name=name,
        position=r.vector("position", 3, default=[0.0, 0.0, 0.0]),
        rotation=r.rotation("rotation"),
        inertia=r.vector("inertia", 6, broadcast=True),
        damping=r.vector("damping", 6, nonneg=True, broadcast=True),
        stiffness=r.vector("stiffness", 6, nonneg=True, broadcast=True),
        offset=r.vector("offset", 6, default=0.0, broadcast=True),
        noise_std=std,
    )
    if np.any(arm.inertia <= 0):
        raise r.fail("inertia", "6 positive numbers (kg, kg, kg, kg·m², kg·m², kg·m²)")
    return arm


def _parse_arms(raw: dict, top: _Reader, source: str) -> tuple[ArmSpec, ...]:
    arms_raw = raw.get("arms")
    if not isinstance(arms_raw, list) or not 1 <= len(arms_raw) <= _MAX_ARMS:
        raise ScenarioError(f"{source}: key arms: expected 1 to {_MAX_ARMS} [[arms]] tables")
    defaults = top.sub("arm_defaults")
    arms = []
    for i, table in enumerate(arms_raw):
        if not isinstance(table, dict):
            raise ScenarioError(f"{source}: arms[{i}] must be a table")
        arms.append(_parse_arm(_Reader({**defaults.table, **table}, f"arms[{i}]", source)))
    names = [a.name for a in arms]
    if len(set(names)) != len(names):
        raise ScenarioError(f"{source}: key arms: names must be unique, got {names}")
    if np.linalg.norm(arms[0].position) > 0 or not np.allclose(arms[0].rotation, np.eye(3)):
        raise ScenarioError(
            f"{source}: key arms[0]: the reference arm defines frame {{1}}; its position and "
            "rotation must be zero"
        )
    return tuple(arms)


def _parse_motion(top: _Reader, arms: tuple[ArmSpec, ...], source: str,
                  trajectory: Trajectory | None) -> MotionSpec:
    motion_t = top.sub("motion")
    excite = motion_t.string("excite", "xyz", choices=tuple(EXCITATIONS))
    if trajectory is None and "trajectory" in motion_t.table:
        name = motion_t.string("trajectory")
        where = Path(source).parent if Path(source).is_file() else Path.cwd()
        trajectory = read_trajectory(Path(name) if Path(name).is_absolute() else where / name)
    if "point" in motion_t.table:
        point = motion_t.vector("point", 3)
    else:
        point = np.mean([a.position for a in arms], axis=0)
    return MotionSpec(
        start=motion_t.number("start", 0.0, nonneg=True),
        point=point,
        linear=_sines(motion_t.sub("linear"), (True, True, True)),
        angular=_sines(motion_t.sub("angular"), EXCITATIONS[excite]),
        trajectory=trajectory,
    )


def _parse_control(top: _Reader) -> ControlSpec:
    ctl = top.sub("control")
    control = ControlSpec(
        rate=ctl.number("rate", 1000.0, positive=True),
        estimator=ctl.boolean("estimator", True),
        model=ctl.string("model", "net", choices=("net", "stacked")),
        forgetting=ctl.number("forgetting", 1.0, positive=True),
        p0=ctl.number("p0", 1e2, positive=True),
        nominal_error=ctl.number("nominal_error", 0.0),
        baumgarte=ctl.number("baumgarte", 50.0, nonneg=True),
        estimator_every=int(ctl.number("estimator_every", 1, positive=True)),
    )
    if control.estimator_every != ctl.table.get("estimator_every", 1):
        raise ctl.fail("estimator_every", "a positive integer")
    if control.forgetting > 1.0:
        raise ctl.fail("forgetting", "0 < λ <= 1")
    if not -1.0 < control.nominal_error < 1.0:
        raise ctl.fail("nominal_error", "a fraction between -1 and 1 (0.2 = 20 % low)")
    return control


def _parse_output(top: _Reader, control: ControlSpec) -> OutputSpec:
    out_t = top.sub("output")
    rates_t = out_t.sub("rates")
    rate = out_t.number("rate", 100.0, positive=True)
    stream_rates = {}
    for key in rates_t.table:
        stream_rates[key] = rates_t.number(key, positive=True)
        if stream_rates[key] > rate * (1 + 1e-12):
            raise rates_t.fail(key, f"a rate at most output.rate = {rate:g} Hz")
    output = OutputSpec(
        rate=rate,
        accelerations=out_t.boolean("accelerations", True),
        extras=out_t.boolean("extras", True),
        stream_rates=stream_rates,
    )
    ratio = control.rate / output.rate
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise out_t.fail("rate", f"a divisor of the control rate {control.rate:g} Hz")
    return output


def _parse_contacts(raw: dict, source: str) -> tuple[Contact, ...]:
    items = raw.get("contacts", [])
    if not isinstance(items, list):
        raise ScenarioError(f"{source}: key contacts: expected [[contacts]] tables")
    out = []
    for i, table in enumerate(items):
        r = _Reader(table, f"contacts[{i}]", source)
        span = r.vector("t", 2)
        if not 0.0 <= span[0] < span[1]:
            raise r.fail("t", f"[t0, t1] with 0 <= t0 < t1, not {span.tolist()}")
        if "force" not in r.table and "torque" not in r.table:
            raise r.fail("force", "a force or a torque (3 numbers, world axes)")
        out.append(Contact(start=float(span[0]), end=float(span[1]),
                           force=r.vector("force", 3, default=[0.0, 0.0, 0.0]),
                           torque=r.vector("torque", 3, default=[0.0, 0.0, 0.0])))
    return tuple(out)


def _parse_seed(raw: dict, top: _Reader) -> int:
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise top.fail("seed", f"a non-negative integer, not {seed!r}")
    return seed


def _parse_duration(top: _Reader, motion: MotionSpec) -> float:
    traj = motion.trajectory
    if traj is None:
        return top.number("duration", positive=True)
    duration = top.number("duration", traj.duration, positive=True)
    if duration > traj.duration * (1 + 1e-12) + 1e-9:
        raise top.fail("duration", f"at most the trajectory's {traj.duration:g} s "
                                   f"({traj.source}), not {duration:g}")
    return duration


def scenario_from_dict(raw: dict, source: str = "<scenario>",
                       trajectory: Trajectory | None = None) -> Scenario:
    """Build a :class:`Scenario` from a parsed TOML dictionary (see :func:`load_scenario`).

    ``trajectory``, when given, is the already read ``motion.trajectory``; otherwise that key
    names a file relative to the scenario file's folder.
    """
    top = _Reader(raw, "", source)
    load = _parse_load(top, source)
    arms = _parse_arms(raw, top, source)
    motion = _parse_motion(top, arms, source, trajectory)
    control = _parse_control(top)
    init = top.sub("initial")
    if motion.trajectory is not None:
        # the trajectory's first pose is where the run starts
        initial_position = motion.trajectory.position[0].copy()
        initial_rotation = motion.trajectory.rotation[0].as_matrix()
    else:
        initial_position = init.vector("position", 3, default=[0.0, 0.0, 1.0])
        initial_rotation = init.rotation("rotation")
    return Scenario(
        name=top.string("name", Path(source).stem),
        description=top.string("description", ""),
        duration=_parse_duration(top, motion),
        seed=_parse_seed(raw, top),
        gravity=top.vector("gravity", 3, default=STANDARD_GRAVITY.tolist()),
        initial_position=initial_position,
        initial_rotation=initial_rotation,
        load=load,
        arms=arms,
        motion=motion,
        control=control,
        output=_parse_output(top, control),
        spec=raw,
        contacts=_parse_contacts(raw, source),
    )
