"""``loadid estimate``: what is this payload, and how sure are we?"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import click

from .._parallel import background
from ..identifiability import DEFAULT_THRESHOLD
from ..io import detect_format, load, load_mapping
from ._common import (
    POSITIVE,
    FiniteFloat,
    SequenceType,
    check_outputs,
    derivative_options,
    derivative_settings,
    dumps,
    echo_warnings,
    emit,
    json_option,
    load_options,
    model_option,
    offsets_option,
    output_option,
    read_truth,
    run_guarded,
    segment_option,
    warm_for_read,
    write_bytes_atomic,
)
from ._consistent import consistent_options, consistent_result, consistent_text, prior_input
from ._format import format_estimate, format_value

__all__ = ["estimate"]

METHODS = ("batch", "rls", "gradient")
#: RLS evaluates θ and P at the end of blocks of about this length (s): the default --every,
#: short enough for the reset tests to react within 10 ms, long enough that a block is one
#: Gram matrix of many samples.
_BLOCK_S = 0.01


def _block_for(every: float) -> float:
    """The block length: ``every`` divided into whole blocks of about :data:`_BLOCK_S`."""
    return every / max(1, round(every / _BLOCK_S))


class _ResetType(click.ParamType):
    name = "trace:V|eig:V|detect"

    def convert(self, value: Any, param: Any, ctx: Any):
        from ..estimators.recursive import ResetPolicy  # the recursion's modules: only for rls

        if isinstance(value, ResetPolicy):
            return value
        try:
            return ResetPolicy.parse(value)
        except ValueError as err:
            self.fail(str(err), param, ctx)


class _ToleranceType(click.ParamType):
    name = "KEY=V,..."

    def convert(self, value: Any, param: Any, ctx: Any):
        from ..estimators.sequences import Tolerances

        if isinstance(value, Tolerances):
            return value
        try:
            return Tolerances.parse(value)
        except ValueError as err:
            self.fail(str(err), param, ctx)


#: bound on the magnitude of an initial parameter: far beyond any payload (kg, kg·m, kg·m², N,
#: N·m), and far below the 1e154 whose square overflows in the replay's information sums
THETA0_LIMIT = 1e9


class _Theta0Type(click.ParamType):
    """``m=3,mc_x=-1.5`` → dict of finite floats of magnitude at most :data:`THETA0_LIMIT`."""

    name = "NAME=V,..."

    def convert(self, value: Any, param: Any, ctx: Any):
        if isinstance(value, dict):
            return value
        out: dict[str, float] = {}
        for part in str(value).split(","):
            key, eq, val = part.partition("=")
            try:
                if not eq or not key.strip():
                    raise ValueError
                out[key.strip()] = float(val)
            except ValueError:
                self.fail(f"{part!r} is not NAME=VALUE (e.g. m=3,mc_x=-1.5)", param, ctx)
            v = out[key.strip()]
            if not (math.isfinite(v) and abs(v) <= THETA0_LIMIT):
                self.fail(f"{part!r}: the value must be a finite number of magnitude at most "
                          f"{THETA0_LIMIT:g}", param, ctx)
        return out


def _sequence_path(path: str, name: str) -> Path:
    p = Path(path)
    return p.with_name(f"{p.stem}.{name}{p.suffix or '.csv'}")


def _format_convergence(d: dict[str, Any]) -> list[str]:
    conv = d.get("convergence")
    if conv is None:
        return []
    tol = d["convergence_tolerances"]
    ref = "the truth" if d["convergence_reference"] == "truth" else "the final estimate"
    lines = [f"  convergence (stays within tolerance of {ref}; mass ±{tol['mass']:g} relative, "
             f"com ±{tol['com']:g} m, inertia ±{tol['inertia']:g} of the largest moment, "
             f"offsets ±{tol['offset']:g}):"]
    for name, t in conv.items():
        lines.append(f"    {name:<20}{'never' if t is None else f'{t:.3f} s':>14}")
    return lines


def _format_resets(d: dict[str, Any]) -> list[str]:
    det = d.get("details", {})
    if "resets" not in det:
        return []
    resets = det["resets"]
    if not resets:
        return [f"  covariance resets ({det.get('reset', 'none')}): none"]
    shown = ", ".join(f"{r['t']:.3f} s" for r in resets[:20])
    more = f" (and {len(resets) - 20} more)" if len(resets) > 20 else ""
    return [f"  covariance resets ({det.get('reset')}): {len(resets)} at {shown}{more}"]


def _side_by_side(seqs: dict[str, dict[str, Any]]) -> str:
    """Sequences as columns (figures 2.8–2.12 of the report, as a table)."""
    names = list(seqs)
    first = seqs[names[0]]
    rows: list[tuple[str, list[str]]] = []

    def cell(v, s):
        return format_value(v, s)

    rows.append(("mass (kg)", [cell(seqs[n]["mass"], seqs[n]["std"]["mass"]) for n in names]))
    for k, axis in enumerate("xyz"):
        rows.append((f"com {axis} (m)", [cell(seqs[n]["com"][k], seqs[n]["std"]["com"][k])
                                         for n in names]))
    for i, lab in enumerate(("xx", "yy", "zz")):
        rows.append((f"inertia_com {lab}", [
            cell(seqs[n]["inertia_com"][i][i], seqs[n]["std"]["inertia_com"][i][i])
            for n in names]))
    for owner in first["offsets"]:
        for k, axis in enumerate(("f_x", "f_y", "f_z", "t_x", "t_y", "t_z")):
            rows.append((f"{owner}/{axis}", [
                cell(seqs[n]["offsets"][owner][k], seqs[n]["std"]["offsets"][owner][k])
                for n in names]))
    if "convergence" in first:
        for q in ("m", "c_x", "c_y", "c_z"):
            rows.append((f"converged {q} (s)", [
                "never" if seqs[n]["convergence"].get(q) is None
                else f"{seqs[n]['convergence'][q]:.3f}" for n in names]))
    width = max(24, *(len(x) + 2 for n in names for x in [n]))
    widths = [max(width, *(len(r[1][j]) + 2 for r in rows)) for j in range(len(names))]
    head = f"  {'':<22}" + "".join(f"{n:>{w}}" for n, w in zip(names, widths, strict=True))
    spans = f"  {'span (s)':<22}" + "".join(
        f"{_span(seqs[n]['span']):>{w}}" for n, w in zip(names, widths, strict=True))
    lines = ["sequences:", head, spans]
    for label, cells in rows:
        lines.append(f"  {label:<22}" + "".join(f"{c:>{w}}" for c, w in
                                                 zip(cells, widths, strict=True)))
    for n in names:
        if seqs[n]["unobservable"]:
            lines.append(f"  {n}: unobservable: " + ", ".join(seqs[n]["unobservable"]))
    return "\n".join(lines)


#: MCAP logs larger than this are fitted window by window when nothing needs the whole log.
STREAM_BYTES = 256 * 2**20
#: Streamed logs of up to this many samples keep their reduced samples (200 bytes each for two
#: arms) between the passes of the fit; longer ones are read again for each pass.
KEEP_SAMPLES = 1 << 21


def _check_method_options(method: str, lam, memory, reset, trajectory, truth) -> None:
    """Refuse options that the chosen method does not use."""
    recursive_only = {"--lambda": lam is not None, "--memory": memory is not None,
                      "--reset": reset is not None}
    if method != "rls":
        used = [k for k, v in recursive_only.items() if v]
        if used:
            raise click.UsageError(f"{', '.join(used)} need(s) --method rls")
    if method == "batch" and (trajectory or truth):
        raise click.UsageError("--trajectory and --truth need --method rls or gradient")
    if lam is not None and memory is not None:
        raise click.UsageError("give --lambda or --memory, not both")


def _use_stream(log: str, stream: bool | None, whole_log: dict[str, bool]) -> bool:
    """``--stream``: given, or by default for large MCAP files when nothing needs the log."""
    if stream is None:
        return (not any(whole_log.values()) and detect_format(log) == "mcap"
                and Path(log).stat().st_size > STREAM_BYTES)
    if stream:
        _check_streamable(log, whole_log)
    return stream


def _check_streamable(log: str, whole_log: dict[str, bool]) -> None:
    if detect_format(log) != "mcap":
        raise click.UsageError(f"--stream reads MCAP files; {log} is a "
                               f"{detect_format(log)} log")
    used = [k for k, v in whole_log.items() if v]
    if used:
        raise click.UsageError(f"--stream gives a plain batch fit; {', '.join(used)} need(s) "
                               "the whole log (--no-stream)")


def _import_fit_modules() -> None:
    """Import the estimators (for :func:`~loadid_cli._parallel.background`)."""
    from ..estimators import base, batch, sequences  # noqa: F401


def _streamed_estimate(log, mapping, reference, gravity, drop_nan, model, offsets,  # noqa: PLR0913 - the options of one fit
                       segment, settings, threshold) -> dict[str, Any]:
    """The batch fit of an MCAP log read window by window (``--stream``)."""
    from ..estimators.batch import BatchLeastSquares, stream_log
    from ..estimators.sequences import Identification, Tolerances
    from ..io.mcap_stream import stream_mcap

    windows = stream_mcap(log, mapping, reference=reference, gravity=gravity,
                          drop_nan=drop_nan)
    estimator = BatchLeastSquares(threshold=threshold)
    # a long log is read again for each pass over its samples rather than kept reduced
    reduced = stream_log(windows, segment=segment, chunk_size=estimator.chunk_size,
                         t=windows.t, derivative=settings, warnings=windows.warnings,
                         keep=windows.t.size <= KEEP_SAMPLES)
    est = estimator.fit_stream(reduced, model=model, offsets=offsets)
    span = segment if segment is not None else (-math.inf, math.inf)
    return Identification("all", (float(span[0]), float(span[1])), est, None, (), None,
                          "final", Tolerances()).to_dict()


def _span(span) -> str:
    a, b = span
    a = "" if a is None or not math.isfinite(a) else f"{a:g}"
    b = "" if b is None or not math.isfinite(b) else f"{b:g}"
    return f"{a}:{b}"


@click.command()
@click.argument("log", type=click.Path(exists=True))
@load_options
@model_option
@offsets_option
@segment_option
@click.option("--poses/--no-poses", default=None,
              help="The log is a static pose set: average the samples of each held pose into "
                   "one [default: recognised by itself].")
@derivative_options
@click.option("--threshold", type=POSITIVE, default=DEFAULT_THRESHOLD,
              show_default=True,
              help="A parameter is reported (not null) when its standard error is at most "
                   "this fraction of its physical scale.")
@click.option("--method", type=click.Choice(METHODS), default="batch", show_default=True,
              help="batch: least squares over the samples; rls: recursive least squares "
                   "(2.14) replayed sample by sample; gradient: the gradient estimator, a "
                   "baseline.")
@click.option("--lambda", "lam", type=FiniteFloat(0, 1, min_open=True), default=None,
              help="RLS forgetting factor per sample, 0 < λ ≤ 1 (2.15) [default 1]. Its "
                   "memory depends on the rate: at 1 kHz λ = 0.99 remembers only 0.1 s, too "
                   "short to identify 22 parameters in noise; prefer --memory.")
@click.option("--memory", type=POSITIVE, default=None,
              metavar="SECONDS",
              help="RLS forgetting as a time constant: λ = exp(−Δt/τ) at every sample.")
@click.option("--reset", type=_ResetType(), default=None,
              help="RLS covariance resetting: trace:V when tr P̃ < V, eig:V when its smallest "
                   "eigenvalue < V (P̃: covariance in units of the parameter scales), or "
                   "detect: when a χ² test on the residuals finds a change of the payload.")
@click.option("--false-alarm", type=FiniteFloat(0, 0.5, min_open=True, max_open=True),
              default=1e-6, show_default=True,
              help="--reset detect: false-alarm probability of one 10 ms block test.")
@click.option("--p0", type=POSITIVE, default=1e6,
              show_default=True,
              help="RLS initial (and reset) covariance, in units of the parameter scales "
                   "squared (large: diffuse start).")
@click.option("--theta0", type=_Theta0Type(), default=None,
              help="RLS/gradient initial estimate, e.g. m=3,mc_x=-1.5 (others 0).")
@click.option("--gain", type=FiniteFloat(0, 2, min_open=True, max_open=True),
              default=0.5, show_default=True, help="Gradient estimator step μ.")
@click.option("--trajectory", type=click.Path(dir_okay=False), default=None,
              metavar="FILE.csv",
              help="rls/gradient: write the estimate over time (t, every parameter, "
                   "<name>_std, resets); sequences go to FILE.<name>.csv.")
@click.option("--every", type=POSITIVE, default=0.01,
              show_default=True, metavar="SECONDS", help="Trajectory step.")
@click.option("--sequence", "sequences", type=SequenceType(), multiple=True,
              help="Also identify NAME=A:B (seconds, either end may be empty) on its own, "
                   "e.g. --sequence static=0:50 --sequence dynamic=50: (repeatable).")
@click.option("--truth", type=click.Path(exists=True, dir_okay=False), default=None,
              help="JSON with the true parameters (keys of --json): convergence is measured "
                   "against them instead of the final estimate.")
@click.option("--tolerance", type=_ToleranceType(), default=None,
              help="Convergence tolerances, e.g. mass=0.01,com=0.005,inertia=0.05,offset=0.05 "
                   "(mass and inertia relative, com in m and offsets absolute).")
@click.option("--holdout", type=FiniteFloat(0, 1, min_open=True, max_open=True), default=None,
              metavar="F",
              help="Fit on all but a fraction F of the log (5 contiguous blocks) and report "
                   "the residual/noise ratios on the held-out blocks (see loadid validate).")
@consistent_options
@click.option("--stream/--no-stream", default=None,
              help="MCAP: read and fit the log window by window in bounded memory (a plain "
                   "batch fit: no --poses, --sequence, --holdout or --consistent) [default: "
                   "for MCAP files over 256 MiB].")
@json_option
@output_option
@run_guarded
def estimate(  # noqa: PLR0913 - click passes one parameter per option
    log, mapping, reference, gravity, drop_nan, model, offsets, segment, poses, sg_window,
    sg_order, threshold, method, lam, memory, reset, false_alarm, p0, theta0, gain,
    trajectory, every, sequences, truth, tolerance, holdout, consistent, prior, stream,
    as_json, output):
    """Estimate the payload's inertial parameters and the sensor offsets from LOG.

    LOG is a CSV log in the canonical format (see the README), an MCAP file or a folder of
    per-topic CSV exports. The inertia is about the reference sensor's origin and, for the
    centre-of-mass quantities, about the centre of mass, in the reference sensor's axes.
    Parameters the data cannot determine are reported as unobservable.

    With --method rls or gradient the log is replayed sample by sample, as an adaptive
    controller would run; the convergence time of every quantity is reported.

    \b
    Examples:
      loadid estimate data/thesis-sim.csv
      loadid estimate run.csv --model stacked --segment 50: --json -o est.json
      loadid estimate run.mcap --map robot.toml --reference left
      loadid estimate run.csv --method rls --memory 2 --reset detect --trajectory traj.csv
      loadid estimate run.csv --sequence static=0:50 --sequence dynamic=50:
      loadid estimate run.csv --consistent --prior box:0.12,0.84,0.10
    """
    _check_method_options(method, lam, memory, reset, trajectory, truth)
    check_outputs(
        [output, trajectory,
         *(_sequence_path(trajectory, s.name) for s in sequences if trajectory)],
        inputs=[log, mapping, truth, *prior_input(prior)],
    )
    truth_data = read_truth(truth) if truth else None
    m = load_mapping(mapping)
    settings = derivative_settings(m, sg_window, sg_order)
    whole_log = {"--method rls/gradient": method != "batch", "--poses": bool(poses),
                 "--sequence": bool(sequences), "--holdout": holdout is not None,
                 "--consistent/--prior": bool(consistent) or prior is not None}
    # memory for the read, written on an idle core while the readers' modules (pandas) load
    warm_for_read(log)
    if _use_stream(log, stream, whole_log):
        result = _streamed_estimate(log, m, reference, gravity, drop_nan, model, offsets,
                                    segment, settings, threshold)
        emit(dumps(result) if as_json else format_estimate(result, str(log)), output)
        echo_warnings(result["warnings"])
        return
    if method == "rls" and detect_format(log) == "csv":
        # numba's import and set-up beside the reading of the CSV (parsed without the GIL)
        from ..estimators.recursive import preload_kernels

        preload_kernels()
    # the fit's modules load on a worker thread while the log is read: importing them is
    # Python's work, which the parse of a CSV (without the GIL) hides, where before it the
    # start-up ran them on one core
    fit_modules = background(_import_fit_modules)
    rec = load(log, m, reference=reference, gravity=gravity, drop_nan=drop_nan)
    fit_modules.result()
    from ..estimators.base import make_problem
    from ..estimators.batch import BatchLeastSquares
    from ..estimators.sequences import identify, identify_sequences

    problem = make_problem(rec, model=model, offsets=offsets, segment=segment, poses=poses,
                           derivative=settings)
    if method == "batch":
        estimator = BatchLeastSquares(threshold=threshold)
    elif method == "rls":
        from ..estimators.detect import ChiSquareDetector
        from ..estimators.recursive import RecursiveLeastSquares

        estimator = RecursiveLeastSquares(
            forgetting=1.0 if lam is None else lam, memory=memory, reset=reset, p0=p0,
            theta0=theta0, every=every, block=_block_for(every),
            threshold=threshold,
            detector=ChiSquareDetector(false_alarm=false_alarm),
        )
    else:
        from ..estimators.gradient import GradientEstimator

        estimator = GradientEstimator(gain=gain, theta0=theta0, every=every,
                                      threshold=threshold)
    held = None
    if holdout is not None:
        from ..validate import holdout_validation, split_problem

        problem, held = split_problem(problem, holdout, derivative=settings)
    kwargs = {"truth": truth_data, "truth_source": truth, "tolerances": tolerance}
    main_result = identify(problem, estimator, **kwargs)
    seq_results = identify_sequences(problem, estimator, list(sequences), **kwargs)

    result = main_result.to_dict()
    result.update(consistent_result(main_result.estimate, problem, consistent, prior))
    if sequences:
        result["sequences"] = {n: r.to_dict(span=True) for n, r in seq_results.items()}
    if held is not None:
        result["holdout"] = holdout_validation(problem, main_result.estimate, held,
                                               fraction=holdout, derivative=settings).to_dict()
    if trajectory and main_result.trajectory is not None:
        write_bytes_atomic(trajectory, main_result.trajectory.csv_parts())
        for n, r in seq_results.items():
            write_bytes_atomic(_sequence_path(trajectory, n), r.trajectory.csv_parts())

    if as_json:
        text = dumps(result)
    else:
        body = {k: v for k, v in result.items() if k not in ("convergence", "sequences")}
        parts = [format_estimate(body, str(log)), *_format_resets(result),
                 *_format_convergence(result),
                 *consistent_text(result)]
        if sequences:
            parts.append(_side_by_side(result["sequences"]))
        if held is not None:
            from .validate import format_holdout

            parts.append(format_holdout(result["holdout"]))
        text = "\n".join(parts)
    emit(text, output)
    echo_warnings(result["warnings"])
