"""Static and dynamic sequences of a log, and the convergence time of a replayed estimate."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..errors import EstimationError, OptionError
from ..models import inertia_about_origin, inertia_vector
from .base import Estimate, Estimator, Problem
from .recursive import RecursiveEstimator, Trajectory

__all__ = [
    "Sequence",
    "parse_sequence",
    "restrict_to_sequence",
    "Tolerances",
    "reference_from_truth",
    "reference_from_estimate",
    "convergence_times",
    "Identification",
    "identify",
    "identify_sequences",
]


@dataclass(frozen=True)
class Sequence:
    """A named time interval ``start <= t < end`` (s) of a log, e.g. ``static=0:50``."""

    name: str
    start: float
    end: float

    def to_dict(self) -> dict:
        return {"start": self.start, "end": self.end}


def parse_sequence(text: str) -> Sequence:
    """``NAME=A:B`` (seconds; either end may be empty) into a :class:`Sequence`.

    Raises
    ------
    OptionError
        With a message saying what was expected (also a ``ValueError``).
    """
    name, eq, span = str(text).partition("=")
    name = name.strip()
    if not eq or not name:
        raise OptionError(f"{text!r} is not NAME=START:END (e.g. static=0:50)")
    a, colon, b = span.partition(":")
    if not colon:
        raise OptionError(f"{text!r} is not NAME=START:END (e.g. dynamic=50:)")
    try:
        start = float(a) if a.strip() else -math.inf
        end = float(b) if b.strip() else math.inf
    except ValueError:
        raise OptionError(f"{text!r}: START and END must be numbers of seconds") from None
    if not start < end:
        raise OptionError(f"{text!r}: START must be before END")
    return Sequence(name, start, end)


def restrict_to_sequence(problem: Problem, seq: Sequence) -> Problem:
    """The problem on the samples of ``seq`` (within the problem's own segment).

    Raises
    ------
    EstimationError
        When the sequence holds no sample.
    """
    sub = problem.restrict(seq.start, seq.end)
    if sub.n_samples == 0:
        t = problem.t
        raise EstimationError(
            f"{problem.recording.source}: sequence {seq.name}={seq.start:g}:{seq.end:g} s holds "
            f"no sample; the samples used span {t[0]:g} to {t[-1]:g} s"
        )
    return sub


@dataclass(frozen=True, kw_only=True)
class Tolerances:
    """Convergence tolerances.

    Attributes
    ----------
    mass : float
        Relative (default 0.01: 1 %).
    com : float
        Absolute, metres (default 0.005).
    inertia : float
        Relative to the largest diagonal element of the reference inertia (default 0.05).
    offset : float
        Absolute, N or N·m (default 0.05).
    """

    mass: float = 0.01
    com: float = 0.005
    inertia: float = 0.05
    offset: float = 0.05

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (np.isfinite(v) and v > 0):
                raise OptionError(f"tolerance {f.name} must be a positive number")

    @classmethod
    def parse(cls, text: str | None) -> Tolerances:
        """``mass=0.01,com=0.005,inertia=0.05,offset=0.05`` (any subset)."""
        if not text:
            return cls()
        known = {f.name for f in fields(cls)}
        values: dict[str, float] = {}
        for part in str(text).split(","):
            key, eq, val = part.partition("=")
            key = key.strip()
            if not eq or key not in known:
                raise OptionError(
                    f"tolerance {part!r}: expected KEY=VALUE with KEY one of {sorted(known)}"
                )
            try:
                values[key] = float(val)
            except ValueError:
                raise OptionError(f"tolerance {part!r}: the value must be a number") from None
        return cls(**values)


def _quantity_names(parameter_names: tuple[str, ...]) -> list[str]:
    return ["m", "c_x", "c_y", "c_z", *parameter_names[4:]]


def _quantities(names: tuple[str, ...], theta: np.ndarray) -> np.ndarray:
    """Rows of ``(m, c, I…, offsets…)`` from rows of θ (c = mc/m)."""
    theta = np.atleast_2d(theta)
    out = theta.copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        out[:, 1:4] = theta[:, 1:4] / theta[:, :1]
    return out


def reference_from_estimate(est: Estimate) -> dict[str, float]:
    """Final values of the convergence quantities (NaN for unobservable ones)."""
    q = _quantities(est.parameter_names, est.theta)[0]
    return dict(zip(_quantity_names(est.parameter_names), q.tolist(), strict=True))


def reference_from_truth(truth: dict[str, Any], parameter_names: tuple[str, ...],
                         source: str = "truth") -> dict[str, float]:
    """Reference values from a truth file with the keys of ``loadid estimate --json``.

    ``theta`` (name → value) is used when present; otherwise ``mass``, ``com`` and
    ``inertia_origin`` (or ``inertia_com``, moved to the origin) and ``offsets``
    (owner → six values). Missing quantities are NaN (no convergence reported).

    Raises
    ------
    EstimationError
        When the file holds none of these keys.
    """
    names = list(parameter_names)
    ref = {n: float("nan") for n in _quantity_names(parameter_names)}
    theta = truth.get("theta")
    if isinstance(theta, dict):
        th = np.array([float(theta[n]) if theta.get(n) is not None else np.nan for n in names])
        ref.update(zip(_quantity_names(parameter_names), _quantities(parameter_names, th)[0],
                       strict=True))
        return ref
    if "mass" not in truth and "offsets" not in truth:
        raise EstimationError(
            f"{source}: expected the keys of `loadid estimate --json` (theta, or mass, com, "
            "inertia_origin/inertia_com, offsets)"
        )
    try:
        if truth.get("mass") is not None:
            m = float(truth["mass"])
            ref["m"] = m
            if truth.get("com") is not None:
                c = np.asarray(truth["com"], dtype=float).reshape(3)
                ref.update(c_x=c[0], c_y=c[1], c_z=c[2])
                io = truth.get("inertia_origin")
                if io is None and truth.get("inertia_com") is not None:
                    ic = np.asarray(truth["inertia_com"], dtype=float).reshape(3, 3)
                    io = inertia_about_origin(m, c, ic)
                if io is not None:
                    io = np.asarray(io, dtype=float).reshape(3, 3)
                    six = inertia_vector(io)
                    for k, name in enumerate(("I_xx", "I_xy", "I_xz", "I_yy", "I_yz",
                                              "I_zz")):
                        ref[name] = float(six[k])
        for owner, vals in (truth.get("offsets") or {}).items():
            vals = np.asarray(vals, dtype=float).reshape(6)
            for axis, v in zip(("f_x", "f_y", "f_z", "t_x", "t_y", "t_z"), vals, strict=True):
                key = f"{owner}/{axis}"
                if key in ref:
                    ref[key] = float(v)
    except (TypeError, ValueError) as err:
        raise EstimationError(f"{source}: a value has the wrong shape or type ({err})") from err
    return ref


def convergence_times(
    trajectory: Trajectory,
    reference: dict[str, float],
    tolerances: Tolerances | None = None,
    t_start: float | None = None,
    unobservable: tuple[str, ...] | list[str] = (),
) -> dict[str, dict[str, Any]]:
    """Per quantity, the first time after which the estimate stays within tolerance.

    Parameters
    ----------
    trajectory : Trajectory
    reference : dict
        Value per quantity (``m``, ``c_x`` …, ``I_xx`` …, offsets): the final estimate, or the
        truth.
    tolerances : Tolerances
    t_start : float, optional
        Times are reported from here (default: the first trajectory row; the start of the
        replayed samples is best passed explicitly).
    unobservable : sequence of str
        Parameters that the data cannot determine: the quantities that depend on them
        (``c`` depends on ``m`` and ``mc``) get no convergence time.

    Returns
    -------
    dict
        ``name → {"time": seconds or None, "tolerance": float, "relative": bool,
        "reference": value, "unobservable": bool}``. ``time`` is None when the estimate
        never settles, the reference is unknown, or the quantity is unobservable.
    """
    tol = tolerances or Tolerances()
    names = trajectory.names
    qnames = _quantity_names(names)
    series = _quantities(names, trajectory.theta)
    t0 = float(trajectory.t[0]) if t_start is None else float(t_start)
    inertia_names = [n for n in qnames if n.startswith("I_")]
    diag = [abs(reference.get(n, np.nan)) for n in ("I_xx", "I_yy", "I_zz")]
    inertia_scale = float(np.nanmax(diag)) if np.any(np.isfinite(diag)) else np.nan
    out: dict[str, dict[str, Any]] = {}
    for j, name in enumerate(qnames):
        ref = float(reference.get(name, np.nan))
        if name == "m":
            bound, rel = tol.mass * abs(ref), True
            tvalue = tol.mass
        elif name.startswith("c_"):
            bound, rel, tvalue = tol.com, False, tol.com
        elif name in inertia_names:
            bound, rel, tvalue = tol.inertia * inertia_scale, True, tol.inertia
        else:
            bound, rel, tvalue = tol.offset, False, tol.offset
        time = None
        if name.startswith("c_"):
            needs = {"m", f"mc_{name[2:]}"}
        else:
            needs = {name}
        hidden = bool(needs & set(unobservable))
        if np.isfinite(ref) and np.isfinite(bound) and not hidden:
            err = np.abs(series[:, j] - ref)
            outside = ~(err <= bound)
            idx = np.flatnonzero(outside)
            if idx.size == 0:
                time = float(trajectory.t[0] - t0)
            elif idx[-1] < series.shape[0] - 1:
                time = float(trajectory.t[idx[-1] + 1] - t0)
        out[name] = {"time": time, "tolerance": tvalue, "relative": rel,
                     "reference": ref if np.isfinite(ref) else None, "unobservable": hidden}
    return out


@dataclass(frozen=True)
class Identification:
    """One estimate of a log or of one of its sequences, with its replay when recursive.

    Attributes
    ----------
    name : str
        ``"all"`` for the whole (segment of the) log, else the sequence's name.
    span : tuple of float
        The requested interval (s).
    estimate : Estimate
    trajectory : Trajectory or None
        For recursive estimators.
    resets : tuple
        Covariance resets (``ResetEvent``).
    convergence : dict or None
        :func:`convergence_times` of the trajectory.
    reference : str
        ``"final"`` or ``"truth"``: what the convergence is measured against.
    tolerances : Tolerances
    """

    name: str
    span: tuple[float, float]
    estimate: Estimate
    trajectory: Trajectory | None
    resets: tuple
    convergence: dict[str, dict[str, Any]] | None
    reference: str
    tolerances: Tolerances

    def to_dict(self, span: bool = False) -> dict[str, Any]:
        """The estimate's JSON object, plus ``convergence`` for recursive estimators.

        ``span=True`` adds the requested interval (for the entries of ``sequences``).
        """
        d = self.estimate.to_dict()
        if span:
            d["span"] = list(self.span)
        if self.convergence is not None:
            d["convergence"] = {k: v["time"] for k, v in self.convergence.items()}
            d["convergence_reference"] = self.reference
            d["convergence_tolerances"] = {f.name: getattr(self.tolerances, f.name)
                                           for f in fields(self.tolerances)}
        return d


def identify(
    problem: Problem,
    estimator: Estimator | RecursiveEstimator,
    *,
    name: str = "all",
    truth: dict[str, Any] | None = None,
    truth_source: str = "truth",
    tolerances: Tolerances | None = None,
) -> Identification:
    """Run ``estimator`` on ``problem`` (its replay when it has one) and measure convergence.

    Parameters
    ----------
    problem : Problem
    estimator : Estimator or RecursiveEstimator
        A recursive estimator (:class:`~.recursive.RecursiveEstimator`) also gives the
        trajectory, the resets and the convergence times.
    name : str
    truth : dict, optional
        True values (keys of the ``--json`` output); convergence is then measured against
        them instead of the final estimate.
    truth_source : str
        Name of the truth file, for messages.
    tolerances : Tolerances, optional
    """
    tol = tolerances or Tolerances()
    traj, resets, conv = None, (), None
    if isinstance(estimator, RecursiveEstimator):
        rp = estimator.replay(problem)
        est, traj, resets = rp.estimate, rp.trajectory, rp.resets
        ref = (reference_from_truth(truth, est.parameter_names, truth_source)
               if truth is not None else reference_from_estimate(est))
        conv = convergence_times(traj, ref, tol, t_start=float(problem.t[0]),
                                 unobservable=est.unobservable)
    else:
        est = estimator.fit(problem)
    return Identification(name, tuple(float(x) for x in problem.segment), est, traj, resets,
                          conv, "truth" if truth is not None else "final", tol)


def identify_sequences(
    problem: Problem,
    estimator: Estimator | RecursiveEstimator,
    sequences: list[Sequence] | tuple[Sequence, ...],
    **kwargs: Any,
) -> dict[str, Identification]:
    """:func:`identify` on every sequence (each on its own), keyed by name.

    Raises
    ------
    EstimationError
        When two sequences share a name, or a sequence holds no sample.
    """
    out: dict[str, Identification] = {}
    for seq in sequences:
        if seq.name in out:
            raise EstimationError(f"sequence name {seq.name!r} is given twice")
        sub = restrict_to_sequence(problem, seq)
        res = identify(sub, estimator, name=seq.name, **kwargs)
        out[seq.name] = Identification(seq.name, (seq.start, seq.end), res.estimate,
                                       res.trajectory, res.resets, res.convergence,
                                       res.reference, res.tolerances)
    return out
