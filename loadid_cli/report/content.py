"""What a report says: frozen dataclasses built from the library's typed results.

:func:`~loadid_cli.report.build.build_report` fills a :class:`ReportContent` from the typed
results of the estimators (:class:`~loadid_cli.estimators.sequences.Identification`, whose
:class:`~loadid_cli.estimators.base.Estimate` is never serialised and parsed back), the
observability analysis (:class:`~loadid_cli.observability.Observability`,
:class:`~loadid_cli.observability.ExcitationSeries`) and the excitation study. The one place
where they become JSON is :meth:`ReportContent.to_dict`, the content of ``results.json``: its
top level is the same conversion as ``loadid estimate --json``, and the page
(:mod:`loadid_cli.report.html`) formats that same dictionary, so the page and the file cannot
disagree.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from .._json import to_jsonable
from ..estimators.base import Estimate
from ..estimators.sequences import Identification, Tolerances
from ..observability import ExcitationSeries, Observability
from ..study import ExcitationStudy
from ..types import OFFSET_AXES
from ..validate import Validation

__all__ = [
    "Row",
    "RlsRow",
    "TruthErrors",
    "GraspRow",
    "DataSummary",
    "PESeries",
    "ObservabilitySection",
    "RlsRun",
    "RlsSection",
    "TrackingRun",
    "TrackingSection",
    "HoldoutSection",
    "FigureRecord",
    "UrdfInfo",
    "ReportContent",
    "estimate_rows",
    "theta_rows",
    "truth_rows",
    "truth_errors",
    "identification_json",
]

#: The six entries of a symmetric 3×3 inertia, with their label suffixes.
_IC = (((0, 0), "xx"), ((0, 1), "xy"), ((0, 2), "xz"), ((1, 1), "yy"), ((1, 2), "yz"),
       ((2, 2), "zz"))
#: The fields of ``sequences.<name>`` in the observability section.
_SEQUENCE_OBS_KEYS = ("sigma_min", "sigma_max", "condition_number", "O", "rank",
                      "n_parameters", "n_samples", "t_span", "unobservable",
                      "unobservable_combinations")


def identification_json(ident: Identification, *, span: bool = False) -> dict[str, Any]:
    """The JSON object of ``loadid estimate --json`` for one identification.

    The one conversion that the CLI and ``results.json`` share: the typed result's
    ``to_dict`` under :func:`loadid_cli._json.to_jsonable` (NaN and inf become null).
    """
    return to_jsonable(ident.to_dict(span=span))


# -- rows of the tables ------------------------------------------------------------------------
@dataclass(frozen=True)
class Row:
    """One quantity of an estimate: key, label, unit, value and standard error (NaN: none)."""

    key: str
    label: str
    unit: str
    value: float
    std: float

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class RlsRow:
    """A row of the batch-against-RLS table."""

    key: str
    label: str
    unit: str
    batch: float | None
    batch_std: float | None
    rls: float
    rls_std: float
    convergence_time: float | None

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _inertial(est: Estimate) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Values and standard errors of mass, com and inertias of an estimate."""
    q = est.quantities()
    return q["values"], q["std"]


def _offset_unit(axis: str) -> str:
    return "N" if axis[0] == "f" else "N·m"


def estimate_rows(est: Estimate) -> tuple[Row, ...]:
    """The quantities of an estimate, one row each (mass, com, inertia about c, offsets).

    Parameters
    ----------
    est : Estimate

    Returns
    -------
    tuple of Row
        NaN where the estimate leaves a value or its standard error undetermined.
    """
    q, s = _inertial(est)
    rows = [Row("mass", "mass m", "kg", float(q["mass"]), float(s["mass"]))]
    rows += [Row(f"com_{ax}", f"centre of mass c_{ax}", "m", float(q["com"][k]),
                 float(s["com"][k])) for k, ax in enumerate("xyz")]
    ic, ics = np.asarray(q["inertia_com"], float), np.asarray(s["inertia_com"], float)
    rows += [Row(f"I_{lab}", f"inertia about c, I_{lab}", "kg·m²", float(ic[i, j]),
                 float(ics[i, j])) for (i, j), lab in _IC]
    vals, stds = est.offsets()
    for owner, v in vals.items():
        rows += [Row(f"{owner}/{ax}", f"offset {owner}/{ax}", _offset_unit(ax), float(v[k]),
                     float(stds[owner][k])) for k, ax in enumerate(OFFSET_AXES)]
    return tuple(rows)


def theta_rows(est: Estimate) -> tuple[Row, ...]:
    """Rows of the quantities the RLS replay tracks: m, c = mc/m, θ's inertia, offsets.

    Keys are those of :func:`loadid_cli.estimators.sequences.convergence_times`.
    """
    q, s = _inertial(est)
    rows = [Row("m", "mass m", "kg", float(q["mass"]), float(s["mass"]))]
    rows += [Row(f"c_{a}", f"centre of mass c_{a}", "m", float(q["com"][k]), float(s["com"][k]))
             for k, a in enumerate("xyz")]
    std = np.where(est.observable, est.std, np.nan)
    ref = est.model.reference
    for k, name in enumerate(est.parameter_names):
        if name == "m" or name.startswith("mc_"):
            continue
        if name.startswith("I_"):
            label, unit = f"{name} about the origin of {ref}", "kg·m²"
        else:
            label, unit = f"offset {name}", _offset_unit(name.rsplit("/", 1)[1])
        rows.append(Row(name, label, unit, float(est.theta[k]), float(std[k])))
    return tuple(rows)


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


@dataclass(frozen=True)
class TruthErrors:
    """Errors of an estimate against the truth, in the terms of the accuracy bars.

    Fields are None when the truth does not give the quantity.
    """

    mass: float | None = None
    mass_relative: float | None = None
    com: np.ndarray | None = None
    com_norm: float | None = None
    inertia_com: np.ndarray | None = None
    inertia_com_max_abs: float | None = None
    inertia_com_relative_to_largest_moment: float | None = None
    offsets: dict[str, np.ndarray] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in fields(self)
               if f.name != "offsets" and getattr(self, f.name) is not None}
        if self.offsets:
            out["offsets"] = dict(self.offsets)
        return out


def truth_errors(est: Estimate, truth: dict[str, Any]) -> TruthErrors:
    """Estimate minus truth: mass (absolute, relative), com, inertia about c, offsets."""
    q, _ = _inertial(est)
    kw: dict[str, Any] = {}
    m, mt = float(q["mass"]), truth.get("mass")
    if mt is not None:
        kw.update(mass=m - mt, mass_relative=(m - mt) / mt)
    if truth.get("com") is not None:
        e = np.asarray(q["com"], float) - np.asarray(truth["com"], float)
        kw.update(com=e, com_norm=float(np.linalg.norm(e)))
    if truth.get("inertia_com") is not None:
        it = np.asarray(truth["inertia_com"], float)
        ie = np.asarray(q["inertia_com"], float) - it
        big = float(np.max(np.linalg.eigvalsh(0.5 * (it + it.T))))
        kw.update(inertia_com=ie, inertia_com_max_abs=float(np.max(np.abs(ie))),
                  inertia_com_relative_to_largest_moment=float(np.max(np.abs(ie)) / big))
    true_offsets = truth.get("offsets") or {}
    vals, _ = est.offsets()
    kw["offsets"] = {owner: np.asarray(v, float) - np.asarray(true_offsets[owner], float)
                     for owner, v in vals.items() if true_offsets.get(owner) is not None}
    return TruthErrors(**kw)


# -- sections ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class GraspRow:
    """One sensor's mean pose in the reference frame, and how far it moved."""

    sensor: str
    position: np.ndarray
    rotation_rotvec_deg: np.ndarray
    max_position_deviation: float
    max_angle_deviation_deg: float

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class DataSummary:
    """The log: file, samples, rates, sensors, streams, and the samples used."""

    file: str
    file_bytes: int | None
    sha256: str | None
    n_samples: int
    t_start: float
    t_end: float
    duration: float
    rate_hz: float | None
    max_gap_s: float | None
    sensors: tuple[str, ...]
    reference: str
    accelerations: str
    gravity: np.ndarray
    streams: tuple[dict, ...]
    extras: tuple[str, ...]
    used_samples: int
    used_span: tuple[float, float]
    warnings: tuple[str, ...]
    grasp: tuple[GraspRow, ...] | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "grasp":
                if v is not None:
                    out["grasp"] = [g.to_dict() for g in v]
            elif f.name == "streams":
                out["streams"] = [dict(s) for s in v]
            elif isinstance(v, tuple):
                out[f.name] = list(v)
            else:
                out[f.name] = v
        return out


@dataclass(frozen=True)
class PESeries:
    """The persistent-excitation series (2.17) and the windows judged not exciting."""

    raw: ExcitationSeries
    per_sample: np.ndarray
    level: float
    threshold: float
    pe_ratio: float
    unexciting: tuple[tuple[float, float], ...]
    criterion: str

    def to_dict(self) -> dict[str, Any]:
        out = self.raw.to_dict()
        out.update({
            "lambda_min_per_sample_normalized": self.per_sample,
            "segment_lambda_min_per_sample_normalized": self.level,
            "threshold": self.threshold,
            "pe_ratio": self.pe_ratio,
            "unexciting": [list(x) for x in self.unexciting],
            "criterion": self.criterion,
        })
        return out


@dataclass(frozen=True)
class ObservabilitySection:
    """Observability of the samples used (raw and normalized), per sequence, and over time."""

    raw: Observability
    normalized: Observability
    sequences: dict[str, Observability] = field(default_factory=dict)
    series: PESeries | None = None

    def to_dict(self) -> dict[str, Any]:
        out = self.raw.to_dict()
        n = self.normalized
        out["normalized"] = {"condition_number": n.condition_number, "O": n.O,
                             "sigma_min": n.sigma_min, "sigma_max": n.sigma_max}
        if self.sequences:
            out["sequences"] = {}
            for name, o in self.sequences.items():
                d = o.to_dict()
                out["sequences"][name] = {k: d[k] for k in d if k in _SEQUENCE_OBS_KEYS}
        if self.series is not None:
            out["series"] = self.series.to_dict()
        return out


@dataclass(frozen=True)
class RlsRun:
    """The RLS replay of one run against the batch estimate of the same samples."""

    identification: Identification
    rows: tuple[RlsRow, ...]

    def to_dict(self) -> dict[str, Any]:
        d = identification_json(self.identification, span=True)
        return {"t_span": d["t_span"], "n_samples": d["n_samples"],
                "resets": [e.t for e in self.identification.resets],
                "rows": [r.to_dict() for r in self.rows],
                "unobservable": d["unobservable"], "estimate": d}


@dataclass(frozen=True)
class RlsSection:
    """Batch against recursive least squares, per run."""

    description: str
    settings: dict[str, Any]
    tolerances: Tolerances
    reference: str
    runs: dict[str, RlsRun]

    def to_dict(self) -> dict[str, Any]:
        tol = self.tolerances
        return {"description": self.description, "settings": dict(self.settings),
                "runs": {n: r.to_dict() for n, r in self.runs.items()},
                "convergence_tolerances": {"mass": tol.mass, "com": tol.com,
                                           "inertia": tol.inertia, "offset": tol.offset},
                "convergence_reference": self.reference}


@dataclass(frozen=True)
class TrackingRun:
    """Desired against actual object angular velocity of one log."""

    source: str
    rms_error: np.ndarray
    max_abs_error: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        rms = self.rms_error
        return {"source": self.source, "rms_error": dict(zip("xyz", rms, strict=True)),
                "rms_error_norm": float(np.sqrt(np.sum(rms**2))),
                "max_abs_error": dict(zip("xyz", self.max_abs_error, strict=True))}


@dataclass(frozen=True)
class TrackingSection:
    columns: str
    runs: dict[str, TrackingRun]

    def to_dict(self) -> dict[str, Any]:
        return {"columns": self.columns, "runs": {n: r.to_dict() for n, r in self.runs.items()}}


@dataclass(frozen=True)
class HoldoutSection:
    """The held-out check (``--holdout F``): a fit without contiguous blocks, checked on them.

    Attributes
    ----------
    fraction : float
        Share of the span held out.
    blocks : int
        The span is cut into this many parts, the last ``fraction`` of each held out
        (:func:`loadid_cli.validate.holdout_split`).
    fit : Estimate
        The batch fit of the remaining samples (not the report's estimate, which uses all).
    fit_samples : int
    held_out : tuple of (start, end)
        The held-out blocks (s), first and last sample of each.
    validation : Validation
        The comparison on the held-out samples, as ``loadid estimate --holdout F`` makes it.
    """

    fraction: float
    blocks: int
    fit: Estimate
    fit_samples: int
    held_out: tuple[tuple[float, float], ...]
    validation: Validation

    def to_dict(self) -> dict[str, Any]:
        return {"fraction": self.fraction, "blocks": self.blocks,
                "held_out": [list(b) for b in self.held_out],
                "fit": {"n_samples": self.fit_samples,
                        "unobservable": list(self.fit.unobservable),
                        "rows": [r.to_dict() for r in estimate_rows(self.fit)]},
                **self.validation.to_dict()}


@dataclass(frozen=True)
class FigureRecord:
    """One figure of the report, encoded.

    Attributes
    ----------
    stem, section, title, caption : str
    files : dict of str to bytes
        ``{stem}.png`` and ``{stem}.svg``.
    alt : str
        Text alternative of the figure (what it shows), for the HTML ``alt`` attribute.
    thesis : str
        The figure numbers of the thesis that it corresponds to (e.g. ``"2.4, 2.8–2.9"``),
        or empty.
    """

    stem: str
    section: str
    title: str
    caption: str
    files: dict[str, bytes]
    alt: str = ""
    thesis: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"stem": self.stem, "section": self.section, "title": self.title,
                "caption": self.caption, "files": [f"figures/{k}" for k in self.files]}


@dataclass(frozen=True)
class UrdfInfo:
    """``payload.urdf.xml``, or why there is none."""

    text: str | None
    frame: str | None = None
    reason: str | None = None

    def to_dict(self) -> dict[str, Any]:
        if self.text is None:
            return {"file": None, "reason": self.reason}
        return {"file": "payload.urdf.xml", "frame": self.frame}


@dataclass(frozen=True)
class ReportContent:
    """Everything a report says, before it becomes JSON and HTML.

    Attributes
    ----------
    version, title : str
    settings : dict
        The settings in force (model kind and segment resolved).
    data : DataSummary
    estimate : Identification
        The batch estimate of the samples used (``loadid estimate``).
    sequences : dict of str to Identification
        The batch estimate of every sequence (``loadid estimate --sequence``), with its span.
    truth : dict or None
        The true parameters (a ``*.truth.json``).
    observability : ObservabilitySection
    rls : RlsSection
    tracking : TrackingSection or None
    study : ExcitationStudy or None
    figures : tuple of FigureRecord
    urdf : UrdfInfo
    omitted : dict of str to str
        Sections left out, with the reason.
    consistent : dict or None
        The ``consistent`` object of ``loadid estimate --consistent --json``, when asked for.
    validation : HoldoutSection or None
        The held-out check (``--holdout``), when asked for and possible.
    """

    version: str
    title: str
    settings: dict[str, Any]
    data: DataSummary
    estimate: Identification
    sequences: dict[str, Identification]
    truth: dict[str, Any] | None
    observability: ObservabilitySection
    rls: RlsSection
    tracking: TrackingSection | None
    study: ExcitationStudy | None
    figures: tuple[FigureRecord, ...]
    urdf: UrdfInfo
    omitted: dict[str, str]
    consistent: dict[str, Any] | None = None
    validation: HoldoutSection | None = None

    def _truth_parts(self) -> dict[str, Any]:
        if self.truth is None:
            return {}
        errors = {"estimate": truth_errors(self.estimate.estimate, self.truth).to_dict()}
        for n, ident in self.sequences.items():
            errors[n] = truth_errors(ident.estimate, self.truth).to_dict()
        return {"truth": {"source": self.truth.get("_source"),
                          "values": truth_rows(self.truth)},
                "errors": errors}

    def to_dict(self) -> dict[str, Any]:
        """The content of ``results.json`` (JSON-ready: lists, floats, null for NaN).

        Its keys but ``report`` are those of ``loadid estimate --json`` with the same options;
        ``report`` holds every other number of the page.
        """
        results = identification_json(self.estimate)
        if self.consistent is not None:
            results["consistent"] = self.consistent
        if self.sequences:
            results["sequences"] = {n: identification_json(i, span=True)
                                    for n, i in self.sequences.items()}
        rep: dict[str, Any] = {
            "loadid_version": self.version,
            "title": self.title,
            "settings": self.settings,
            "data": self.data.to_dict(),
            "estimates": {
                "rows": [r.to_dict() for r in estimate_rows(self.estimate.estimate)],
                "sequences": {n: [r.to_dict() for r in estimate_rows(i.estimate)]
                              for n, i in self.sequences.items()},
            },
            **self._truth_parts(),
            "observability": self.observability.to_dict(),
            "rls": self.rls.to_dict(),
        }
        if self.tracking is not None:
            rep["tracking"] = self.tracking.to_dict()
        if self.validation is not None:
            rep["validation"] = self.validation.to_dict()
        if self.study is not None:
            rep["study"] = {**self.study.to_dict(), "markdown": self.study.to_markdown()}
        rep["figures"] = [f.to_dict() for f in self.figures]
        rep["urdf"] = self.urdf.to_dict()
        rep["omitted"] = dict(self.omitted)
        results["report"] = rep
        return to_jsonable(results)


def with_span(ident: Identification, span: tuple[float, float]) -> Identification:
    """The identification with the requested interval of its sequence."""
    return replace(ident, span=(float(span[0]), float(span[1])))
