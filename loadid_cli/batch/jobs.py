"""One log, one task: discovery of the logs, their content hash, and the estimate of one log.

A task is a plain function of picklable arguments (:func:`run_job`), so that a process pool and
a Dask worker run exactly the same code. Its result is the ``loadid estimate --json`` object of
the log, or the one-line error that ``loadid estimate`` would have printed.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import time
from dataclasses import asdict, dataclass, field, fields
from datetime import UTC, datetime
from glob import glob
from pathlib import Path
from typing import Any

import numpy as np

from .._json import to_jsonable
from ..errors import DataFormatError, LoadidError
from ..estimators.base import make_problem
from ..estimators.batch import BatchLeastSquares
from ..estimators.consistent import consistent_from_estimate
from ..estimators.sequences import Sequence, identify, identify_sequences
from ..identifiability import DEFAULT_THRESHOLD
from ..io import load, load_mapping
from ..observability import analyze
from ..priors import parse_prior

__all__ = [
    "EstimateSettings",
    "LogJob",
    "LogResult",
    "LOG_SUFFIXES",
    "MAP_NAME",
    "discover_logs",
    "content_hash",
    "make_jobs",
    "estimate_log",
    "run_job",
]

#: File endings that are logs; a folder holding ``metadata.yaml`` is a rosbag2 bag (one log).
LOG_SUFFIXES = (".csv", ".mcap", ".bag")
#: A mapping file of this name in a log's folder applies to the logs of that folder.
MAP_NAME = "loadid.toml"
# Files beside logs that are not logs (truth files, trajectories written by loadid).
_NOT_LOGS = re.compile(r"(\.truth\.json|\.traj(\.[^.]+)?\.csv|^results\.csv)$")
# Hashing reads files in blocks of this size, so an hour-long log is never held twice.
_HASH_BLOCK = 1 << 20
# A first stamp above this (s) is a Unix time (after March 1973), not a time since the start.
_EPOCH_FLOOR = 1e8
# Stamps in file names: 2026-01-05T08-00-00, 2026-01-05_08:00:00, 20260105-080000, 2026-01-05.
_NAME_STAMP = re.compile(
    r"(?P<y>\d{4})-?(?P<mo>\d{2})-?(?P<d>\d{2})(?:[T_\- ](?P<h>\d{2})[-:]?(?P<mi>\d{2})"
    r"[-:]?(?P<s>\d{2}))?"
)


@dataclass(frozen=True)
class EstimateSettings:
    """The options of ``loadid estimate`` that a batch applies to every log.

    Attributes
    ----------
    model : {'single', 'stacked', 'net'} or None
        None: single for one sensor, net for several (as ``estimate``).
    offsets : bool
    segment : tuple of float or None
        ``(start, end)`` in seconds; ``-inf``/``inf`` for an open end.
    threshold : float
        The identifiability threshold (``--threshold``).
    sg_window, sg_order : float or None, int or None
        Savitzky–Golay settings; None takes the mapping file's, else the defaults.
    reference : str or None
    gravity : tuple of float or None
    drop_nan : bool
    sequences : tuple of (name, start, end)
        Identify each interval on its own too (``--sequence``).
    poses : bool or None
        ``--poses``/``--no-poses``; None recognises static pose sets by themselves.
    consistent : bool
        Add the physically consistent estimate (``--consistent``).
    prior : str or None
        The ``--prior`` value (``box:LX,LY,LZ`` or a file); implies ``consistent``.
    """

    model: str | None = None
    offsets: bool = True
    segment: tuple[float, float] | None = None
    threshold: float = DEFAULT_THRESHOLD
    sg_window: float | None = None
    sg_order: int | None = None
    reference: str | None = None
    gravity: tuple[float, float, float] | None = None
    drop_nan: bool = False
    sequences: tuple[tuple[str, float, float], ...] = ()
    poses: bool | None = None
    consistent: bool = False
    prior: str | None = None

    def key(self) -> str:
        """A short hash of the settings: a changed option is a new result, not a cached one.

        A prior file counts by its content, so editing it redoes the logs.
        """
        d = asdict(self)
        if self.prior is not None and Path(self.prior).is_file():
            d["prior_sha256"] = content_hash(self.prior)
        text = json.dumps(to_jsonable(d), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


@dataclass(frozen=True)
class LogJob:
    """One log to estimate.

    Attributes
    ----------
    path : str
        The log (file, or rosbag2 folder).
    content_hash : str
        SHA-256 of its bytes (of every file of a folder, in name order).
    robot : str
        The robot (or cell) that recorded it, for the fleet view.
    mapping : str or None
        The mapping file that applies to it.
    settings : EstimateSettings
    """

    path: str
    content_hash: str
    robot: str
    mapping: str | None
    settings: EstimateSettings = field(default_factory=EstimateSettings)

    @property
    def key(self) -> str:
        """What a result is stored under: the content and the settings, not the path."""
        return f"{self.content_hash[:20]}-{self.settings.key()}"


@dataclass(frozen=True)
class LogResult:
    """What one task returns.

    Attributes
    ----------
    job : LogJob
    estimate : dict or None
        The ``loadid estimate --json`` object (JSON types only), None when the log failed.
    observability : dict or None
        ``O``, ``sigma_min``, ``condition_number`` and ``rank`` of the log's regressor.
    error : str or None
        The one-line reason of a failure.
    start_time : float or None
        Start of the recording (Unix seconds) when known, else None.
    start_source : str
        Where ``start_time`` came from: ``stamps``, ``name``, ``mtime``.
    duration : float or None
    elapsed : float
        Seconds the task took, for the slowest-logs table.
    """

    job: LogJob
    estimate: dict[str, Any] | None
    observability: dict[str, Any] | None
    error: str | None
    start_time: float | None
    start_source: str
    duration: float | None
    elapsed: float

    @property
    def ok(self) -> bool:
        return self.error is None

    def to_dict(self) -> dict[str, Any]:
        """JSON types only. The estimate and observability already are; they are not copied
        (``asdict`` would deep-copy them, and the parent of a batch writes every result)."""
        job = {f.name: getattr(self.job, f.name) for f in fields(self.job)}
        job["settings"] = to_jsonable(asdict(self.job.settings))
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["job"] = job
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LogResult:
        job = dict(d["job"])
        s = dict(job.pop("settings"))
        s["segment"] = None if s.get("segment") is None else _span(*s["segment"])
        s["gravity"] = None if s.get("gravity") is None else tuple(s["gravity"])
        s["sequences"] = tuple((n, *_span(a, b)) for n, a, b in s.get("sequences", ()))
        rest = {k: v for k, v in d.items() if k != "job"}
        return cls(job=LogJob(settings=EstimateSettings(**s), **job), **rest)


def _span(a: float | None, b: float | None) -> tuple[float, float]:
    """A stored interval: JSON null is an open end (−inf at the start, +inf at the end)."""
    return (-math.inf if a is None else float(a), math.inf if b is None else float(b))


def _is_bag_folder(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _is_log_file(path: Path) -> bool:
    return (path.is_file() and path.suffix.lower() in LOG_SUFFIXES
            and not _NOT_LOGS.search(path.name) and not path.name.startswith("."))


def _walk(folder: Path) -> list[Path]:
    out: list[Path] = []
    for root, dirs, files in os.walk(folder):
        here = Path(root)
        bags = [d for d in dirs if _is_bag_folder(here / d)]
        out.extend(here / d for d in bags)
        dirs[:] = sorted(d for d in dirs if d not in bags and not d.startswith("."))
        out.extend(p for p in (here / f for f in sorted(files)) if _is_log_file(p))
    return out


def discover_logs(paths: list[str] | tuple[str, ...]) -> list[Path]:
    """The logs named by files, folders and glob patterns, each once, in a stable order.

    A folder is searched recursively for ``*.csv``, ``*.mcap`` and ``*.bag`` files; a folder
    with a ``metadata.yaml`` is a rosbag2 bag and counts as one log. Truth files and hidden
    files are skipped.

    Raises
    ------
    DataFormatError
        When a path or pattern names nothing, or no log is found at all.
    """
    found: list[Path] = []
    for item in paths:
        matches = [Path(p) for p in sorted(glob(item, recursive=True))] if any(
            c in item for c in "*?[") else [Path(item)]
        if not matches or not all(m.exists() for m in matches):
            raise DataFormatError(f"{item}: no such file, folder or matching log")
        for m in matches:
            if _is_bag_folder(m) or m.is_file():
                found.append(m)
            else:
                found.extend(_walk(m))
    seen: set[str] = set()
    unique = []
    for p in found:
        real = os.path.realpath(p)
        if real not in seen:
            seen.add(real)
            unique.append(p)
    if not unique:
        raise DataFormatError(f"{', '.join(paths)}: no log found (expected "
                              f"{', '.join('*' + s for s in LOG_SUFFIXES)} or bag folders)")
    return unique


def content_hash(path: str | Path) -> str:
    """SHA-256 of a file's bytes, or of a folder's files (names and bytes, in name order)."""
    path = Path(path)
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        if path.is_dir():
            h.update(str(f.relative_to(path)).encode() + b"\0")
        with open(f, "rb") as fh:
            while block := fh.read(_HASH_BLOCK):
                h.update(block)
    return h.hexdigest()


def _robot_of(path: Path, pattern: re.Pattern[str] | None) -> str:
    if pattern is not None:
        m = pattern.search(path.as_posix())
        if m is not None:
            return m.group("robot") if "robot" in m.groupdict() else m.group(0)
        return "unknown"
    parent = path.parent.name
    return parent or "unknown"


def make_jobs(
    logs: list[Path],
    settings: EstimateSettings,
    *,
    mapping: str | None = None,
    robot_pattern: str | None = None,
) -> list[LogJob]:
    """A :class:`LogJob` per log: hash, robot name and the mapping file that applies.

    Parameters
    ----------
    logs : list of Path
    settings : EstimateSettings
    mapping : str, optional
        One mapping file for every log. Without it, a ``loadid.toml`` in a log's folder
        applies to the logs of that folder.
    robot_pattern : str, optional
        A regular expression searched in the log's path; its group ``robot`` (or the whole
        match) names the robot. Default: the name of the log's folder.

    Raises
    ------
    DataFormatError
        On a bad ``robot_pattern``.
    """
    try:
        pattern = re.compile(robot_pattern) if robot_pattern else None
    except re.error as err:
        raise DataFormatError(f"--robot-pattern {robot_pattern!r}: not a regular expression "
                              f"({err})") from err
    jobs = []
    for p in logs:
        own = p.parent / MAP_NAME
        m = mapping if mapping is not None else (str(own) if own.is_file() else None)
        jobs.append(LogJob(str(p), content_hash(p), _robot_of(p, pattern), m, settings))
    return jobs


def estimate_log(job: LogJob) -> tuple[dict[str, Any], dict[str, Any], Any]:
    """The batch estimate of one log, exactly as ``loadid estimate --json`` computes it.

    Returns
    -------
    estimate : dict
        The ``--json`` object (``sequences`` added when the settings have some).
    observability : dict
        ``O``, ``sigma_min``, ``condition_number``, ``rank`` and ``n_parameters``.
    recording : Recording
    """
    s = job.settings
    mapping = load_mapping(job.mapping)
    gravity = None if s.gravity is None else np.asarray(s.gravity, dtype=float)
    rec = load(job.path, mapping, reference=s.reference, gravity=gravity, drop_nan=s.drop_nan)
    derivative = mapping.derivative_with(s.sg_window, s.sg_order)
    problem = make_problem(rec, model=s.model, offsets=s.offsets, segment=s.segment,
                           poses=s.poses, derivative=derivative)
    estimator = BatchLeastSquares(threshold=s.threshold)
    main = identify(problem, estimator)
    result = main.to_dict()
    if s.consistent or s.prior is not None:
        prior = None if s.prior is None else parse_prior(s.prior)
        result["consistent"] = consistent_from_estimate(main.estimate, prior,
                                                        problem=problem).to_dict()
    if s.sequences:
        seqs = [Sequence(n, a, b) for n, a, b in s.sequences]
        result["sequences"] = {n: r.to_dict(span=True) for n, r in
                               identify_sequences(problem, estimator, seqs).items()}
    obs = analyze(problem, threshold=s.threshold, estimate=main.estimate)
    summary = {
        "O": obs.O,
        "sigma_min": obs.sigma_min,
        "condition_number": obs.condition_number,
        "rank": obs.rank,
        "n_parameters": obs.n_parameters,
    }
    return to_jsonable(result), to_jsonable(summary), rec


def _start_time(path: Path, t0: float | None) -> tuple[float | None, str]:
    if t0 is not None and math.isfinite(t0) and t0 > _EPOCH_FLOOR:
        return float(t0), "stamps"
    m = _NAME_STAMP.search(path.name)
    if m is not None:
        parts = {k: int(v) if v else 0 for k, v in m.groupdict().items()}
        try:
            dt = datetime(parts["y"], parts["mo"], parts["d"], parts["h"], parts["mi"],
                          parts["s"], tzinfo=UTC)
            return dt.timestamp(), "name"
        except ValueError:
            pass
    return path.stat().st_mtime, "mtime"


def run_job(job: LogJob) -> LogResult:
    """Estimate one log; a bad log gives a result with its one-line error, never an exception.

    A :class:`~loadid_cli.errors.LoadidError` is the user's log or options at fault, as
    ``loadid estimate`` would report it with exit code 2; any other exception is reported as
    an internal error with its type, so that one bad log never ends a batch.
    """
    started = time.perf_counter()
    path = Path(job.path)
    estimate = obs = None
    error = None
    t0 = duration = None
    try:
        estimate, obs, rec = estimate_log(job)
        t0 = float(rec.t[0])
        duration = float(rec.t[-1] - rec.t[0])
    except LoadidError as err:
        error = str(err)
    except Exception as err:  # noqa: BLE001 - one bad log must not end the batch
        error = f"internal error: {type(err).__name__}: {err}"
    start, source = _start_time(path, t0) if path.exists() else (None, "none")
    return LogResult(job, estimate, obs, error, start, source, duration,
                     time.perf_counter() - started)
