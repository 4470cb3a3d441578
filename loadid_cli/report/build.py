"""Assemble an experiment report: every number first (``results.json``), then the figures.

:func:`build_report` runs the library's own functions (the batch estimator of ``loadid
estimate``, the RLS replay, the observability analysis, the excitation study) on a recording
and gathers their results into one JSON-ready dictionary; the HTML page
(:mod:`loadid_cli.report.html`) only formats numbers taken from it. :func:`write_report` writes
the folder atomically.
"""

from __future__ import annotations

import importlib
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from .._json import to_jsonable
from .._version import __version__
from ..errors import EstimationError, LoadidError
from ..estimators.base import Problem, make_problem
from ..estimators.batch import BatchLeastSquares
from ..frames import DerivativeSettings, grasp_geometry
from ..types import OFFSET_AXES, Recording
from . import figures as F
from ._style import AXIS_COLORS, encode_figure
from .urdf import urdf_inertial

__all__ = [
    "ReportSettings",
    "FigureRecord",
    "Report",
    "Progress",
    "build_report",
    "write_report",
    "estimate_rows",
    "truth_rows",
]

#: ``progress(stage, done, total)``; called by :func:`build_report` and :func:`write_report`.
Progress = Callable[[str, int, int], None]

_MAX_POINTS = 900  # per plotted line: about one point per pixel column


@dataclass(frozen=True)
class ReportSettings:
    """What to compute.

    Attributes
    ----------
    model, offsets, segment, derivative, threshold
        As for ``loadid estimate`` (:func:`~loadid_cli.estimators.base.make_problem`,
        :class:`~loadid_cli.estimators.batch.BatchLeastSquares`).
    sequences : tuple of (name, start, end)
        Sequences identified separately (``--sequence NAME=A:B``), as in figures 2.8–2.12.
    forgetting : float
        RLS forgetting factor λ (2.15).
    memory : float, optional
        RLS forgetting as a time constant τ (s), ``λ_k = exp(−Δt_k/τ)``, instead.
    tolerances : str, optional
        Convergence tolerances, ``mass=0.01,com=0.005,inertia=0.05,offset=0.05`` (any
        subset; see :class:`loadid_cli.estimators.sequences.Tolerances`).
    every : float
        Decimation of the RLS trajectory (s).
    window : float, optional
        Window of the persistent-excitation series (s); default: 2 s, at most a quarter of
        the shortest sequence.
    study : str, optional
        ``"excitation"`` adds the excitation-study table (§2.3.1).
    study_preset : str
    study_options : dict
        Keyword arguments of :func:`loadid_cli.study.excitation_study` (default: world and
        body axes, the preset's duration and rate).
    pe_ratio : float
        A persistent-excitation window is shaded as not exciting when the smallest eigenvalue
        of its information matrix per sample, in the column-equilibrated scaling, is below
        this fraction of the whole segment's (or when its rank is deficient).
    """

    model: str | None = None
    offsets: bool = True
    segment: tuple[float, float] | None = None
    derivative: DerivativeSettings | None = None
    threshold: float = 1.0
    sequences: tuple[tuple[str, float, float], ...] = ()
    forgetting: float = 1.0
    memory: float | None = None
    tolerances: str | None = None
    every: float = 0.05
    window: float | None = None
    study: str | None = None
    study_preset: str = "thesis-sim"
    study_options: dict = field(default_factory=dict)
    title: str | None = None
    pe_ratio: float = 1e-4


@dataclass(frozen=True)
class FigureRecord:
    """One figure of the report, encoded."""

    stem: str
    section: str
    title: str
    caption: str
    files: dict[str, bytes]


@dataclass(frozen=True)
class Report:
    """A built report.

    Attributes
    ----------
    results : dict
        JSON-ready: the keys of ``loadid estimate --json`` for the whole log (or segment), and
        under ``report`` every other number of the page.
    figures : tuple of FigureRecord
    urdf : str or None
        The ``<inertial>`` element, or None when the inertia is not identified.
    """

    results: dict[str, Any]
    figures: tuple[FigureRecord, ...]
    urdf: str | None
    html: str = ""


def _optional(module: str) -> Any | None:
    """A sibling library module, or None when it is not installed in this version."""
    try:
        return importlib.import_module(module, __package__)
    except ImportError:
        return None


# -- tables ----------------------------------------------------------------------------------
_IC = (((0, 0), "xx"), ((0, 1), "xy"), ((0, 2), "xz"), ((1, 1), "yy"), ((1, 2), "yz"),
       ((2, 2), "zz"))


def _num(x: Any) -> float:
    return float("nan") if x is None else float(x)


def estimate_rows(d: dict[str, Any]) -> list[dict[str, Any]]:
    """The quantities of an estimate's JSON, one row each: key, label, unit, value, std.

    Parameters
    ----------
    d : dict
        The JSON object of ``loadid estimate --json`` (numpy or plain values).
    """
    std = d.get("std") or {}
    rows = [{"key": "mass", "label": "mass m", "unit": "kg", "value": _num(d["mass"]),
             "std": _num(std.get("mass"))}]
    com, cs = d["com"], std.get("com") or [None] * 3
    for k, ax in enumerate("xyz"):
        rows.append({"key": f"com_{ax}", "label": f"centre of mass c_{ax}", "unit": "m",
                     "value": _num(com[k]), "std": _num(cs[k])})
    ic = d["inertia_com"]
    ics = std.get("inertia_com")
    for (i, j), lab in _IC:
        rows.append({"key": f"I_{lab}", "label": f"inertia about c, I_{lab}", "unit": "kg·m²",
                     "value": _num(ic[i][j]) if len(ic) else float("nan"),
                     "std": _num(ics[i][j]) if ics is not None and len(ics) else float("nan")})
    offs = d.get("offsets") or {}
    offs_std = std.get("offsets") or {}
    for owner, vals in offs.items():
        sv = offs_std.get(owner) or [None] * 6
        for k, ax in enumerate(OFFSET_AXES):
            rows.append({"key": f"{owner}/{ax}", "label": f"offset {owner}/{ax}",
                         "unit": "N" if ax[0] == "f" else "N·m", "value": _num(vals[k]),
                         "std": _num(sv[k])})
    return rows


def truth_rows(truth: dict[str, Any]) -> dict[str, float]:
    """The true values by row key (see :func:`estimate_rows`)."""
    out: dict[str, float] = {}
    if truth.get("mass") is not None:
        out["mass"] = float(truth["mass"])
    if truth.get("com") is not None:
        for k, ax in enumerate("xyz"):
            out[f"com_{ax}"] = float(truth["com"][k])
    if truth.get("inertia_com") is not None:
        ic = np.asarray(truth["inertia_com"], float)
        for (i, j), lab in _IC:
            out[f"I_{lab}"] = float(ic[i, j])
    for owner, vals in (truth.get("offsets") or {}).items():
        for k, ax in enumerate(OFFSET_AXES):
            out[f"{owner}/{ax}"] = float(vals[k])
    return out


def _errors(d: dict[str, Any], truth: dict[str, Any]) -> dict[str, Any]:
    """Errors of an estimate against the truth, in the terms of the accuracy bars."""
    out: dict[str, Any] = {}
    m, mt = _num(d["mass"]), truth.get("mass")
    if mt is not None:
        out["mass"] = m - mt
        out["mass_relative"] = (m - mt) / mt
    if truth.get("com") is not None:
        e = np.asarray([_num(x) for x in d["com"]]) - np.asarray(truth["com"], float)
        out["com"] = e
        out["com_norm"] = float(np.linalg.norm(e))
    if truth.get("inertia_com") is not None and len(d["inertia_com"]):
        it = np.asarray(truth["inertia_com"], float)
        ie = np.asarray([[_num(x) for x in row] for row in d["inertia_com"]]) - it
        big = float(np.max(np.linalg.eigvalsh(0.5 * (it + it.T))))
        out["inertia_com"] = ie
        out["inertia_com_max_abs"] = float(np.max(np.abs(ie)))
        out["inertia_com_relative_to_largest_moment"] = float(np.max(np.abs(ie)) / big)
    offs = {}
    for owner, vals in (d.get("offsets") or {}).items():
        tv = (truth.get("offsets") or {}).get(owner)
        if tv is not None:
            offs[owner] = np.asarray([_num(x) for x in vals]) - np.asarray(tv, float)
    if offs:
        out["offsets"] = offs
    return out


# -- helpers ---------------------------------------------------------------------------------
def _decimate(n: int, limit: int = _MAX_POINTS) -> slice:
    return slice(None, None, max(1, int(math.ceil(n / limit))))


def _intervals(start: np.ndarray, end: np.ndarray, flag: np.ndarray) -> list[list[float]]:
    """Merge the windows ``[start, end)`` where ``flag`` holds into disjoint intervals."""
    out: list[list[float]] = []
    for a, b, f in zip(start, end, flag, strict=True):
        if not f:
            continue
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], float(b))
        else:
            out.append([float(a), float(b)])
    return out


def _boundaries(settings: ReportSettings, t: np.ndarray) -> list[F.Boundary]:
    return [F.Boundary(name, max(a, float(t[0])), min(b, float(t[-1])))
            for name, a, b in settings.sequences]


def _runs(settings: ReportSettings, problem: Problem) -> list[tuple[str, Problem]]:
    """The identification runs: one per sequence, or the whole problem."""
    if not settings.sequences:
        return [("whole log" if settings.segment is None else "segment", problem)]
    seq_mod = _optional("..estimators.sequences")
    names = [n for n, _, _ in settings.sequences]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise EstimationError(f"sequence name {dup[0]!r} is given twice")
    out = []
    for name, a, b in settings.sequences:
        if seq_mod is not None:
            sub = seq_mod.restrict_to_sequence(problem, seq_mod.Sequence(name, a, b))
        else:
            sub = problem.restrict(a, b)
            if sub.n_samples == 0:
                raise EstimationError(
                    f"{problem.recording.source}: sequence {name}={a:g}:{b:g} s holds no "
                    f"sample; the samples used span {problem.t[0]:g} to {problem.t[-1]:g} s")
        out.append((name, sub))
    return out


def _identify(seq_mod: Any, estimator: Any, name: str, sub: Problem, span, truth, tol):
    """One run: the sequences module's ``identify`` (with convergence times) when present."""
    if seq_mod is None:
        if hasattr(estimator, "replay"):
            return estimator.replay(sub), None
        return estimator.fit(sub), None
    res = seq_mod.identify(sub, estimator, name=name, truth=truth,
                           truth_source=(truth or {}).get("_source") or "truth",
                           tolerances=tol)
    d = res.to_dict()
    d["span"] = list(span)
    return res, d


# -- sections --------------------------------------------------------------------------------
def _data_section(rec: Recording, problem: Problem) -> dict[str, Any]:
    t = rec.t
    dt = np.diff(t)
    src = Path(rec.source)
    out: dict[str, Any] = {
        "file": rec.source,
        "file_bytes": src.stat().st_size if src.is_file() else None,
        "n_samples": rec.n_samples,
        "t_start": float(t[0]),
        "t_end": float(t[-1]),
        "duration": float(t[-1] - t[0]),
        "rate_hz": float(1.0 / np.median(dt)) if dt.size else None,
        "max_gap_s": float(np.max(dt)) if dt.size else None,
        "sensors": list(rec.sensor_names),
        "reference": rec.reference,
        "accelerations": ("logged" if not problem.kinematics.derived
                          else "derived from the twist (Savitzky-Golay)"),
        "gravity": rec.gravity,
        "streams": [dict(s) for s in rec.streams],
        "extras": sorted(rec.extras),
        "used_samples": problem.n_samples,
        "used_span": [float(problem.t[0]), float(problem.t[-1])],
        "warnings": list(problem.warnings),
    }
    if len(rec.sensors) > 1:
        g = grasp_geometry(rec)
        out["grasp"] = [
            {"sensor": n, "position": g.positions[k],
             "rotation_rotvec_deg": Rotation.from_matrix(g.rotations[k]).as_rotvec(degrees=True),
             "max_position_deviation": g.max_position_deviation[k],
             "max_angle_deviation_deg": np.rad2deg(g.max_angle_deviation[k])}
            for k, n in enumerate(g.names)
        ]
    return out


def _observability_section(obs_mod: Any, problem: Problem, runs, settings: ReportSettings,
                           ) -> tuple[dict[str, Any], Any]:
    raw = obs_mod.analyze(problem, scaling="raw")
    norm = obs_mod.analyze(problem, scaling="normalized", judge_noise=False)
    out: dict[str, Any] = raw.to_dict()
    out["normalized"] = {"condition_number": norm.condition_number, "O": norm.O,
                         "sigma_min": norm.sigma_min, "sigma_max": norm.sigma_max}
    if settings.sequences:
        out["sequences"] = {}
        for name, sub in runs:
            o = obs_mod.analyze(sub, scaling="raw")
            out["sequences"][name] = {
                k: v for k, v in o.to_dict().items()
                if k in ("sigma_min", "sigma_max", "condition_number", "O", "rank",
                         "n_parameters", "n_samples", "t_span", "unobservable",
                         "unobservable_combinations")
            }
    span = float(problem.t[-1] - problem.t[0])
    shortest = min(float(sub.t[-1] - sub.t[0]) for _, sub in runs)
    window = settings.window if settings.window is not None else min(2.0, shortest / 4)
    series = None
    if window > 0 and window <= span:
        raw_s = obs_mod.excitation_series(problem, window, scaling="raw")
        norm_s = obs_mod.excitation_series(problem, window, scaling="normalized")
        p = problem.model.n_parameters
        # (2.17) judged in the column-equilibrated (unit-free) scaling, per sample: a window
        # is not exciting when its weakest direction carries less than pe_ratio of the
        # weakest direction's share over the whole segment, or when its rank is deficient.
        level = (norm.sigma_min**2 / norm.n_samples) if norm.rank == p else 0.0
        per_sample = norm_s.lambda_min / np.maximum(norm_s.n_samples, 1)
        threshold = settings.pe_ratio * level
        flag = (raw_s.rank < p) | (per_sample < threshold)
        out["series"] = raw_s.to_dict()
        out["series"]["lambda_min_per_sample_normalized"] = per_sample
        out["series"]["segment_lambda_min_per_sample_normalized"] = level
        out["series"]["threshold"] = threshold
        out["series"]["pe_ratio"] = settings.pe_ratio
        out["series"]["unexciting"] = _intervals(raw_s.t_start, raw_s.t_end, flag)
        out["series"]["criterion"] = (
            f"rank below {p}, or smallest eigenvalue per sample (normalized scaling) below "
            f"{settings.pe_ratio:g} of the whole segment's")
        series = (raw_s, per_sample, threshold)
    return out, series


def _theta_rows(d: dict[str, Any]) -> list[dict[str, Any]]:
    """Rows of the quantities the RLS replay tracks: m, c = mc/m, θ's inertia, offsets.

    Keys are those of :func:`loadid_cli.estimators.sequences.convergence_times`.
    """
    std = d.get("std") or {}
    cs = std.get("com") or [None] * 3
    rows = [{"key": "m", "label": "mass m", "unit": "kg", "value": _num(d["mass"]),
             "std": _num(std.get("mass"))}]
    rows += [{"key": f"c_{a}", "label": f"centre of mass c_{a}", "unit": "m",
              "value": _num(d["com"][k]), "std": _num(cs[k])} for k, a in enumerate("xyz")]
    for name, val in d["theta"].items():
        if name == "m" or name.startswith("mc_"):
            continue
        inertia = name.startswith("I_")
        rows.append({"key": name, "label": (f"{name} about the origin of {d['reference']}"
                                            if inertia else f"offset {name}"),
                     "unit": "kg·m²" if inertia else ("N" if name.rsplit("/", 1)[1][0] == "f"
                                                      else "N·m"),
                     "value": _num(val), "std": _num(d["theta_std"].get(name))})
    return rows


def _rls_section(rec_mod: Any, runs, settings: ReportSettings, batch_est: dict,
                 truth: dict | None):
    """RLS replay of every run; returns the JSON part and the replays by run name."""
    if rec_mod is None or not hasattr(rec_mod, "RecursiveLeastSquares"):
        raise NotImplementedError
    seq_mod = _optional("..estimators.sequences")
    try:
        rls = rec_mod.RecursiveLeastSquares(forgetting=settings.forgetting,
                                            memory=settings.memory, every=settings.every,
                                            threshold=settings.threshold)
    except ValueError as err:
        raise EstimationError(f"--lambda/--memory: {err}") from err
    lam = (f"memory τ = {settings.memory:g} s" if settings.memory is not None
           else f"forgetting factor λ = {settings.forgetting:g}")
    tol = None
    if seq_mod is not None:
        try:
            tol = seq_mod.Tolerances.parse(settings.tolerances)
        except ValueError as err:
            raise EstimationError(f"--tolerance: {err}") from err
    out: dict[str, Any] = {
        "description": (
            f"Recursive least squares (2.14) replayed sample by sample, {lam}, diffuse "
            f"start (P₀ = {rls.p0:g}·diag(s²) in units of "
            "the physical parameter scales s), against the batch estimate on the same "
            "samples; each run starts afresh. The inertia is θ's, about the origin of the "
            "reference sensor, as in the convergence figures."),
        "settings": {"forgetting": settings.forgetting, "memory": settings.memory,
                     "p0": rls.p0, "every": settings.every,
                     "reset": str(rls.reset)},
        "runs": {},
    }
    if tol is not None:
        out["convergence_tolerances"] = {"mass": tol.mass, "com": tol.com,
                                         "inertia": tol.inertia, "offset": tol.offset}
        out["convergence_reference"] = "truth" if truth is not None else "final"
    replays = {}
    spans = {n: (a, b) for n, a, b in settings.sequences}
    for name, sub in runs:
        res, d = _identify(seq_mod, rls, name, sub, spans.get(name, sub.segment), truth, tol)
        replays[name] = res
        d = to_jsonable(d if d is not None else res.estimate.to_dict())
        conv = d.get("convergence") or {}
        b_rows = {r["key"]: r for r in _theta_rows(batch_est[name])}
        rows = []
        for r in _theta_rows(d):
            b = b_rows.get(r["key"], {})
            rows.append({"key": r["key"], "label": r["label"], "unit": r["unit"],
                         "batch": b.get("value"), "batch_std": b.get("std"),
                         "rls": r["value"], "rls_std": r["std"],
                         "convergence_time": conv.get(r["key"])})
        out["runs"][name] = {"t_span": d["t_span"], "n_samples": d["n_samples"],
                             "resets": [e.t for e in res.resets], "rows": rows,
                             "unobservable": d["unobservable"], "estimate": d}
    return out, replays


def _tracking_pairs(rec: Recording) -> tuple[np.ndarray, np.ndarray] | None:
    """Desired and actual object angular velocity from the extras, when the log has them."""
    ex = rec.extras
    for actual in ("_a", ""):
        keys_d = [f"obj.w{a}_d" for a in "xyz"]
        keys_a = [f"obj.w{a}{actual}" for a in "xyz"]
        if all(k in ex for k in keys_d + keys_a):
            return (np.column_stack([ex[k] for k in keys_d]),
                    np.column_stack([ex[k] for k in keys_a]))
    return None


def _tracking_section(rec: Recording, baseline: Recording | None, problem: Problem):
    pair = _tracking_pairs(rec)
    if pair is None:
        return None, []
    runs = [("with the estimator", rec, pair)]
    if baseline is not None:
        bp = _tracking_pairs(baseline)
        if bp is None:
            raise LoadidError(f"{baseline.source}: no columns obj.wx_d … and obj.wx_a …; "
                              "expected the desired and actual object twist of a simulated log")
        runs.append(("baseline", baseline, bp))
    out: dict[str, Any] = {"columns": "obj.w{x,y,z}_d (desired), obj.w{x,y,z}_a (actual)",
                           "runs": {}}
    plot = []
    a, b = problem.segment
    for name, r, (wd, wa) in runs:
        keep = (r.t >= a) & (r.t < b)
        e = wa[keep] - wd[keep]
        rms = np.sqrt(np.mean(e**2, axis=0))
        out["runs"][name] = {"source": r.source, "rms_error": dict(zip("xyz", rms, strict=True)),
                             "rms_error_norm": float(np.sqrt(np.sum(rms**2))),
                             "max_abs_error": dict(zip("xyz", np.max(np.abs(e), axis=0),
                                                       strict=True))}
        sl = _decimate(int(keep.sum()))
        plot.append((f"{name} ({Path(r.source).name})", r.t[keep][sl], wd[keep][sl],
                     wa[keep][sl]))
    return out, plot


def _study_section(settings: ReportSettings):
    study_mod = _optional("..study")
    if study_mod is None:
        return None
    kw = {"axes": ("world", "body"), **settings.study_options}
    st = study_mod.excitation_study(settings.study_preset, **kw)
    d = st.to_dict()
    d["markdown"] = st.to_markdown()
    return d


# -- figures ---------------------------------------------------------------------------------
def _fig(stem: str, section: str, title: str, caption: str, fig) -> FigureRecord:
    return FigureRecord(stem, section, title, caption, encode_figure(fig, stem))


def _excitation_fig(rec: Recording, problem: Problem, bounds) -> FigureRecord:
    ref = rec.reference_stream
    idx = problem.index[_decimate(problem.n_samples)]
    fig = F.excitation_figure(rec.t[idx], ref.angular_velocity[idx], ref.force[idx],
                              rec.reference, bounds)
    return _fig("data_excitation", "data", "Excitation and measured force",
                f"Angular velocity (world axes) and force of the reference sensor "
                f"{rec.reference}, the samples used.", fig)


# -- the report ------------------------------------------------------------------------------
def build_report(
    recording: Recording,
    *,
    settings: ReportSettings | None = None,
    truth: dict[str, Any] | None = None,
    baseline: Recording | None = None,
    progress: Progress | None = None,
) -> Report:
    """Compute every section of the report of ``recording``.

    Parameters
    ----------
    recording : Recording
    settings : ReportSettings, optional
    truth : dict, optional
        True parameters with the keys of ``loadid estimate --json`` (``mass``, ``com``,
        ``inertia_com``, ``offsets``), e.g. a simulator's ``*.truth.json``.
    baseline : Recording, optional
        A second log of the same task without the estimator (nominal parameters), for the
        tracking comparison of figure 2.6.
    progress : callable, optional
        ``progress(stage, done, total)``.

    Returns
    -------
    Report

    Raises
    ------
    LoadidError
        As ``loadid estimate`` does, and when a sequence holds no sample.
    """
    s = settings or ReportSettings()
    steps = ["estimate", "observability", "rls", "tracking", "study", "figures", "html"]
    done = 0

    def tick(stage: str) -> None:
        nonlocal done
        if progress is not None:
            progress(stage, done, len(steps))
        done += 1

    tick("estimate")
    problem = make_problem(recording, model=s.model, offsets=s.offsets, segment=s.segment,
                           derivative=s.derivative)
    batch = BatchLeastSquares(threshold=s.threshold)
    runs = _runs(s, problem)
    bounds = _boundaries(s, problem.t)
    seq_mod = _optional("..estimators.sequences")
    # exactly what `loadid estimate [--sequence …] --json` computes and prints
    if seq_mod is not None:
        main = to_jsonable(seq_mod.identify(problem, batch).to_dict())
    else:
        main = to_jsonable(batch.fit(problem).to_dict())
    results: dict[str, Any] = dict(main)
    if s.sequences:
        results["sequences"] = {}
        for (name, sub), (_, a, b) in zip(runs, s.sequences, strict=True):
            res, d = _identify(seq_mod, batch, name, sub, (a, b), None, None)
            results["sequences"][name] = to_jsonable(d if d is not None else res.to_dict())
    omitted: dict[str, str] = {}
    rep: dict[str, Any] = {
        "loadid_version": __version__,
        "title": s.title or f"Identification report: {Path(recording.source).name}",
        "settings": {"model": problem.model.kind, "offsets": s.offsets,
                     "segment": list(problem.segment), "threshold": s.threshold,
                     "pe_ratio": s.pe_ratio,
                     "sequences": {n: [a, b] for n, a, b in s.sequences},
                     "forgetting": s.forgetting, "memory": s.memory, "every": s.every,
                     "window": s.window,
                     "derivative": (None if s.derivative is None else
                                    {"window": s.derivative.window,
                                     "order": s.derivative.order}),
                     "study": s.study},
        "data": _data_section(recording, problem),
    }
    rep["estimates"] = {
        "rows": estimate_rows(main),
        "sequences": {n: estimate_rows(d) for n, d in results.get("sequences", {}).items()},
    }
    if truth is not None:
        rep["truth"] = {"source": truth.get("_source"), "values": truth_rows(truth)}
        rep["errors"] = {"estimate": _errors(main, truth)}
        for n, d in results.get("sequences", {}).items():
            rep["errors"][n] = _errors(d, truth)
    figs: list[FigureRecord] = []

    tick("observability")
    obs_mod = _optional("..observability")
    series = None
    if obs_mod is None:
        omitted["observability"] = "loadid_cli.observability is not in this version"
    else:
        rep["observability"], series = _observability_section(obs_mod, problem, runs, s)

    tick("rls")
    trajectories = None
    rec_mod = _optional("..estimators.recursive")
    batch_by_run = results.get("sequences") or {runs[0][0]: main}
    try:
        rep["rls"], trajectories = _rls_section(rec_mod, runs, s, batch_by_run, truth)
    except NotImplementedError:
        omitted["rls"] = ("the RLS replay (loadid_cli.estimators.recursive) is not in this "
                          "version: no batch-against-RLS table and no convergence figures")

    tick("tracking")
    tracking, tracking_plot = _tracking_section(recording, baseline, problem)
    if tracking is None:
        omitted["tracking"] = ("the log has no desired and actual object twist "
                               "(columns obj.wx_d … obj.wx_a …)")
    else:
        rep["tracking"] = tracking

    tick("study")
    if s.study == "excitation":
        study = _study_section(s)
        if study is None:
            omitted["study"] = "loadid_cli.study is not in this version"
        else:
            rep["study"] = study

    tick("figures")
    figs.append(_excitation_fig(recording, problem, bounds))
    if series is not None:
        raw_s, per_sample, threshold = series
        ctr = 0.5 * (raw_s.t_start + raw_s.t_end)
        figs.append(_fig(
            "observability_pe", "observability", "Persistent excitation over time",
            f"Top: smallest eigenvalue of Σφᵀφ (2.17) per sample over {raw_s.window:g} s "
            "windows, columns equilibrated over the whole segment (unit-free), and the "
            f"threshold, {s.pe_ratio:g} of the whole segment's value. Bottom: the "
            "observability index O (2.23) of every window, raw units as in the report. "
            "Plotted at the window centres; shaded: not exciting.",
            F.pe_figure(ctr, per_sample, raw_s.O,
                        rep["observability"]["series"]["unexciting"], threshold=threshold,
                        window=raw_s.window, boundaries=bounds)))
    if trajectories is not None:
        figs.extend(_convergence_figures(trajectories, problem, truth, bounds))
    if tracking_plot:
        rms = "; ".join(
            f"{n}: RMS error " + ", ".join(f"ω_{a} {v:.3g}" for a, v in r["rms_error"].items())
            + " rad/s" for n, r in tracking["runs"].items())
        figs.append(_fig("tracking", "tracking", "Desired and actual angular velocity",
                         "Desired (dashed) and actual angular velocity of the object "
                         f"(cf. figure 2.6). {rms}.", F.tracking_figure(tracking_plot)))
    rep["figures"] = [{"stem": f.stem, "section": f.section, "title": f.title,
                       "caption": f.caption, "files": [f"figures/{k}" for k in f.files]}
                      for f in figs]

    urdf = None
    inertial_unobs = [n for n in main["unobservable"] if "/" not in n]
    if inertial_unobs:
        rep["urdf"] = {"file": None, "reason": (
            "the log leaves " + ", ".join(inertial_unobs) + " unobservable, so the payload "
            "has no complete mass, centre of mass and inertia to write")}
    elif main["physical_consistency"]["ok"] is False:
        failed = [k.replace("_", " ") for k, v in main["physical_consistency"]["checks"].items()
                  if v is False]
        rep["urdf"] = {"file": None, "reason": (
            "the estimate fails the physical-consistency check (" + ", ".join(failed) + "), "
            "and a URDF with it would break a simulator")}
    else:
        urdf = urdf_inertial(float(main["mass"]), np.asarray(main["com"], float),
                             np.asarray(main["inertia_com"], float),
                             frame=f"reference sensor {main['reference']}")
        rep["urdf"] = {"file": "payload.urdf.xml", "frame": main["reference"]}
    rep["omitted"] = omitted
    results["report"] = rep
    results = to_jsonable(results)

    tick("html")
    from .html import render_html

    html = render_html(results, figs)
    tick("done")
    return Report(results=results, figures=tuple(figs), urdf=urdf, html=html)


def _line(label: str, first: bool, unobservable: bool, t, value, std, truth, color) -> F.Line:
    """A trajectory line: dotted and without a band where the run leaves it unobservable."""
    return F.Line(label if first else "_nolegend_", t, value, None if unobservable else std,
                  truth, color, ":" if unobservable else "-")


def _convergence_figures(replays: dict, problem: Problem, truth: dict | None,
                         bounds) -> list[FigureRecord]:
    """Figures 2.4/2.8–2.9 (mass, com), 2.5/2.10 (inertia), 2.11–2.12 (offsets)."""
    names = problem.model.parameter_names
    tv = truth or {}
    t_com = tv.get("com")
    t_io = tv.get("inertia_origin")
    t_off = tv.get("offsets") or {}
    mass_lines, com_lines, diag_lines, off_lines = [], [], [], []
    off_groups = problem.model.offset_groups
    offsets: dict[str, tuple[list, list]] = {g: ([], []) for g in off_groups}
    resets: list[float] = []
    for k, (_, rp) in enumerate(replays.items()):
        tr = rp.trajectory
        first = k == 0
        unobs = set(rp.estimate.unobservable)
        sl = _decimate(len(tr), _MAX_POINTS // len(replays))  # one budget per figure
        t = tr.t[sl]
        th, sd = tr.theta[sl], tr.std[sl]
        col = {n: j for j, n in enumerate(names)}
        m, sm = th[:, col["m"]], sd[:, col["m"]]
        mass_lines.append(_line("$m$", first, "m" in unobs, t, m, sm, tv.get("mass"),
                                AXIS_COLORS[0]))
        for a, ax in enumerate("xyz"):
            mc, smc = th[:, col[f"mc_{ax}"]], sd[:, col[f"mc_{ax}"]]
            with np.errstate(divide="ignore", invalid="ignore"):
                c = mc / m
                # first order in σ_m/m; the m–mc correlation is not in the trajectory
                sc = np.sqrt((smc / m) ** 2 + (mc * sm / m**2) ** 2)
            com_lines.append(_line(
                f"$c_{ax}$", first, bool({"m", f"mc_{ax}"} & unobs), t, c, sc,
                None if t_com is None else float(t_com[a]), AXIS_COLORS[a]))
        for a, (i, j, lab) in enumerate(((0, 0, "xx"), (1, 1, "yy"), (2, 2, "zz"))):
            diag_lines.append(_line(
                f"$I_{{{lab}}}$", first, f"I_{lab}" in unobs, t,
                th[:, col[f"I_{lab}"]], sd[:, col[f"I_{lab}"]],
                None if t_io is None else float(np.asarray(t_io)[i, j]), AXIS_COLORS[a]))
        for a, (i, j, lab) in enumerate(((0, 1, "xy"), (0, 2, "xz"), (1, 2, "yz"))):
            off_lines.append(_line(
                f"$I_{{{lab}}}$", first, f"I_{lab}" in unobs, t,
                th[:, col[f"I_{lab}"]], sd[:, col[f"I_{lab}"]],
                None if t_io is None else float(np.asarray(t_io)[i, j]), AXIS_COLORS[a]))
        for g in off_groups:
            fl, tl = offsets[g]
            tg = t_off.get(g)
            for a, axis in enumerate(OFFSET_AXES):
                n = f"{g}/{axis}"
                line = _line(f"${axis[0]}_{axis[2]}$", first, n in unobs, t,
                              th[:, col[n]], sd[:, col[n]],
                              None if tg is None else float(tg[a]), AXIS_COLORS[a % 3])
                (fl if axis[0] == "f" else tl).append(line)
        resets.extend(e.t for e in rp.resets)
    ref = problem.model.reference
    out = [
        _fig("convergence_mass_com", "convergence", "Mass and centre of mass",
             f"RLS estimates of the mass and of the centre of mass c = mc/m in the frame of "
             f"{ref} against time (cf. figures 2.4, 2.8 and 2.9); the band of c is first order "
             "in σ_m/m.",
             F.time_series_figure([F.Panel("mass $m$ (kg)", tuple(mass_lines)),
                                   F.Panel("centre of mass $c$ (m)", tuple(com_lines))],
                                  boundaries=bounds, resets=resets)),
        _fig("convergence_inertia", "convergence", "Inertia parameters",
             f"RLS estimates of the inertia parameters of θ, about the origin of {ref} in its "
             "axes (cf. figures 2.5 and 2.10).",
             F.time_series_figure([F.Panel("moments of inertia (kg·m²)", tuple(diag_lines)),
                                   F.Panel("products of inertia (kg·m²)", tuple(off_lines))],
                                  boundaries=bounds, resets=resets)),
    ]
    for g in off_groups:
        fl, tl = offsets[g]
        who = ("the lumped offset G₁h̄ (net model), in the frame of " + ref
               if g == "lumped" else f"the offsets of {g}, in its own frame")
        out.append(_fig(
            f"convergence_offsets_{g}", "convergence", f"Offsets: {g}",
            f"RLS estimates of {who} (cf. figures 2.11 and 2.12).",
            F.time_series_figure([F.Panel("force offset (N)", tuple(fl)),
                                  F.Panel("torque offset (N·m)", tuple(tl))],
                                 boundaries=bounds, resets=resets)))
    return out


# -- writing ---------------------------------------------------------------------------------
def write_report(report: Report, out_dir: str | os.PathLike[str],
                 progress: Progress | None = None) -> list[Path]:
    """Write ``index.html``, ``figures/``, ``results.json`` and ``payload.urdf.xml``.

    The folder is written next to ``out_dir`` under a temporary name and renamed into place,
    so a reader never sees a half-written report. An existing ``out_dir`` is replaced only
    when it holds a previous report (an ``index.html`` or ``results.json``) or nothing.

    Returns
    -------
    list of Path
        The files written, relative to ``out_dir``.

    Raises
    ------
    LoadidError
        When ``out_dir`` exists and is not a report folder.
    """
    import json

    out = Path(out_dir)
    if out.exists():
        if not out.is_dir():
            raise LoadidError(f"{out}: exists and is not a folder; expected an output folder")
        if any(out.iterdir()) and not ((out / "index.html").exists()
                                       or (out / "results.json").exists()):
            raise LoadidError(f"{out}: folder is not empty and holds no report; "
                              "expected a new or a previous report folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    written: list[Path] = []
    try:
        (tmp / "figures").mkdir()
        n = sum(len(f.files) for f in report.figures)
        k = 0
        for fig in report.figures:
            for name, data in fig.files.items():
                (tmp / "figures" / name).write_bytes(data)
                written.append(Path("figures") / name)
                k += 1
                if progress is not None:
                    progress("writing figures", k, n)
        (tmp / "results.json").write_text(json.dumps(report.results, indent=2,
                                                     allow_nan=False) + "\n",
                                          encoding="utf-8")
        written.append(Path("results.json"))
        (tmp / "index.html").write_text(report.html, encoding="utf-8")
        written.append(Path("index.html"))
        if report.urdf is not None:
            (tmp / "payload.urdf.xml").write_text(report.urdf, encoding="utf-8")
            written.append(Path("payload.urdf.xml"))
        os.chmod(tmp, 0o755)
        old = None
        if out.exists():
            old = out.with_name(f".{out.name}.old-{os.getpid()}")
            os.replace(out, old)
        os.replace(tmp, out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return written
