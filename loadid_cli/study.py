"""The excitation study of the report (§2.3.1): how the observability index falls as axes go.

Four cases of angular excitation are simulated with the prescribed-motion generator
(:mod:`loadid_cli.simulate.prescribed`): sinusoids on ω_x, ω_y and ω_z; on ω_y and ω_z; on
ω_z only; none. For each, the observability index O of the model with and without offsets
is computed by :func:`loadid_cli.observability.analyze`, the code path of
``loadid observability``, and the table is laid out as the report's.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .errors import OptionError
from .estimators.base import make_problem
from .observability import SCALINGS, Observability, analyze
from .simulate.prescribed import (
    GraspPoint,
    PrescribedMotion,
    PrescribedResult,
    RigidLoad,
    Sinusoids,
    simulate_prescribed,
)

__all__ = [
    "CASES",
    "REPORT_TABLE",
    "StudyPreset",
    "PRESETS",
    "StudyCell",
    "ExcitationStudy",
    "simulate_case",
    "excitation_study",
]

#: The four excitation cases of the report's table: label and the excited axes (x, y, z).
CASES: tuple[tuple[str, tuple[bool, bool, bool]], ...] = (
    ("xyz", (True, True, True)),
    ("yz", (False, True, True)),
    ("z", (False, False, True)),
    ("none", (False, False, False)),
)
#: The report's values of O (raw units), in the order of :data:`CASES`.
REPORT_TABLE = {True: (0.8335, 0.6920, 0.3254, 1.3e-5), False: (1.561, 1.2455, 0.0161, 0.0)}


@dataclass(frozen=True)
class StudyPreset:
    """A scenario for the excitation study.

    Attributes
    ----------
    name : str
    load : RigidLoad
    grasp : tuple of GraspPoint
    angular : Sinusoids
        The full angular excitation; the cases keep some of its axes.
    linear : Sinusoids
        A linear-velocity excitation, used only by the linear-motion variant.
    duration, rate : float
        Log length (s) and sampling rate (Hz).
    noise_std : float
        Wrench noise deviation (N, N·m).
    offsets : float
        Sensor offsets (every component).
    model : str
        Measurement model analysed.
    description : str
    """

    name: str
    load: RigidLoad
    grasp: tuple[GraspPoint, ...]
    angular: Sinusoids
    linear: Sinusoids
    duration: float
    rate: float
    noise_std: float
    offsets: float
    model: str = "stacked"
    description: str = ""


def _thesis_sim() -> StudyPreset:
    # §2.3.1: m = 3 kg, c = (−0.5, 0, 0) m from end-effector {1}, I_0 = 10·I₃ kg·m² about the
    # centre of mass; two end-effectors; noise variance 0.005; offsets 0.1; zero linear
    # velocity; ω = (sin(2πt/5), sin(2πt/3), sin(πt)). Not given by the report, chosen here:
    # the second end-effector mirrors the first about the centre of mass (1 m apart, frames
    # aligned with the object, as the grasp matrix (2.10) assumes), 30 s (the common period
    # of the three sinusoids) at 100 Hz.
    return StudyPreset(
        name="thesis-sim",
        load=RigidLoad(mass=3.0, com=np.zeros(3), inertia=10.0 * np.eye(3)),
        grasp=(GraspPoint("arm1", [0.5, 0.0, 0.0]), GraspPoint("arm2", [-0.5, 0.0, 0.0])),
        angular=Sinusoids(amplitude=[1.0, 1.0, 1.0], frequency=[1 / 5, 1 / 3, 1 / 2]),
        linear=Sinusoids(amplitude=[0.2, 0.2, 0.2], frequency=[1 / 4, 1 / 6, 1 / 10]),
        duration=30.0,
        rate=100.0,
        noise_std=float(np.sqrt(0.005)),
        offsets=0.1,
        model="stacked",
        description="the report's Simulink case (§2.3.1): 2 arms, m = 3 kg, c = (-0.5, 0, 0) m, "
                    "I = 10 kg·m², ω = (sin 2πt/5, sin 2πt/3, sin πt), 30 s at 100 Hz",
    )


PRESETS: dict[str, StudyPreset] = {"thesis-sim": _thesis_sim()}


@dataclass(frozen=True)
class StudyCell:
    """One entry of the table: a case, an axes convention, with or without offsets."""

    axes: str
    case: str
    excited: tuple[bool, bool, bool]
    offsets: bool
    motion: str
    observability: Observability

    def to_dict(self) -> dict[str, Any]:
        o = self.observability
        return {
            "axes": self.axes, "case": self.case, "excited": list(self.excited),
            "offsets": self.offsets, "motion": self.motion, "scaling": o.scaling,
            "O": o.O, "rank": o.rank, "n_parameters": o.n_parameters,
            "sigma_max": o.sigma_max, "sigma_min": o.sigma_min,
            "condition_number": o.condition_number, "unobservable": list(o.unobservable),
            "unobservable_combinations": list(o.unobservable_combinations),
        }


@dataclass(frozen=True)
class ExcitationStudy:
    """The result of :func:`excitation_study`."""

    preset: StudyPreset
    cells: tuple[StudyCell, ...]
    settings: dict[str, Any] = field(default_factory=dict)

    def cell(self, axes: str, case: str, offsets: bool, scaling: str = "raw",
             motion: str = "angular") -> StudyCell:
        for c in self.cells:
            if (c.axes, c.case, c.offsets, c.observability.scaling, c.motion) == (
                    axes, case, offsets, scaling, motion):
                return c
        raise KeyError((axes, case, offsets, scaling, motion))

    def to_dict(self) -> dict[str, Any]:
        return {
            "preset": self.preset.name,
            "description": self.preset.description,
            "settings": self.settings,
            "report": {"with_offsets": list(REPORT_TABLE[True]),
                       "without_offsets": list(REPORT_TABLE[False])},
            "cells": [c.to_dict() for c in self.cells],
        }

    def to_markdown(self) -> str:
        """The tables in the report's layout, one per axes convention, scaling and motion."""
        out = [f"# Excitation study: {self.preset.name}", "", self.preset.description, ""]
        groups = []
        for c in self.cells:
            key = (c.axes, c.observability.scaling, c.motion)
            if key not in groups:
                groups.append(key)
        for axes, scaling, motion in groups:
            title = f"ω prescribed in {axes} axes, {scaling} scaling"
            if motion != "angular":
                title += f", with {motion} linear motion"
            out += [f"## {title}", "", "| Direction | Excitation | | | |",
                    "|---|---|---|---|---|"]
            for k, axis in enumerate("xyz"):
                out.append(f"| ω_{axis} | " + " | ".join(
                    "sinus" if exc[k] else "null" for _, exc in CASES) + " |")
            out.append("| | **Measure of observability O** | | | |")
            for offsets, label in ((True, "Model with offset"), (False, "Model without offset")):
                vals = []
                for case, _ in CASES:
                    o = self.cell(axes, case, offsets, scaling, motion).observability
                    flag = "" if o.rank == o.n_parameters else f" (rank {o.rank}/{o.n_parameters})"
                    vals.append(f"{o.O:.4g}{flag}")
                out.append(f"| {label} | " + " | ".join(vals) + " |")
                if scaling == "raw" and motion == "angular":
                    out.append(f"| {label}, report | " + " | ".join(
                        f"{v:.4g}" for v in REPORT_TABLE[offsets]) + " |")
            out.append("")
            unobs = []
            for case, _ in CASES:
                for offsets in (True, False):
                    o = self.cell(axes, case, offsets, scaling, motion).observability
                    if o.unobservable:
                        tag = "with" if offsets else "without"
                        unobs.append(f"- {case}, {tag} offsets: unobservable "
                                     + ", ".join(o.unobservable))
            if unobs:
                out += unobs + [""]
        return "\n".join(out)


def simulate_case(
    preset: StudyPreset,
    excited: tuple[bool, bool, bool],
    *,
    axes: str = "world",
    linear: str = "none",
    leak: float = 0.0,
    duration: float | None = None,
    rate: float | None = None,
    seed: int = 0,
) -> PrescribedResult:
    """Simulate one excitation case of a preset.

    Parameters
    ----------
    preset : StudyPreset
    excited : tuple of bool
        Which of ω_x, ω_y, ω_z carry their sinusoid.
    axes : {'world', 'body'}
        Axes in which ω is prescribed.
    linear : {'none', 'constant', 'sinusoidal'}
        Linear velocity of the centre of mass: zero (the report's case), the constant
        ``preset.linear.amplitude`` (m/s), or the sinusoids of ``preset.linear``.
    leak : float
        Fraction of each sinusoid's amplitude left on the axes that are not excited, a model
        of the tracking error of a closed-loop simulation.
    duration, rate : float, optional
        Override the preset's.
    seed : int
        Noise seed.
    """
    keep = np.asarray(excited, dtype=float)
    amp = preset.angular.amplitude * (keep + leak * (1.0 - keep))
    angular = replace(preset.angular, amplitude=amp)
    if linear == "none":
        lin = Sinusoids()
    elif linear == "constant":
        lin = Sinusoids(bias=preset.linear.amplitude)
    elif linear == "sinusoidal":
        lin = preset.linear
    else:
        raise OptionError(f"linear must be none, constant or sinusoidal, not {linear!r}")
    motion = PrescribedMotion(angular=angular, angular_axes=axes, linear=lin)
    return simulate_prescribed(
        preset.load, preset.grasp, motion,
        duration=preset.duration if duration is None else duration,
        rate=preset.rate if rate is None else rate,
        noise_std=preset.noise_std, offsets=preset.offsets, seed=seed,
        source=f"<{preset.name}:{axes}:{''.join('xyz'[k] for k in range(3) if excited[k])}>",
    )


def excitation_study(  # noqa: PLR0913 - keyword-only, one per dimension of the study grid
    preset: str | StudyPreset = "thesis-sim",
    *,
    axes: tuple[str, ...] = ("world", "body"),
    scalings: tuple[str, ...] = ("raw",),
    motions: tuple[str, ...] = ("angular",),
    leak: float = 0.0,
    duration: float | None = None,
    rate: float | None = None,
    judge_noise: bool = True,
    seed: int = 0,
) -> ExcitationStudy:
    """Run the excitation study of §2.3.1.

    Parameters
    ----------
    preset : str or StudyPreset
        A name in :data:`PRESETS` or a preset.
    axes : tuple of {'world', 'body'}
        Conventions for the prescribed ω.
    scalings : tuple of {'raw', 'normalized'}
    motions : tuple of {'angular', 'constant', 'sinusoidal'}
        ``angular``: zero linear velocity (the report's case); ``constant`` and
        ``sinusoidal`` add that linear velocity of the centre of mass.
    leak, duration, rate, seed
        As in :func:`simulate_case`.
    judge_noise : bool
        Name the unobservable parameters (runs the batch estimator per cell).

    Returns
    -------
    ExcitationStudy

    Notes
    -----
    Each cell is ``analyze(make_problem(recording, model=preset.model, offsets=...))``, the
    same call as ``loadid observability``; the simulated kinematics are exact, so the
    regressor holds exactly the prescribed motion.
    """
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise OptionError(f"unknown preset {preset!r}; expected one of {sorted(PRESETS)}")
        preset = PRESETS[preset]
    for s in scalings:
        if s not in SCALINGS:
            raise OptionError(f"scaling must be one of {SCALINGS}, not {s!r}")
    cells = []
    for ax in axes:
        for motion in motions:
            linear = "none" if motion == "angular" else motion
            for case, excited in CASES:
                rec = simulate_case(preset, excited, axes=ax, linear=linear, leak=leak,
                                    duration=duration, rate=rate, seed=seed).recording
                for offsets in (True, False):
                    problem = make_problem(rec, model=preset.model, offsets=offsets)
                    for scaling in scalings:
                        obs = analyze(problem, scaling=scaling, judge_noise=judge_noise)
                        cells.append(StudyCell(ax, case, excited, offsets, motion, obs))
    settings = {
        "duration": preset.duration if duration is None else duration,
        "rate": preset.rate if rate is None else rate,
        "model": preset.model, "leak": leak, "axes": list(axes), "scalings": list(scalings),
        "motions": list(motions), "seed": seed,
    }
    return ExcitationStudy(preset=preset, cells=tuple(cells), settings=settings)
