"""The ``--map`` TOML file: column and topic names, and the conventions of a log.

Example::

    reference = "left"            # reference sensor {1}
    gravity = [0.0, 0.0, -9.81]   # world frame, m/s²
    time_unit = "s"               # s, ms, us or ns
    twist_frame = "world"         # or "sensor": twist (and accelerations) in sensor axes
    wrench = "on-load"            # or "on-sensor": the sensor reports the opposite sign

    [columns]                     # canonical name = name in the file
    t = "time"
    "left.fx" = "ft_left_force_x"

    [sensors.right]               # per-sensor overrides of the conventions
    wrench = "on-sensor"

    [derivative]                  # Savitzky–Golay differentiation of the twist
    window = 0.05                 # seconds
    order = 3

    [topics]                      # MCAP: role = topic
    "left.wrench" = "/ft_sensor/left/data"
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import MappingError
from ..frames import DerivativeSettings
from ..types import GRAVITY_LIMIT

__all__ = ["SensorConventions", "Mapping", "load_mapping", "check_keys", "TWIST_FRAMES",
           "WRENCH_SIGNS"]

TWIST_FRAMES = ("world", "sensor")
WRENCH_SIGNS = ("on-load", "on-sensor")
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
TIME_SOURCES = ("header", "log")
_TOP_KEYS = {
    "reference", "gravity", "time_unit", "twist_frame", "wrench", "time_source",
    "columns", "sensors", "derivative", "topics", "frames", "alignment", "urdf",
}


@dataclass(frozen=True)
class SensorConventions:
    """Frame and sign conventions of one sensor's streams."""

    twist_frame: str = "world"
    wrench: str = "on-load"


@dataclass(frozen=True)
class Mapping:
    """A parsed mapping file (or the defaults when there is none).

    Attributes
    ----------
    columns : dict
        Canonical column name → column name in the file.
    topics : dict
        Role (``arm1.wrench``) → topic name, for MCAP.
    default : SensorConventions
        Conventions of sensors without their own ``[sensors.NAME]`` table.
    sensors : dict
        Per-sensor conventions.
    reference, gravity, time_unit, time_source, derivative
        As in the file; ``None`` where the file is silent.
    raw : dict
        The whole parsed TOML, for readers with sections of their own (``[alignment]``,
        ``[frames]``).
    source : str
        The file's path, for messages.
    """

    columns: dict[str, str] = field(default_factory=dict)
    topics: dict[str, str] = field(default_factory=dict)
    default: SensorConventions = field(default_factory=SensorConventions)
    sensors: dict[str, SensorConventions] = field(default_factory=dict)
    reference: str | None = None
    gravity: np.ndarray | None = None
    time_unit: str = "s"
    time_source: str = "header"
    derivative: DerivativeSettings = field(default_factory=DerivativeSettings)
    raw: dict[str, Any] = field(default_factory=dict)
    source: str = "<defaults>"

    def conventions(self, sensor: str) -> SensorConventions:
        """The conventions of ``sensor``."""
        return self.sensors.get(sensor, self.default)

    def derivative_with(self, window: float | None = None,
                        order: int | None = None) -> DerivativeSettings:
        """The Savitzky–Golay settings: ``window``/``order`` where given (``--sg-window``,
        ``--sg-order``), else the file's ``[derivative]`` (or the defaults)."""
        return DerivativeSettings(
            window=window if window is not None else self.derivative.window,
            order=order if order is not None else self.derivative.order,
        )

    @property
    def time_scale(self) -> float:
        """Factor from the file's time unit to seconds."""
        return TIME_UNITS[self.time_unit]


def check_keys(src: str, where: str, table: dict[str, Any], allowed: Iterable[str],
               expected: str | None = None) -> None:
    """Refuse the keys of a mapping table that are not ``allowed`` (a typo must not be ignored).

    Parameters
    ----------
    src : str
        The mapping file, for the message.
    where : str
        The table (``"[derivative]"``; empty for the top level).
    table : dict
        The table read from TOML.
    allowed : iterable of str
        Its keys.
    expected : str, optional
        How to describe the keys in the message (default: the keys, comma-separated).

    Raises
    ------
    MappingError
        Naming the unknown keys and the expected ones.
    """
    allowed = tuple(allowed)
    unknown = set(table) - set(allowed)
    if unknown:
        at = f"{where} " if where else ""
        raise MappingError(f"{src}: {at}unknown key(s) {sorted(unknown)}; expected "
                           f"{expected or ', '.join(allowed)}")


def _choice(src: str, key: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise MappingError(f"{src}: {key} = {value!r}, expected one of {', '.join(choices)}")
    return str(value)


def _conventions(src: str, where: str, table: dict[str, Any], base: SensorConventions):
    check_keys(src, where, table, ("twist_frame", "wrench"))
    return SensorConventions(
        twist_frame=_choice(src, f"{where}.twist_frame",
                            table.get("twist_frame", base.twist_frame), TWIST_FRAMES),
        wrench=_choice(src, f"{where}.wrench", table.get("wrench", base.wrench), WRENCH_SIGNS),
    )


def _str_table(src: str, name: str, table: Any) -> dict[str, str]:
    if not isinstance(table, dict):
        raise MappingError(f"{src}: [{name}] must be a table of names")
    out: dict[str, str] = {}
    for k, v in table.items():
        if isinstance(v, dict):  # a dotted key such as  left.wrench = "/topic"
            for k2, v2 in v.items():
                if not isinstance(v2, str):
                    raise MappingError(f"{src}: [{name}] {k}.{k2} must be a string")
                out[f"{k}.{k2}"] = v2
        elif isinstance(v, str):
            out[str(k)] = v
        else:
            raise MappingError(f"{src}: [{name}] {k} must be a string, not {v!r}")
    return out


def _read_toml(path: str | Path) -> dict[str, Any]:
    src = str(path)
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError as err:
        raise MappingError(f"{src}: mapping file not found") from err
    except IsADirectoryError as err:
        raise MappingError(f"{src}: is a folder; expected a TOML mapping file") from err
    except tomllib.TOMLDecodeError as err:
        raise MappingError(f"{src}: not valid TOML ({' '.join(str(err).split())})") from err
    except UnicodeDecodeError as err:
        raise MappingError(f"{src}: not a text TOML file") from err
    check_keys(src, "", raw, sorted(_TOP_KEYS))
    return raw


def _sensor_tables(src: str, raw: Any, default: SensorConventions
                   ) -> dict[str, SensorConventions]:
    if not isinstance(raw, dict):
        raise MappingError(f"{src}: [sensors] must hold one table per sensor ([sensors.arm1])")
    sensors = {}
    for name, table in raw.items():
        if not isinstance(table, dict):
            raise MappingError(f"{src}: [sensors.{name}] must be a table")
        sensors[name] = _conventions(src, f"sensors.{name}", table, default)
    return sensors


def _gravity(src: str, gravity: Any) -> np.ndarray | None:
    if gravity is None:
        return None
    try:
        gravity = np.asarray(gravity, dtype=float)
    except (TypeError, ValueError):
        gravity = np.zeros(0)
    if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
        raise MappingError(f"{src}: gravity must be three numbers [gx, gy, gz] in m/s²")
    if math.hypot(*gravity) > GRAVITY_LIMIT:  # hypot: no overflow for huge components
        raise MappingError(f"{src}: gravity {gravity.tolist()} m/s² is more than "
                           f"{GRAVITY_LIMIT:g} m/s²")
    return gravity


def _derivative(src: str, deriv: Any) -> DerivativeSettings:
    if not isinstance(deriv, dict):
        raise MappingError(f"{src}: [derivative] must be a table with window (seconds) and "
                           "order")
    check_keys(src, "[derivative]", deriv, ("window", "order"), "window (seconds) and order")
    try:
        settings = DerivativeSettings(
            window=float(deriv.get("window", DerivativeSettings.window)),
            order=int(deriv.get("order", DerivativeSettings.order)),
        )
    except (TypeError, ValueError, OverflowError) as err:
        raise MappingError(f"{src}: [derivative] window and order must be numbers") from err
    if not (0 < settings.window < np.inf) or not 1 <= settings.order <= 6:
        raise MappingError(f"{src}: [derivative] needs window > 0 s and 1 <= order <= 6")
    return settings


def load_mapping(path: str | Path | None) -> Mapping:
    """Read and check a mapping file; ``None`` gives the defaults.

    Names of sensors and columns are checked against the log by the readers, which know
    them (``[sensors.arm9]`` for a log without ``arm9`` is an error there).

    Raises
    ------
    MappingError
        The file is missing, is not TOML, or has an unknown key or value.
    """
    if path is None:
        return Mapping()
    src = str(path)
    raw = _read_toml(path)
    default = _conventions(
        src, "top level",
        {k: raw[k] for k in ("twist_frame", "wrench") if k in raw}, SensorConventions(),
    )
    reference = raw.get("reference")
    if reference is not None and not isinstance(reference, str):
        raise MappingError(f"{src}: reference must be a sensor name")
    return Mapping(
        columns=_str_table(src, "columns", raw.get("columns", {})),
        topics=_str_table(src, "topics", raw.get("topics", {})),
        default=default,
        sensors=_sensor_tables(src, raw.get("sensors", {}), default),
        reference=reference,
        gravity=_gravity(src, raw.get("gravity")),
        time_unit=_choice(src, "time_unit", raw.get("time_unit", "s"), tuple(TIME_UNITS)),
        time_source=_choice(src, "time_source", raw.get("time_source", "header"), TIME_SOURCES),
        derivative=_derivative(src, raw.get("derivative", {})),
        raw=raw,
        source=src,
    )
