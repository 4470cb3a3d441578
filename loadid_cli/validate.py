"""Held-out validation: does an identified payload predict wrenches it was not fitted on?

The payload's wrench is predicted on a log (or on samples) that the estimate did not use, with
the compensation code (:mod:`loadid_cli.compensate`), and compared with the measured one, axis
by axis:

- the residual RMS and the noise level of the measurement (third differences, as the estimator
  weights), and their ratio: near 1 when the model explains everything but the noise;
- the variance explained, ``1 − Σ r² / Σ (y − ȳ)²``;
- the share of the residual variance explained by the motion (R² of a regression of the
  residual on the kinematic signals): a wrong parameter leaves a residual that follows the
  motion, noise does not.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .compensate import PayloadParameters, compensate_recording
from .errors import EstimationError, LoadidError, OptionError
from .estimators.batch import channel_noise
from .frames import DerivativeSettings, reference_kinematics
from .models import MODEL_KINDS, default_model_kind
from .types import PARAMETER_NAMES, Recording

__all__ = [
    "RATIO_LIMIT",
    "MOTION_R2_LIMIT",
    "Validation",
    "validate_recording",
    "holdout_split",
    "split_problem",
    "holdout_validation",
    "HoldoutResult",
]

#: A residual/noise ratio above this is flagged as a misfit ("well above 1").
RATIO_LIMIT = 1.5
#: A residual with more than this share of its variance explained by the motion is flagged.
MOTION_R2_LIMIT = 0.1
_AXES = ("fx", "fy", "fz", "tx", "ty", "tz")


@dataclass(frozen=True)
class Validation:
    """Per-axis comparison of the measured and the predicted wrench.

    Attributes
    ----------
    source : str
        The log.
    params_source : str
        The parameters.
    model : str
        ``single`` (the reference sensor), ``stacked`` (every sensor in its frame, the payload
        distributed by G₁⁺) or ``net`` (the net wrench at the reference origin).
    outputs : tuple of str
        Axis names (``net.fx`` …).
    residual_rms, noise_std, ratio, variance_explained, motion_r2 : ndarray, shape (r,)
        ``motion_r2`` is NaN when the samples are too few for it (``motion_r2_limit`` ≥ 1).
    n_samples : int
    t_span : tuple of float
    flags : tuple of str
        The misfits found (empty: none).
    t, measured, predicted : ndarray
        The samples compared, for figures: (T,), (T, r), (T, r).
    warnings : tuple of str
    """

    source: str
    params_source: str
    model: str
    outputs: tuple[str, ...]
    residual_rms: np.ndarray
    noise_std: np.ndarray
    ratio: np.ndarray
    variance_explained: np.ndarray
    motion_r2: np.ndarray
    n_samples: int
    t_span: tuple[float, float]
    flags: tuple[str, ...]
    t: np.ndarray = field(repr=False)
    measured: np.ndarray = field(repr=False)
    predicted: np.ndarray = field(repr=False)
    warnings: tuple[str, ...] = ()
    ratio_limit: float = RATIO_LIMIT
    motion_r2_limit: float = MOTION_R2_LIMIT

    @property
    def max_ratio(self) -> float:
        return float(np.nanmax(self.ratio))

    def exceeding(self, limit: float) -> list[str]:
        """The axes whose ratio exceeds ``limit``."""
        return [n for n, r in zip(self.outputs, self.ratio, strict=True) if r > limit]

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``loadid validate --json``."""
        def per_axis(v: np.ndarray) -> dict[str, float]:
            return dict(zip(self.outputs, (float(x) for x in v), strict=True))

        return {
            "source": self.source,
            "params": self.params_source,
            "model": self.model,
            "n_samples": self.n_samples,
            "t_span": list(self.t_span),
            "residual_rms": per_axis(self.residual_rms),
            "noise_std": per_axis(self.noise_std),
            "ratio": per_axis(self.ratio),
            "variance_explained": per_axis(self.variance_explained),
            "motion_r2": per_axis(self.motion_r2),
            "max_ratio": self.max_ratio,
            "ratio_limit": self.ratio_limit,
            "motion_r2_limit": self.motion_r2_limit,
            "flags": list(self.flags),
            "ok": not self.flags,
            "warnings": list(self.warnings),
        }


def _motion_features(recording: Recording, derivative: DerivativeSettings | None) -> np.ndarray:
    """Kinematic signals that the payload's wrench is linear in, plus a constant, (T, 19)."""
    k = reference_kinematics(recording, derivative)
    w = k.angular_velocity
    quad = np.column_stack([w[:, 0] ** 2, w[:, 1] ** 2, w[:, 2] ** 2, w[:, 0] * w[:, 1],
                            w[:, 0] * w[:, 2], w[:, 1] * w[:, 2]])
    return np.column_stack([np.ones(w.shape[0]), k.acceleration, w, k.angular_acceleration,
                            quad, k.gravity])


def _motion_r2(features: np.ndarray, resid: np.ndarray) -> np.ndarray:
    """R² of the least-squares fit of every residual column on ``features``."""
    f = features - features.mean(axis=0)
    scale = np.linalg.norm(f, axis=0)
    keep = scale > 1e-9 * max(float(scale.max()), 1e-300)
    f = f[:, keep] / scale[keep]
    r = resid - resid.mean(axis=0)
    sst = np.einsum("ij,ij->j", r, r)
    if f.shape[1] == 0:
        return np.zeros(r.shape[1])
    coef, *_ = np.linalg.lstsq(f, r, rcond=1e-10)
    fit = f @ coef
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.einsum("ij,ij->j", fit, fit) / sst
    return np.where(sst > 0, out, 0.0)


def _pick_model(recording: Recording, params: PayloadParameters, model: str | None) -> str:
    kind = model or params.model or default_model_kind(len(recording.sensors))
    if kind not in MODEL_KINDS:
        raise EstimationError(f"{params.source}: model {kind!r} is not one of {MODEL_KINDS}")
    return kind


def validate_recording(
    recording: Recording,
    params: PayloadParameters,
    *,
    model: str | None = None,
    index: np.ndarray | slice | None = None,
    derivative: DerivativeSettings | None = None,
    ratio_limit: float = RATIO_LIMIT,
    fill_unobservable: bool = True,
) -> Validation:
    """Predict the wrench on ``recording`` (or its samples ``index``) and compare it.

    Parameters
    ----------
    recording : Recording
    params : PayloadParameters
    model : {'single', 'stacked', 'net'}, optional
        Which wrenches to compare; default the parameters' model, else ``net`` for several
        sensors and ``single`` for one.
    index : ndarray or slice, optional
        The samples to compare (default all); the kinematics are computed on the whole log.
    derivative : DerivativeSettings, optional
        For missing accelerations, as in ``estimate``.
    ratio_limit : float
        Ratios above it are flagged.
    fill_unobservable : bool
        Predict with unobservable parameters set from the identifiable combinations (with a
        warning; :meth:`~loadid_cli.compensate.PayloadParameters.filled`): the check then
        says whether the estimate predicts motion it was not fitted on. False: fail instead.

    Returns
    -------
    Validation

    Raises
    ------
    EstimationError
        Unobservable parameters (without ``fill_unobservable``), fewer than 8 samples, or
        ``stacked`` without every sensor's offsets.
    """
    kind = _pick_model(recording, params, model)
    if not fill_unobservable:
        bad = [n for n, v in zip(PARAMETER_NAMES, params.theta, strict=True)
               if not np.isfinite(v)]
        if bad:
            raise EstimationError(
                f"{params.source}: parameter(s) {', '.join(bad)} are unobservable (null); the "
                "prediction needs them (--fill-unobservable sets them from the identifiable "
                "combinations)")
    p = replace(params, model="single") if kind == "single" else params
    comp = compensate_recording(recording, p, derivative=derivative,
                                fill_unobservable=fill_unobservable)
    idx = np.arange(comp.t.size) if index is None else np.arange(comp.t.size)[index]
    if idx.size < 8:
        raise EstimationError(f"{recording.source}: {idx.size} sample(s) to validate on; "
                              "expected at least 8")
    if kind == "stacked":
        if comp.predicted_sensor is None:
            raise EstimationError(
                f"{params.source}: --model stacked needs every sensor's offsets; the "
                "parameters have only the lumped offset (validate the net wrench instead)")
        meas = np.hstack([comp.predicted_sensor[n] - comp.per_sensor[n] for n in comp.sensors])
        pred = np.hstack([comp.predicted_sensor[n] for n in comp.sensors])
        outputs = tuple(f"{n}.{a}" for n in comp.sensors for a in _AXES)
    else:
        meas, pred = comp.measured, comp.predicted
        prefix = comp.reference if kind == "single" else "net"
        outputs = tuple(f"{prefix}.{a}" for a in _AXES)
    meas, pred = meas[idx], pred[idx]
    resid = meas - pred
    rms = np.sqrt(np.mean(resid ** 2, axis=0))
    noise = channel_noise(meas)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(noise > 0, rms / noise, np.inf)
        centred = meas - meas.mean(axis=0)
        sst = np.einsum("ij,ij->j", centred, centred)
        ve = np.where(sst > 0, 1.0 - np.einsum("ij,ij->j", resid, resid) / sst, np.nan)
    feats = _motion_features(_with_params_reference(recording, p), derivative)[idx]
    r2 = _motion_r2(feats, resid)
    # under pure noise R² ≈ k/n (k features): the limit stays well above that
    r2_limit = max(MOTION_R2_LIMIT, 5.0 * feats.shape[1] / idx.size)
    warnings = list(comp.warnings)
    if r2_limit >= 1.0:
        # too few samples: even pure noise would be "explained" by the kinematics
        r2 = np.full(r2.shape, np.nan)
        warnings.append(f"{recording.source}: {idx.size} samples are too few to tell a "
                        "residual that follows the motion from noise (motion R² needs at "
                        f"least {5 * feats.shape[1] + 1}); only the ratios are checked")
    flags = []
    for name, r, m in zip(outputs, ratio, r2, strict=True):
        if r > ratio_limit:
            flags.append(f"{name}: residual RMS is {r:.2f}× the noise level (limit "
                         f"{ratio_limit:g})")
        if m > r2_limit and r > 1.05:
            flags.append(f"{name}: the residual follows the motion ({100 * m:.0f} % of its "
                         "variance is explained by the kinematics): a systematic misfit")
    t = comp.t[idx]
    return Validation(
        source=recording.source, params_source=params.source, model=kind, outputs=outputs,
        residual_rms=rms, noise_std=noise, ratio=ratio, variance_explained=ve, motion_r2=r2,
        n_samples=int(idx.size), t_span=(float(t[0]), float(t[-1])), flags=tuple(flags),
        t=t, measured=meas, predicted=pred, warnings=tuple(warnings), ratio_limit=ratio_limit,
        motion_r2_limit=r2_limit)


def _with_params_reference(recording: Recording, params: PayloadParameters) -> Recording:
    """The recording with the parameters' reference sensor as its reference."""
    ref = params.reference or recording.reference
    return recording.with_reference(ref) if ref in recording.sensor_names else recording


# ------------------------------------------------------------------------------------------
# Hold-out split for `estimate --holdout`
# ------------------------------------------------------------------------------------------


def holdout_split(
    t: np.ndarray, fraction: float, *, blocks: int = 5, gap: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Split samples into a fit set and contiguous held-out blocks.

    Parameters
    ----------
    t : ndarray, shape (T,)
        Sample times (increasing).
    fraction : float
        Share of the time span held out, 0 < fraction < 1.
    blocks : int
        The span is cut into this many equal parts; the last ``fraction`` of each is held out,
        so that the held-out samples cover the whole log's motion in contiguous stretches.
    gap : float
        Seconds of fit samples dropped on both sides of every held-out block, so that filter
        windows (derived accelerations) do not reach across.

    Returns
    -------
    fit, held : ndarray of int
        Positions into ``t``.
    """
    if not 0.0 < fraction < 1.0:
        raise OptionError(f"holdout fraction must be in (0, 1), not {fraction}")
    t = np.asarray(t, dtype=float)
    t0, t1 = float(t[0]), float(t[-1])
    span = (t1 - t0) / blocks
    held = np.zeros(t.size, dtype=bool)
    near = np.zeros(t.size, dtype=bool)
    for b in range(blocks):
        end = t0 + (b + 1) * span
        start = end - fraction * span
        last = b == blocks - 1
        held |= (t >= start) & ((t <= end) if last else (t < end))
        near |= (t >= start - gap) & (t < end + gap)
    fit = np.flatnonzero(~near)
    return fit, np.flatnonzero(held)


@dataclass(frozen=True)
class HoldoutResult:
    """An estimate fitted without the held-out blocks and its check on them.

    Attributes
    ----------
    estimate : Estimate
        Fitted on the remaining samples.
    validation : Validation or None
        None when the prediction is impossible (``reason`` says why).
    fraction : float
    blocks : int
    reason : str or None
    """

    estimate: Any
    validation: Validation | None
    fraction: float
    blocks: int
    reason: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """``holdout`` key of ``loadid estimate --holdout F --json``."""
        out: dict[str, Any] = {"fraction": self.fraction, "blocks": self.blocks}
        if self.validation is None:
            out.update(available=False, reason=self.reason)
        else:
            v = self.validation.to_dict()
            out.update(available=True, **{k: v[k] for k in (
                "n_samples", "t_span", "residual_rms", "noise_std", "ratio",
                "variance_explained", "motion_r2", "max_ratio", "flags", "ok")})
        return out


def split_problem(problem: Any, fraction: float, *, blocks: int = 5,
                  derivative: DerivativeSettings | None = None) -> tuple[Any, np.ndarray]:
    """The problem without contiguous held-out blocks, and the held-out sample indices.

    Parameters
    ----------
    problem : loadid_cli.estimators.base.Problem
    fraction : float
        Share of the time span held out (see :func:`holdout_split`).
    blocks : int
    derivative : DerivativeSettings, optional
        The settings the problem was built with: one window of fit samples is dropped on each
        side of every held-out block, so that derived accelerations do not carry fit samples
        into the check.

    Returns
    -------
    fit_problem : Problem
        The same problem on the fit samples.
    held : ndarray of int
        Sample indices into the recording.

    Raises
    ------
    EstimationError
        When either set would be empty.
    """
    settings = derivative or DerivativeSettings()
    t = problem.recording.t[problem.index]
    fit_pos, held_pos = holdout_split(t, fraction, blocks=blocks, gap=settings.window)
    if fit_pos.size == 0 or held_pos.size == 0:
        span = float(t[-1] - t[0]) if t.size else 0.0
        raise EstimationError(
            f"{problem.recording.source}: --holdout {fraction:g} leaves no sample to "
            f"{'fit on' if fit_pos.size == 0 else 'check'} ({t.size} samples over {span:g} s, "
            f"{blocks} held-out blocks, {settings.window:g} s (--sg-window) dropped on each "
            "side of every block); use a longer log or a smaller --sg-window")
    return replace(problem, index=problem.index[fit_pos]), problem.index[held_pos]


def holdout_validation(problem: Any, estimate: Any, held: np.ndarray, *, fraction: float,
                       blocks: int = 5, derivative: DerivativeSettings | None = None
                       ) -> HoldoutResult:
    """Check ``estimate`` (fitted on ``problem``) on the held-out samples ``held``.

    Returns
    -------
    HoldoutResult
        ``validation`` is None, with the reason, when the estimate cannot predict (an
        unobservable parameter).
    """
    from ._json import to_jsonable

    try:
        params = PayloadParameters.from_dict(to_jsonable(estimate.to_dict()),
                                             source=f"{problem.recording.source} (fit set)")
        val = validate_recording(problem.recording, params, model=problem.model.kind,
                                 index=held, derivative=derivative)
    except LoadidError as err:
        return HoldoutResult(estimate, None, fraction, blocks, reason=str(err))
    return HoldoutResult(estimate, val, fraction, blocks)
