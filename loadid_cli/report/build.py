"""Build an experiment report: compute every section once, then the figures, JSON and HTML.

:func:`build_report` runs the library's own functions on a recording (the batch estimator of
``loadid estimate``, the RLS replay, the observability analysis, the excitation study), once
each, and gathers their typed results into a :class:`~loadid_cli.report.content.ReportContent`.
Its :meth:`~loadid_cli.report.content.ReportContent.to_dict` is ``results.json``, and the HTML
page (:mod:`loadid_cli.report.html`) only formats numbers taken from it.
:func:`~loadid_cli.report.write.write_report` writes the folder.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from .. import observability as obs
from .._version import __version__
from ..errors import EstimationError, LoadidError, OptionError
from ..estimators.base import Estimate, Problem, make_problem
from ..estimators.batch import BatchLeastSquares
from ..estimators.consistent import ConsistentEstimate, consistent_from_estimate
from ..estimators.recursive import RecursiveLeastSquares
from ..estimators.sequences import (
    Identification,
    Sequence,
    Tolerances,
    identify,
    restrict_to_sequence,
)
from ..frames import DerivativeSettings, grasp_geometry
from ..identifiability import DEFAULT_THRESHOLD
from ..priors import PriorSpec
from ..study import excitation_study
from ..types import OFFSET_AXES, Recording
from ..validate import Validation, holdout_validation, split_problem
from . import figures as F
from . import validation as V
from ._style import AXIS_COLORS, encode_figure
from .content import (
    DataSummary,
    FigureRecord,
    GraspRow,
    HoldoutSection,
    ObservabilitySection,
    PESeries,
    ReportContent,
    RlsRow,
    RlsRun,
    RlsSection,
    TrackingRun,
    TrackingSection,
    UrdfInfo,
    estimate_rows,
    theta_rows,
    truth_rows,
    with_span,
)
from .html import render_html
from .urdf import urdf_inertial

__all__ = [
    "ReportSettings",
    "FigureRecord",
    "Report",
    "Progress",
    "STEPS",
    "DEFAULT_HOLDOUT",
    "HOLDOUT_BLOCKS",
    "build_report",
    "estimate_rows",
    "truth_rows",
]

#: ``progress(stage, done, total)``; called by :func:`build_report` before every step.
Progress = Callable[[str, int, int], None]

#: The steps of :func:`build_report`, in order (the stages given to ``progress``).
STEPS = ("estimate", "observability", "rls", "tracking", "validation", "study", "figures",
         "html")
#: Default share of the log held out for the validation section (``--holdout``).
DEFAULT_HOLDOUT = 0.2
#: The held-out share is spread over this many contiguous blocks, as ``estimate --holdout``.
HOLDOUT_BLOCKS = 5

_MAX_POINTS = 900  # per plotted line: about one point per pixel column
_HASH_CHUNK = 1 << 20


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
    consistent : bool
        Also compute the physically consistent estimate (``loadid estimate --consistent``);
        ``payload.urdf.xml`` is then written from it whenever it is complete.
    prior : InertialPrior or BoxPrior, optional
        Its prior (``--prior``; implies ``consistent``).
    holdout : float
        Share of the samples used that the validation section holds out, in
        :data:`HOLDOUT_BLOCKS` contiguous blocks (``loadid estimate --holdout``): a second batch
        fit on the rest predicts the wrench on them. 0: no validation section. The report's
        own estimate always uses every sample.
    """

    model: str | None = None
    offsets: bool = True
    segment: tuple[float, float] | None = None
    derivative: DerivativeSettings | None = None
    threshold: float = DEFAULT_THRESHOLD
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
    consistent: bool = False
    prior: PriorSpec | None = None
    holdout: float = DEFAULT_HOLDOUT


@dataclass(frozen=True)
class Report:
    """A built report.

    Attributes
    ----------
    content : ReportContent
        What the report says, typed.
    results : dict
        ``content.to_dict()``, made once: the content of ``results.json`` (the keys of
        ``loadid estimate --json`` for the whole log or segment, and under ``report`` every
        other number of the page).
    html : str
        The self-contained page, formatted from ``results``.
    """

    content: ReportContent
    results: dict[str, Any]
    html: str

    @property
    def figures(self) -> tuple[FigureRecord, ...]:
        return self.content.figures

    @property
    def urdf(self) -> str | None:
        """The ``<inertial>`` element, or None when the inertia is not identified."""
        return self.content.urdf.text


@dataclass(frozen=True)
class _Run:
    """One identification run: a sequence of the log, or the whole problem."""

    name: str
    span: tuple[float, float]
    problem: Problem


@dataclass(frozen=True)
class _Computed:
    """The results of the computing steps of :func:`build_report`, before the figures."""

    problem: Problem
    runs: tuple[_Run, ...]
    estimate: Identification
    sequences: dict[str, Identification]
    observability: ObservabilitySection
    rls: RlsSection
    tracking: TrackingSection | None
    tracking_plot: list = field(default_factory=list)
    validation: HoldoutSection | None = None

    @property
    def batch_by_run(self) -> dict[str, Identification]:
        return self.sequences or {self.runs[0].name: self.estimate}


# -- helpers -----------------------------------------------------------------------------------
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


def _runs(settings: ReportSettings, problem: Problem) -> tuple[_Run, ...]:
    """The identification runs: one per sequence, or the whole problem."""
    if not settings.sequences:
        name = "whole log" if settings.segment is None else "segment"
        return (_Run(name, tuple(float(x) for x in problem.segment), problem),)
    names = [n for n, _, _ in settings.sequences]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise EstimationError(f"sequence name {dup[0]!r} is given twice")
    return tuple(_Run(name, (a, b), restrict_to_sequence(problem, Sequence(name, a, b)))
                 for name, a, b in settings.sequences)


def _sha256(path: Path) -> str | None:
    """The SHA-256 of a log file (a folder log has none), printed in the page's header."""
    if not path.is_file():
        return None
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(_HASH_CHUNK), b""):
            h.update(block)
    return h.hexdigest()


def _settings_summary(s: ReportSettings, problem: Problem) -> dict[str, Any]:
    return {"model": problem.model.kind, "offsets": s.offsets,
            "segment": list(problem.segment), "threshold": s.threshold,
            "pe_ratio": s.pe_ratio, "sequences": {n: [a, b] for n, a, b in s.sequences},
            "forgetting": s.forgetting, "memory": s.memory, "every": s.every,
            "window": s.window,
            "derivative": (None if s.derivative is None else
                           {"window": s.derivative.window, "order": s.derivative.order}),
            "study": s.study, "holdout": s.holdout,
            **({"consistent": True, "prior": None if s.prior is None else s.prior.source}
               if s.consistent or s.prior is not None else {})}


# -- steps ---------------------------------------------------------------------------------------
def _data_summary(rec: Recording, problem: Problem) -> DataSummary:
    t = rec.t
    dt = np.diff(t)
    src = Path(rec.source)
    grasp = None
    if len(rec.sensors) > 1:
        g = grasp_geometry(rec)
        grasp = tuple(
            GraspRow(n, g.positions[k],
                     Rotation.from_matrix(g.rotations[k]).as_rotvec(degrees=True),
                     float(g.max_position_deviation[k]),
                     float(np.rad2deg(g.max_angle_deviation[k])))
            for k, n in enumerate(g.names))
    return DataSummary(
        file=rec.source, file_bytes=src.stat().st_size if src.is_file() else None,
        sha256=_sha256(src), n_samples=rec.n_samples, t_start=float(t[0]),
        t_end=float(t[-1]), duration=float(t[-1] - t[0]),
        rate_hz=float(1.0 / np.median(dt)) if dt.size else None,
        max_gap_s=float(np.max(dt)) if dt.size else None,
        sensors=tuple(rec.sensor_names), reference=rec.reference,
        accelerations=("logged" if not problem.kinematics.derived
                       else "derived from the twist (Savitzky-Golay)"),
        gravity=rec.gravity, streams=tuple(dict(s) for s in rec.streams),
        extras=tuple(sorted(rec.extras)), used_samples=problem.n_samples,
        used_span=(float(problem.t[0]), float(problem.t[-1])), warnings=tuple(problem.warnings),
        grasp=grasp)


def _estimate_step(problem: Problem, runs: tuple[_Run, ...], s: ReportSettings,
                   ) -> tuple[Identification, dict[str, Identification]]:
    """The batch fit of the samples used and of every sequence: what ``loadid estimate`` does."""
    batch = BatchLeastSquares(threshold=s.threshold)
    main = identify(problem, batch)
    if not s.sequences:
        return main, {}
    return main, {r.name: with_span(identify(r.problem, batch, name=r.name), r.span)
                  for r in runs}


def _analyze(problem: Problem, est: Estimate, s: ReportSettings) -> obs.Observability:
    """Observability in raw units, unobservable parameters from the batch fit it is handed."""
    return obs.analyze(problem, scaling="raw", threshold=s.threshold, estimate=est)


def _pe_series(problem: Problem, runs: tuple[_Run, ...], norm: obs.Observability,
               s: ReportSettings) -> PESeries | None:
    """The persistent-excitation series (2.17), and the stretches that are not exciting."""
    span = float(problem.t[-1] - problem.t[0])
    shortest = min(float(r.problem.t[-1] - r.problem.t[0]) for r in runs)
    window = s.window if s.window is not None else min(2.0, shortest / 4)
    if not 0 < window <= span:
        return None
    raw_s = obs.excitation_series(problem, window, scaling="raw")
    norm_s = obs.excitation_series(problem, window, scaling="normalized")
    p = problem.model.n_parameters
    # (2.17) judged in the column-equilibrated (unit-free) scaling, per sample: a window is not
    # exciting when its weakest direction carries less than pe_ratio of the weakest
    # direction's share over the whole segment, or when its rank is deficient.
    level = (norm.sigma_min**2 / norm.n_samples) if norm.rank == p else 0.0
    per_sample = norm_s.lambda_min / np.maximum(norm_s.n_samples, 1)
    threshold = s.pe_ratio * level
    flag = (raw_s.rank < p) | (per_sample < threshold)
    return PESeries(
        raw=raw_s, per_sample=per_sample, level=level, threshold=threshold,
        pe_ratio=s.pe_ratio,
        unexciting=tuple(tuple(x) for x in _intervals(raw_s.t_start, raw_s.t_end, flag)),
        criterion=(f"rank below {p}, or smallest eigenvalue per sample (normalized scaling) "
                   f"below {s.pe_ratio:g} of the whole segment's"))


def _observability_step(problem: Problem, runs: tuple[_Run, ...], main: Identification,
                        sequences: dict[str, Identification], s: ReportSettings,
                        ) -> ObservabilitySection:
    norm = obs.analyze(problem, scaling="normalized", judge_noise=False)
    return ObservabilitySection(
        raw=_analyze(problem, main.estimate, s), normalized=norm,
        sequences={r.name: _analyze(r.problem, sequences[r.name].estimate, s) for r in runs
                   if r.name in sequences},
        series=_pe_series(problem, runs, norm, s))


def _rls_rows(batch: Estimate, rls: Identification) -> tuple[RlsRow, ...]:
    b_rows = {r.key: r for r in theta_rows(batch)}
    conv = rls.convergence or {}
    out = []
    for r in theta_rows(rls.estimate):
        b = b_rows.get(r.key)
        out.append(RlsRow(r.key, r.label, r.unit, None if b is None else b.value,
                          None if b is None else b.std, r.value, r.std,
                          conv[r.key]["time"] if r.key in conv else None))
    return tuple(out)


def _rls_step(runs: tuple[_Run, ...], s: ReportSettings, batch_by_run: dict[str, Identification],
              truth: dict | None) -> RlsSection:
    """The RLS replay of every run against the batch fit of the same samples."""
    try:
        rls = RecursiveLeastSquares(forgetting=s.forgetting, memory=s.memory, every=s.every,
                                    threshold=s.threshold)
    except ValueError as err:
        raise EstimationError(f"--lambda/--memory: {err}") from err
    try:
        tol = Tolerances.parse(s.tolerances)
    except ValueError as err:
        raise EstimationError(f"--tolerance: {err}") from err
    lam = (f"memory τ = {s.memory:g} s" if s.memory is not None
           else f"forgetting factor λ = {s.forgetting:g}")
    source = (truth or {}).get("_source") or "truth"
    out = {}
    for r in runs:
        ident = with_span(identify(r.problem, rls, name=r.name, truth=truth,
                                   truth_source=source, tolerances=tol), r.span)
        out[r.name] = RlsRun(ident, _rls_rows(batch_by_run[r.name].estimate, ident))
    return RlsSection(
        description=(
            f"Recursive least squares (2.14) replayed sample by sample, {lam}, diffuse "
            f"start (P₀ = {rls.p0:g}·diag(s²) in units of the physical parameter scales s), "
            "against the batch estimate on the same samples; each run starts afresh. The "
            "inertia is θ's, about the origin of the reference sensor, as in the convergence "
            "figures."),
        settings={"forgetting": s.forgetting, "memory": s.memory, "p0": rls.p0,
                  "every": s.every, "reset": str(rls.reset)},
        tolerances=tol, reference="truth" if truth is not None else "final", runs=out)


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


def _tracking_step(rec: Recording, baseline: Recording | None, problem: Problem,
                   ) -> tuple[TrackingSection | None, list]:
    """Figure 2.6: desired against actual angular velocity, with and without the estimator."""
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
    out: dict[str, TrackingRun] = {}
    plot = []
    a, b = problem.segment
    for name, r, (wd, wa) in runs:
        keep = (r.t >= a) & (r.t < b)
        e = wa[keep] - wd[keep]
        out[name] = TrackingRun(r.source, np.sqrt(np.mean(e**2, axis=0)),
                                np.max(np.abs(e), axis=0))
        sl = _decimate(int(keep.sum()))
        plot.append((f"{name} ({Path(r.source).name})", r.t[keep][sl], wd[keep][sl],
                     wa[keep][sl]))
    return TrackingSection("obj.w{x,y,z}_d (desired), obj.w{x,y,z}_a (actual)", out), plot


def _spans(t: np.ndarray, idx: np.ndarray) -> tuple[tuple[float, float], ...]:
    """First and last time of every run of consecutive sample indices ``idx``."""
    cut = np.flatnonzero(np.diff(idx) > 1) + 1
    return tuple((float(t[r[0]]), float(t[r[-1]])) for r in np.split(idx, cut) if r.size)


def _validation_step(problem: Problem, s: ReportSettings,
                     ) -> tuple[HoldoutSection | None, str | None]:
    """The held-out check of ``loadid estimate --holdout``, or why there is none.

    The same split and fit as ``estimate --holdout F``: the batch estimator on all but the
    held-out blocks, then :func:`loadid_cli.validate.holdout_validation` on them.
    """
    if not s.holdout:
        return None, None
    try:
        fit, held = split_problem(problem, s.holdout, blocks=HOLDOUT_BLOCKS,
                                  derivative=s.derivative)
        est = BatchLeastSquares(threshold=s.threshold).fit(fit)
    except LoadidError as err:
        return None, f"--holdout {s.holdout:g}: {err}"
    hv = holdout_validation(fit, est, held, fraction=s.holdout, blocks=HOLDOUT_BLOCKS,
                            derivative=s.derivative)
    if hv.validation is None:
        return None, f"--holdout {s.holdout:g}: {hv.reason}"
    return HoldoutSection(s.holdout, HOLDOUT_BLOCKS, est, fit.n_samples,
                          _spans(problem.recording.t, held), hv.validation), None


def _consistent_urdf(ce: ConsistentEstimate, ref: str) -> UrdfInfo | None:
    """``payload.urdf.xml`` from a complete consistent estimate, naming what the prior set."""
    if not ce.complete:
        return None
    d = ce.to_dict()
    ic = np.asarray(d["inertia_com"], float)
    if np.linalg.eigvalsh(0.5 * (ic + ic.T))[0] <= 0:
        return UrdfInfo(None, reason=(
            "the consistent estimate lies on the boundary of the physical bodies ("
            + "; ".join(ce.active_constraints) + "), so its inertia is not positive definite; "
            "give a --prior"))
    return UrdfInfo(urdf_inertial(float(d["mass"]), np.asarray(d["com"], float), ic,
                                  frame=f"reference sensor {ref}", note=ce.urdf_note()),
                    frame=ref)


def _urdf_step(est: Estimate, consistent: ConsistentEstimate | None = None) -> UrdfInfo:
    """``payload.urdf.xml`` when the payload is complete and physically consistent (the
    consistent estimate's when there is one)."""
    if consistent is not None:
        info = _consistent_urdf(consistent, est.model.reference)
        if info is not None:
            return info
    inertial_unobs = [n for n in est.unobservable if "/" not in n]
    if inertial_unobs:
        return UrdfInfo(None, reason=(
            "the log leaves " + ", ".join(inertial_unobs) + " unobservable, so the payload "
            "has no complete mass, centre of mass and inertia to write"))
    q = est.quantities()
    cons = q["consistency"]
    if cons.ok is False:
        failed = [k.replace("_", " ") for k in cons.failed]
        return UrdfInfo(None, reason=(
            "the estimate fails the physical-consistency check (" + ", ".join(failed) + "), "
            "and a URDF with it would break a simulator"))
    v = q["values"]
    ref = est.model.reference
    return UrdfInfo(urdf_inertial(float(v["mass"]), np.asarray(v["com"], float),
                                  np.asarray(v["inertia_com"], float),
                                  frame=f"reference sensor {ref}"), frame=ref)


# -- figures -------------------------------------------------------------------------------------
def _fig(stem: str, section: str, title: str, caption: str, fig, *, alt: str,
         thesis: str = "") -> FigureRecord:
    return FigureRecord(stem, section, title, caption, encode_figure(fig, stem), alt=alt,
                        thesis=thesis)


def _excitation_fig(rec: Recording, problem: Problem, bounds) -> FigureRecord:
    ref = rec.reference_stream
    idx = problem.index[_decimate(problem.n_samples)]
    fig = F.excitation_figure(rec.t[idx], ref.angular_velocity[idx], ref.force[idx],
                              rec.reference, bounds)
    return _fig("data_excitation", "data", "Excitation and measured force",
                f"Angular velocity (world axes) and force of the reference sensor "
                f"{rec.reference}, the samples used.", fig,
                alt=(f"Two panels against time in seconds: the angular velocity ω_x, ω_y, ω_z "
                     f"of {rec.reference} in rad/s (world axes), and the force f_x, f_y, f_z "
                     f"it measures in N (its own axes)."))


def _pe_fig(series: PESeries, bounds) -> FigureRecord:
    raw_s = series.raw
    ctr = 0.5 * (raw_s.t_start + raw_s.t_end)
    n_bad = len(series.unexciting)
    return _fig(
        "observability_pe", "observability", "Persistent excitation over time",
        f"Top: smallest eigenvalue of Σφᵀφ (2.17) per sample over {raw_s.window:g} s "
        "windows, columns equilibrated over the whole segment (unit-free), and the "
        f"threshold, {series.pe_ratio:g} of the whole segment's value. Bottom: the "
        "observability index O (2.23) of every window, raw units as in the report. "
        "Plotted at the window centres; shaded: not exciting.",
        F.pe_figure(ctr, series.per_sample, raw_s.O, series.unexciting,
                    threshold=series.threshold, window=raw_s.window, boundaries=bounds),
        alt=(f"Two panels against time in seconds, one point per {raw_s.window:g} s window: "
             "the smallest eigenvalue of the information matrix per sample (unit-free) with "
             "its threshold dashed, and the observability index O; "
             + (f"{n_bad} stretch(es) shaded grey as not exciting." if n_bad
                else "no stretch is judged not exciting.")))


def _thesis_numbers(problem: Problem, sequences: bool) -> dict[str, str]:
    """The thesis figures that each convergence figure corresponds to.

    The thesis shows the simulated run (one sequence, the lumped offset) in figures 2.4–2.5,
    and the experiment of static and dynamic sequences in figures 2.8–2.10, with the offsets
    of its first and second sensor in figures 2.11 and 2.12; the tracking figure 2.6 belongs to
    the simulation, so the experiment's tracking has no number (and the numbers stay in the
    thesis's order).
    """
    out = {"mass_com": "2.8–2.9" if sequences else "2.4",
           "inertia": "2.10" if sequences else "2.5", "tracking": "" if sequences else "2.6"}
    groups = [g for g in problem.model.offset_groups if g != "lumped"]
    for g, number in zip(groups, ("2.11", "2.12"), strict=False):
        out[f"offsets_{g}"] = number
    return out


def _line(label: str, first: bool, unobservable: bool, t, value, std, truth, color) -> F.Line:
    """A trajectory line: dotted and without a band where the run leaves it unobservable."""
    return F.Line(label if first else "_nolegend_", t, value, None if unobservable else std,
                  truth, color, ":" if unobservable else "-")


@dataclass
class _Lines:
    """The lines of the convergence figures, gathered run by run."""

    mass: list = field(default_factory=list)
    com: list = field(default_factory=list)
    diag: list = field(default_factory=list)
    products: list = field(default_factory=list)
    offsets: dict[str, tuple[list, list]] = field(default_factory=dict)
    resets: list = field(default_factory=list)


def _add_run_lines(lines: _Lines, rp: Identification, names: tuple[str, ...], tv: dict,
                   first: bool, budget: int) -> None:
    tr = rp.trajectory
    unobs = set(rp.estimate.unobservable)
    sl = _decimate(len(tr), budget)
    t, th, sd = tr.t[sl], tr.theta[sl], tr.std[sl]
    col = {n: j for j, n in enumerate(names)}
    m, sm = th[:, col["m"]], sd[:, col["m"]]
    lines.mass.append(_line("$m$", first, "m" in unobs, t, m, sm, tv.get("mass"),
                            AXIS_COLORS[0]))
    t_com, t_io = tv.get("com"), tv.get("inertia_origin")
    for a, ax in enumerate("xyz"):
        mc, smc = th[:, col[f"mc_{ax}"]], sd[:, col[f"mc_{ax}"]]
        with np.errstate(divide="ignore", invalid="ignore"):
            c = mc / m
            # first order in σ_m/m; the m–mc correlation is not in the trajectory
            sc = np.sqrt((smc / m) ** 2 + (mc * sm / m**2) ** 2)
        lines.com.append(_line(f"$c_{ax}$", first, bool({"m", f"mc_{ax}"} & unobs), t, c, sc,
                               None if t_com is None else float(t_com[a]), AXIS_COLORS[a]))
    for target, pairs in ((lines.diag, ((0, 0, "xx"), (1, 1, "yy"), (2, 2, "zz"))),
                          (lines.products, ((0, 1, "xy"), (0, 2, "xz"), (1, 2, "yz")))):
        for a, (i, j, lab) in enumerate(pairs):
            n = f"I_{lab}"
            target.append(_line(f"$I_{{{lab}}}$", first, n in unobs, t, th[:, col[n]],
                                sd[:, col[n]],
                                None if t_io is None else float(np.asarray(t_io)[i, j]),
                                AXIS_COLORS[a]))
    for g, (fl, tl) in lines.offsets.items():
        tg = (tv.get("offsets") or {}).get(g)
        for a, axis in enumerate(OFFSET_AXES):
            n = f"{g}/{axis}"
            ln = _line(f"${axis[0]}_{axis[2]}$", first, n in unobs, t, th[:, col[n]],
                       sd[:, col[n]], None if tg is None else float(tg[a]),
                       AXIS_COLORS[a % 3])
            (fl if axis[0] == "f" else tl).append(ln)
    lines.resets.extend(e.t for e in rp.resets)


def _convergence_figures(runs: dict[str, RlsRun], problem: Problem, truth: dict | None,
                         bounds, thesis: dict[str, str]) -> list[FigureRecord]:
    """Figures 2.4/2.8–2.9 (mass, com), 2.5/2.10 (inertia), 2.11–2.12 (offsets)."""
    lines = _Lines(offsets={g: ([], []) for g in problem.model.offset_groups})
    for k, rr in enumerate(runs.values()):
        _add_run_lines(lines, rr.identification, problem.model.parameter_names, truth or {},
                       k == 0, _MAX_POINTS // len(runs))  # one budget per figure
    ref = problem.model.reference
    truth_txt = " The true values are dashed." if truth else ""
    ts = dict(boundaries=bounds, resets=lines.resets)
    out = [
        _fig("convergence_mass_com", "convergence", "Mass and centre of mass",
             f"RLS estimates of the mass and of the centre of mass c = mc/m in the frame of "
             f"{ref} against time; the band of c is first order in σ_m/m.",
             F.time_series_figure([F.Panel("mass $m$ (kg)", tuple(lines.mass)),
                                   F.Panel("centre of mass $c$ (m)", tuple(lines.com))], **ts),
             thesis=thesis["mass_com"],
             alt=("Two panels against time in seconds: the RLS estimate of the mass m in kg, "
                  f"and of the centre of mass c_x, c_y, c_z in m in the frame of {ref}, each "
                  "with its ±2σ band." + truth_txt)),
        _fig("convergence_inertia", "convergence", "Inertia parameters",
             f"RLS estimates of the inertia parameters of θ, about the origin of {ref} in its "
             "axes.",
             F.time_series_figure([
                 F.Panel("moments of inertia (kg·m²)", tuple(lines.diag)),
                 F.Panel("products of inertia (kg·m²)", tuple(lines.products))], **ts),
             thesis=thesis["inertia"],
             alt=("Two panels against time in seconds: the RLS estimates of the moments "
                  "I_xx, I_yy, I_zz and of the products I_xy, I_xz, I_yz in kg·m², about the "
                  f"origin of {ref}, each with its ±2σ band." + truth_txt)),
    ]
    for g, (fl, tl) in lines.offsets.items():
        who = ("the lumped offset G₁h̄ (net model), in the frame of " + ref
               if g == "lumped" else f"the offsets of {g}, in its own frame")
        out.append(_fig(
            f"convergence_offsets_{g}", "convergence", f"Offsets: {g}",
            f"RLS estimates of {who}.",
            F.time_series_figure([F.Panel("force offset (N)", tuple(fl)),
                                  F.Panel("torque offset (N·m)", tuple(tl))], **ts),
            thesis=thesis.get(f"offsets_{g}", ""),
            alt=(f"Two panels against time in seconds: the RLS estimates of {who}, the "
                 "force offsets f_x, f_y, f_z in N and the torque offsets t_x, t_y, t_z in "
                 "N·m, each with its ±2σ band." + truth_txt)))
    return out


def _tracking_fig(tracking: TrackingSection, plot: list, thesis: str) -> FigureRecord:
    rms = "; ".join(
        f"{n}: RMS error " + ", ".join(f"ω_{a} {v:.3g}" for a, v in zip(
            "xyz", r.rms_error, strict=True)) + " rad/s" for n, r in tracking.runs.items())
    return _fig("tracking", "tracking", "Desired and actual angular velocity",
                f"Desired (dashed) and actual angular velocity of the object. {rms}.",
                F.tracking_figure(plot), thesis=thesis,
                alt=(f"{len(plot)} column(s) of three panels against time in seconds, one "
                     "column per log (" + ", ".join(n for n, *_ in plot) + "): the desired "
                     "(dashed) and actual angular velocity ω_x, ω_y, ω_z of the object in "
                     f"rad/s. {rms}."))


def _validation_groups(v: Validation) -> list[tuple[str, slice]]:
    """The outputs drawn per figure: all six, or each sensor's six of a stacked check."""
    if len(v.outputs) <= 6:
        return [("", slice(None))]
    return [(v.outputs[k].rsplit(".", 1)[0], slice(k, k + 6))
            for k in range(0, len(v.outputs), 6)]


def _validation_figs(h: HoldoutSection) -> list[FigureRecord]:
    """Measured against predicted wrench on the held-out samples, and the residual."""
    v = h.validation
    sl = _decimate(v.n_samples)
    vp = replace(v, t=v.t[sl], measured=v.measured[sl], predicted=v.predicted[sl])
    blocks = (f"{len(h.held_out)} held-out blocks ({100 * h.fraction:g} % of the span, "
              f"{v.n_samples} samples)")
    fitted = f"the batch estimate fitted on the other {h.fit_samples} samples"
    out = []
    for group, cols in _validation_groups(v):
        names = v.outputs[cols][:6]
        suffix = f"_{group}" if group else ""
        who = f" of {group}" if group else ""
        axes = ", ".join(names)
        kind = {"net": "net wrench on the load at the reference origin",
                "single": "wrench of the reference sensor",
                "stacked": "wrench of the sensor, in its own frame"}[v.model]
        ratios = ", ".join(f"{n.rsplit('.', 1)[-1]} {r:.2f}" for n, r in
                           zip(names, v.ratio[cols][:6], strict=True))
        out.append(_fig(
            f"validation_wrench{suffix}", "validation",
            f"Measured and predicted wrench on the held-out samples{who}",
            f"The {kind} ({v.model} model): measured (solid) and predicted (dashed) from "
            f"{fitted}, on the {blocks}; force in N, torque in N·m. The blocks are drawn "
            "apart.",
            V.wrench_figure(vp, cols),
            alt=(f"{len(names)} panels against time in seconds, one per axis ({axes}): the "
                 "measured (solid) and predicted (dashed) force in N and torque in N·m on the "
                 f"held-out blocks{who}; the two lines lie on top of each other where the "
                 "estimate predicts the wrench.")))
        out.append(_fig(
            f"validation_residual{suffix}", "validation",
            f"Held-out residual{who}",
            f"Measured minus predicted wrench on the {blocks}, with the ±2σ band of the "
            "noise level (third differences of the measurement); force in N, torque in N·m. "
            "Each panel's title gives the ratio of the residual RMS to the noise level and "
            "the share of the residual variance explained by the motion (motion R²).",
            V.residual_figure(vp, cols),
            alt=(f"{len(names)} panels against time in seconds, one per axis ({axes}): the "
                 "residual, measured minus predicted, in N (force) and N·m (torque) on the "
                 f"held-out blocks{who}, inside a shaded ±2σ noise band; ratio of residual "
                 f"RMS to noise per axis: {ratios}.")))
    return out


def _figures_step(rec: Recording, c: _Computed, truth: dict | None, s: ReportSettings,
                  ) -> tuple[FigureRecord, ...]:
    """Every figure, in the order of the page (which is the thesis's order)."""
    bounds = _boundaries(s, c.problem.t)
    figs = [_excitation_fig(rec, c.problem, bounds)]
    if c.observability.series is not None:
        figs.append(_pe_fig(c.observability.series, bounds))
    thesis = _thesis_numbers(c.problem, bool(s.sequences))
    figs.extend(_convergence_figures(c.rls.runs, c.problem, truth, bounds, thesis))
    if c.tracking is not None:
        figs.append(_tracking_fig(c.tracking, c.tracking_plot, thesis["tracking"]))
    if c.validation is not None:
        figs.extend(_validation_figs(c.validation))
    return tuple(figs)


# -- the report ------------------------------------------------------------------------------------
def build_report(
    recording: Recording,
    *,
    settings: ReportSettings | None = None,
    truth: dict[str, Any] | None = None,
    baseline: Recording | None = None,
    progress: Progress | None = None,
) -> Report:
    """Compute every section of the report of ``recording``, each once.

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
        ``progress(stage, done, total)``, called before each of :data:`STEPS` and once at
        the end with ``done == total``.

    Returns
    -------
    Report

    Raises
    ------
    LoadidError
        As ``loadid estimate`` does, and when a sequence holds no sample.

    Notes
    -----
    The batch fit of each run is made once and handed to the observability analysis and to
    the batch-against-RLS table; the RLS replay of each run is made once and gives both the
    table and the convergence figures.
    """
    s = settings or ReportSettings()
    if not 0.0 <= s.holdout < 1.0:
        raise OptionError(f"--holdout must be in [0, 1) (0: no validation), not {s.holdout:g}")

    def tick(stage: str) -> None:
        if progress is not None:
            progress(stage, STEPS.index(stage) if stage in STEPS else len(STEPS), len(STEPS))

    tick("estimate")
    problem = make_problem(recording, model=s.model, offsets=s.offsets, segment=s.segment,
                           derivative=s.derivative)
    runs = _runs(s, problem)
    main, sequences = _estimate_step(problem, runs, s)
    consistent = (consistent_from_estimate(main.estimate, s.prior, problem=problem)
                  if s.consistent or s.prior is not None else None)
    tick("observability")
    observability = _observability_step(problem, runs, main, sequences, s)
    tick("rls")
    rls = _rls_step(runs, s, sequences or {runs[0].name: main}, truth)
    tick("tracking")
    tracking, tracking_plot = _tracking_step(recording, baseline, problem)
    tick("validation")
    validation, no_validation = _validation_step(problem, s)
    tick("study")
    study = (excitation_study(s.study_preset, **{"axes": ("world", "body"), **s.study_options})
             if s.study == "excitation" else None)
    tick("figures")
    computed = _Computed(problem, runs, main, sequences, observability, rls, tracking,
                         tracking_plot, validation)
    figures = _figures_step(recording, computed, truth, s)
    omitted = {} if tracking is not None else {
        "tracking": "the log has no desired and actual object twist (columns obj.wx_d … "
                    "obj.wx_a …)"}
    if no_validation is not None:
        omitted["validation"] = no_validation
    content = ReportContent(
        version=__version__,
        title=s.title or f"Identification report: {Path(recording.source).name}",
        settings=_settings_summary(s, problem), data=_data_summary(recording, problem),
        estimate=main, sequences=sequences, truth=truth, observability=observability,
        rls=rls, tracking=tracking, study=study, figures=figures,
        urdf=_urdf_step(main.estimate, consistent), omitted=omitted,
        consistent=None if consistent is None else consistent.to_dict(),
        validation=validation)
    tick("html")
    results = content.to_dict()
    html = render_html(results, figures)
    tick("done")
    return Report(content=content, results=results, html=html)
