"""Batch (offline) weighted least squares with honest standard errors."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from .._parallel import Pending, background, for_each, one_blas_thread, ordered_map
from ..errors import EstimationError, OptionError
from ..frames import DerivativeSettings, GraspGeometry, reference_kinematics, savgol_derivative
from ..identifiability import (
    DEFAULT_THRESHOLD,
    Identifiability,
    evaluate_combinations,
    judge_directions,
    judge_parameters,
)
from ..models import BASIS_SIZE, LinearModel, build_model, regressor_basis
from ..types import Recording
from .base import BatchDetails, Estimate, Problem, _window_warning, check_common_options
from .core import (
    MAX_REWEIGHTS,
    NormalEquations,
    accumulate_qr,
    channel_noise,
    check_enough_data,
    gram_factor,
    index_as_slice,
    internal_wrench_summary,
    kernel_truncation_factor,
    mean_net_force,
    misfit_warning,
    model_load_scales,
    model_parameter_scales,
    newey_west_fit_correction,
    newey_west_meat,
    noise_weights,
    observable_information,
    observable_pinv_apply,
    residual_correlation_length,
    residual_weights,
    rough_solution,
    solve_observable,
    with_offsets,
)

__all__ = ["BatchLeastSquares", "StreamedLog", "stream_log", "QR_FALLBACK_CONDITION",
           "MIN_SANDWICH_BLOCKS", "SANDWICH_BLOCKS_PER_DIRECTION", "STACKED_NET_Z"]

_MICRO = 8  # samples per stored score block (memory: n/8 × p floats)

#: ``solver='auto'`` re-solves by QR when the observable part of the scaled regressor has a
#: larger condition number κ: the Gram path's error after one refinement step is of order
#: ``(κ² ε)²``, below 1e-12 up to κ = 1e5 and growing fast beyond (Björck 1996, §2.9).
QR_FALLBACK_CONDITION = 1e5
#: The batch-means sandwich estimates a k×k "meat" from the block scores: it needs at least
#: this many blocks for a stable estimate at all ...
MIN_SANDWICH_BLOCKS = 30
#: ... and this many per observable direction (a k×k covariance from K samples has relative
#: error of order √(k/K)); with fewer, the classical covariance with the long-run variance
#: factor is used.
SANDWICH_BLOCKS_PER_DIRECTION = 5
#: Bandwidth of the Newey–West sandwich in units of the residuals' correlation length (the
#: first lag at which their autocorrelation falls below 0.05): the Bartlett kernel's weights
#: fall linearly, so it must reach well past the correlation for the long-run variance to be
#: counted (Monte-Carlo in tests/estimators/test_honest.py).
_NW_BANDWIDTH = 3.0
#: The Newey–West sandwich adds back what the fit takes from the residual scores
#: (:func:`~.core.newey_west_fit_correction`) from the Gram matrix of every micro block, on
#: logs of up to this many micro blocks (memory: this × k² floats); on longer ones the loss,
#: of order L/B, is corrected as for information spread evenly.
_MAX_GRAM_BLOCKS = 4096
_GRAM_SUB_BLOCKS = 512  # micro blocks per product in _micro_grams
#: Observability is re-judged with the inflated noise only when the inflation exceeds
#: rounding (1e-4 relative): a factor of 1.00001 cannot move a direction across the threshold
#: in any meaningful way and would only cost an SVD.
_REJUDGE_TOLERANCE = 1e-4
#: The stacked and net estimates of an inertial parameter disagree when they differ by more
#: than this many combined standard errors (a 4σ event has probability 6e-5 under the
#: hypothesis of no internal wrench, even over ten parameters).
STACKED_NET_Z = 4.0


@dataclass(frozen=True)
class _Scales:
    """Column scales of the solve, and the scales the marginal errors are judged against."""

    solve: np.ndarray
    judge: np.ndarray


@dataclass(frozen=True)
class _Solution:
    """The normal equations, the judgement of their directions and the solution."""

    normal: NormalEquations
    ident: Identifiability
    theta: np.ndarray
    noise: float  # whitened residual level of the white-noise assumption


@dataclass(frozen=True)
class _Residuals:
    """The residual pass: whitened residuals, block scores, and ``Aᵀe`` for the refinement."""

    whitened: np.ndarray  # (r, n), float64: one row per channel (spent by the correlation)
    scores: np.ndarray  # (n / _MICRO, k) score sums in observable scaled coordinates
    atr: np.ndarray  # (p,)
    sigma: np.ndarray | None = None  # (r,) the weights of the pass (for the micro Grams)
    sum_squares: float = float("nan")  # Σ ẽ², taken before the correlation (no squared copy)


@dataclass(frozen=True)
class _Covariance:
    """Covariance in the observable scaled coordinates, and how it was computed."""

    cov_z: np.ndarray  # (k, k)
    kind: str
    variance_inflation: float | None = None
    blocks: int | None = None
    block_samples: int | None = None


@dataclass(frozen=True)
class _Data:
    """The samples of one fit, reduced to what the batch estimator reads.

    Every regressor row and measurement is a linear map of ``z = [u, h, 1]``
    (:meth:`~loadid_cli.models.LinearModel.basis_maps`): ``u`` the twelve kinematic basis
    functions, ``h`` the wrenches of the sensors of ``model.grasp``. So the normal equations of
    any weighting are linear maps of ``zz = Σ_k z_k z_kᵀ``, accumulated once; a pass over the
    samples is needed only for the residual series (their correlation and the scores).
    """

    model: LinearModel
    n_samples: int
    t_span: tuple[float, float]
    warnings: tuple[str, ...]
    derived: bool
    zz: np.ndarray  # (d, d)
    chunks: Callable[[], Iterator[np.ndarray]]  # z, chunk after chunk
    measurements: Callable[[LinearModel], np.ndarray]  # y (n, r) of a model
    scales: Callable[[LinearModel, np.ndarray], tuple[np.ndarray, np.ndarray]]
    internal_wrench: Callable[..., object]  # (model, scratch=None) -> InternalWrench
    source: str = ""
    maps: dict = field(default_factory=dict, compare=False)

    def with_model(self, model: LinearModel) -> _Data:
        return replace(self, model=model, maps={})

    def basis_maps(self) -> tuple[np.ndarray, np.ndarray]:
        if "b" not in self.maps:
            b, q = self.model.basis_maps(len(self.model.grasp.names))
            self.maps["b"], self.maps["q"] = b, q
            # per-channel blocks: Σ Φ_jᵀΦ_j, Σ Φ_jᵀ y_j, Σ y_j² (unweighted, any σ)
            # (a three-operand einsum sums naively over both inner indices: products first)
            bz = b @ self.zz
            self.maps["g"] = bz @ b.transpose(0, 2, 1)
            self.maps["r"] = np.einsum("jpe,je->jp", bz, q)
            self.maps["yy"] = np.einsum("je,je->j", q @ self.zz, q)
        return self.maps["b"], self.maps["q"]

    def channel_blocks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        self.basis_maps()
        return self.maps["g"], self.maps["r"], self.maps["yy"]


def _z_block(acc, w, dw, g, wrenches: list[np.ndarray]) -> np.ndarray:
    """``z = [u, h, 1]`` of a block of samples (see :class:`_Data`)."""
    n = acc.shape[0]
    z = np.empty((n, BASIS_SIZE + 3 * len(wrenches) + 1))
    regressor_basis(acc, w, dw, g, out=z)
    col = BASIS_SIZE
    for x in wrenches:
        z[:, col : col + 3] = x
        col += 3
    z[:, -1] = 1.0
    return z


def _moments(chunks: Iterable[np.ndarray], d: int) -> np.ndarray:
    zz = np.zeros((d, d))
    for g in ordered_map(_gram, chunks):  # summed in the chunks' order
        zz += g
    return 0.5 * (zz + zz.T)


def _gram(z: np.ndarray) -> np.ndarray:
    return z.T @ z


#: The reweighting passes of logs of at least this many samples take their decisions from the
#: per-channel blocks (:meth:`BatchLeastSquares._light_fit`); shorter logs, where a full fit is
#: cheap and a rank changes the weights visibly, refit in full.
_LIGHT_SAMPLES = 100_000
#: ... provided that every channel's residual sum of squares exceeds this fraction of its
#: measurements' (the cancellation in the sum then loses less than 1e-8 of it).
_LIGHT_CANCELLATION = 1e-8

#: The blocks of ``z`` of an in-memory problem are kept between the passes up to this size
#: (120 MB for 10 minutes of two arms at 1 kHz), and rebuilt for every pass beyond it.
_MAX_KEPT_BYTES = 1 << 29


def _problem_data(problem: Problem, chunk_size: int) -> _Data:
    """The :class:`_Data` of a problem whose recording is in memory."""
    kin, rec = problem.kinematics, problem.recording
    sensors = [rec.sensor(n) for n in problem.model.grasp.names]

    d = BASIS_SIZE + 6 * len(sensors) + 1
    kept: list[np.ndarray] = []
    keep = problem.n_samples * d * 8 <= _MAX_KEPT_BYTES
    complete = [False]

    def block(idx: np.ndarray) -> np.ndarray:
        sl = index_as_slice(idx)
        return _z_block(kin.acceleration[sl], kin.angular_velocity[sl],
                        kin.angular_acceleration[sl], kin.gravity[sl],
                        [x for s in sensors for x in (s.force[sl], s.torque[sl])])

    def chunks() -> Iterator[np.ndarray]:
        if complete[0]:
            yield from kept
            return
        kept.clear()
        for z in ordered_map(block, problem.chunks(chunk_size)):  # built by the workers
            if keep:
                kept.append(z)
            yield z
        complete[0] = keep

    mean_force: dict[tuple[str, ...], np.ndarray] = {}

    def scales(model: LinearModel, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # load_scales and parameter_scales of the problem, with the mean force taken once
        if model.sensors not in mean_force:
            mean_force[model.sensors] = mean_net_force(problem, model.sensors)
        load = model_load_scales(model, mean_force[model.sensors], rec.gravity, theta)
        return load, model_parameter_scales(model, load, theta)

    t = problem.t
    maps = _Maps(chunks, problem.n_samples, len(sensors))
    return _Data(
        model=problem.model, n_samples=problem.n_samples,
        t_span=(float(t[0]), float(t[-1])) if t.size else (np.nan, np.nan),
        warnings=tuple(problem.warnings), derived=kin.derived,
        zz=_moments(chunks(), d), chunks=chunks,
        measurements=maps.measurements, scales=scales,
        internal_wrench=maps.internal_wrench, source=rec.source,
    )


def _z_map(chunks: Iterable[np.ndarray], m: np.ndarray, n: int,
           out: np.ndarray | None = None) -> np.ndarray:
    """``z m`` over all the ``n`` samples, chunk after chunk (measurements, internal wrench).

    Returned in Fortran order: each channel is contiguous, as the noise estimate wants it
    (the transpose of ``out``, a C-ordered float64 array of shape (channels, n), when it is
    given). The products run over the functions of ``z`` that the map reads (a run of them:
    the wrenches of the sensors, for the measurements and the internal wrench), the others
    adding exact zeros.
    """
    if out is None:
        out = np.empty((m.shape[1], n))
    nz = np.flatnonzero(np.any(m != 0.0, axis=1))
    cols = (slice(int(nz[0]), int(nz[-1]) + 1) if nz.size and nz[-1] - nz[0] + 1 == nz.size
            else slice(None))
    mt = np.ascontiguousarray(m[cols].T)

    def chunk(item: tuple[np.ndarray, int]) -> None:  # each chunk its own columns
        z, pos = item
        np.matmul(mt, z[:, cols].T, out=out[:, pos : pos + z.shape[0]])  # no temporary

    for_each(chunk, with_offsets(chunks))
    return out.T


class _Maps:
    """The measurements and internal wrenches of :class:`_Data`, linear maps of ``z``.

    A stacked fit reads three maps of the same samples: its measurements, then those of the
    net model it is compared with and the internal wrench (:meth:`BatchLeastSquares.
    _stacked_checks`). The first request of a stacked model's measurements takes the first
    two in one pass over the chunks (one read of them instead of two); the net model's is
    kept until asked for, and handed over once (then freed with its user). The internal
    wrench, asked for once the stacked fit is done, is written into memory that the caller
    hands back (``scratch``: the stacked measurements, spent by then, of its shape), instead
    of into new pages, whose first touch costs more than the product.
    """

    def __init__(self, chunks: Callable[[], Iterator[np.ndarray]], n: int,
                 n_sensors: int) -> None:
        self._chunks, self._n, self._n_sensors = chunks, n, n_sensors
        self._kept: list[tuple[np.ndarray, np.ndarray]] = []  # (map, z map)

    def _take(self, m: np.ndarray) -> np.ndarray | None:
        for i, (mm, out) in enumerate(self._kept):
            if mm.shape == m.shape and np.array_equal(mm, m):
                del self._kept[i]
                return out
        return None

    def measurements(self, model: LinearModel) -> np.ndarray:
        m = model.basis_maps(self._n_sensors)[1].T
        out = self._take(m)
        if out is not None:
            return out
        maps = [m]
        if model.kind == "stacked":
            maps.append(model.with_kind("net").basis_maps(self._n_sensors)[1].T)
        both = _z_map(self._chunks(), np.hstack(maps), self._n).T  # (channels, n), C order
        at = np.cumsum([0] + [x.shape[1] for x in maps])
        outs = [both[a:b].T for a, b in zip(at[:-1], at[1:], strict=True)]
        self._kept.extend(zip(maps[1:], outs[1:], strict=True))
        return outs[0]

    def internal_wrench(self, model: LinearModel, scratch: np.ndarray | None = None):
        m = _internal_map(model, self._n_sensors)
        out = _rows_buffer(scratch, (m.shape[1], self._n))
        return internal_wrench_summary(_z_map(self._chunks(), m, self._n, out=out))


def _rows_buffer(a: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
    """``a`` when it can take a result of ``shape`` with a row per channel (C-ordered,
    float64, writeable), else None (the caller then makes a new array)."""
    if (a is not None and a.shape == shape and a.dtype == np.float64
            and a.flags.c_contiguous and a.flags.writeable):
        return a
    return None


def _internal_map(model: LinearModel, n_sensors: int) -> np.ndarray:
    """The map ``z ↦ (I − G₁⁺G₁) h`` of :meth:`~loadid_cli.models.LinearModel.internal_wrench`."""
    proj = model.internal_projection()
    m = np.zeros((BASIS_SIZE + 6 * n_sensors + 1, proj.shape[0]))
    m[BASIS_SIZE : BASIS_SIZE + proj.shape[0]] = proj.T
    return m


class _Regroup:
    """Rows of a stream regrouped into blocks of exactly ``size`` rows (the last shorter)."""

    def __init__(self, size: int) -> None:
        self.size, self.pending, self.count = size, [], 0

    def push(self, rows: np.ndarray) -> list[np.ndarray]:
        self.pending.append(rows)
        self.count += rows.shape[0]
        out = []
        if self.count >= self.size:
            allrows = np.concatenate(self.pending) if len(self.pending) > 1 else self.pending[0]
            full = (self.count // self.size) * self.size
            out = [allrows[k : k + self.size] for k in range(0, full, self.size)]
            rest = allrows[full:]
            self.pending, self.count = ([rest] if rest.shape[0] else []), rest.shape[0]
        return out

    def flush(self) -> list[np.ndarray]:
        out = [np.concatenate(self.pending)] if self.count else []
        self.pending, self.count = [], 0
        return out


class StreamedLog:
    """A log consumed chunk by chunk, reduced to what a batch fit needs (:func:`stream_log`).

    Attributes
    ----------
    n_samples : int
    source : str
    sensors : tuple of str
        The sensors, the reference first.
    grasp : GraspGeometry
        Relative poses measured over the whole stream (as
        :func:`~loadid_cli.frames.grasp_geometry` does).

    Notes
    -----
    Per sample it keeps ``z = [u, h, 1]`` (12 + 6N + 1 float64: 200 bytes for two sensors),
    in blocks of ``chunk_size`` rows, and for every sensor but the reference its relative pose
    in float32 (48 bytes, for the slip check only), against 50 float64 columns and two
    rotation arrays of the recording itself. ``Σ z zᵀ`` is summed block by block as the
    stream arrives.
    """

    def __init__(self, chunk_size: int, segment: tuple[float, float] | None = None,
                 derivative: _Differentiator | None = None, *, keep: bool = True,
                 geometry: bool = True) -> None:
        self._keep, self._geometry = keep, geometry
        self._replay: Callable[[], Iterator[np.ndarray]] | None = None
        self._regroup = _Regroup(chunk_size)
        self._segment = segment
        self._diff = derivative
        self._pending: list[Recording] = []  # samples waiting for their derivative's context
        self.blocks: list[np.ndarray] = []
        self.zz: np.ndarray | None = None
        self.n_samples = 0
        self.t_span = (np.nan, np.nan)
        self.source = ""
        self.sensors: tuple[str, ...] = ()
        self.template: Recording | None = None
        self.gravity: np.ndarray | None = None
        self.warnings: list[str] = []
        self.derived = False
        self._n_all = 0
        self._t_last = -np.inf
        self._rot_sum: np.ndarray | None = None
        self._pos_sum: np.ndarray | None = None
        self._rel: list[list[np.ndarray]] = []
        self.grasp: GraspGeometry | None = None

    def _check(self, rec: Recording) -> None:
        names = tuple(s.name for s in rec.ordered_sensors())
        if self.template is None:
            self.template, self.sensors, self.source = rec.take(slice(0, 1)), names, rec.source
            self.gravity = np.asarray(rec.gravity, dtype=float)
            n = len(names)
            self._rot_sum, self._pos_sum = np.zeros((n, 3, 3)), np.zeros((n, 3))
            self._rel = [[] for _ in names[1:]]
        elif names != self.sensors or not np.array_equal(rec.gravity, self.gravity):
            raise EstimationError(
                f"{rec.source}: a chunk has the sensors {list(names)} or another gravity; "
                f"expected the sensors {list(self.sensors)} of the first chunk")
        elif rec.t.size and rec.t[0] <= self._t_last:
            raise EstimationError(
                f"{rec.source}: a chunk starts at {rec.t[0]:g} s, not after the previous one's "
                f"end {self._t_last:g} s; expected consecutive, non-overlapping chunks")
        ref = rec.reference_stream
        missing = ref.linear_acceleration is None or ref.angular_acceleration is None
        if missing and self._diff is None:
            raise EstimationError(
                f"{rec.source}: streamed estimation of a log without the reference sensor's "
                f"accelerations ({ref.name}.ax … dwz) needs the whole time base to "
                "differentiate its twist (stream_log(..., t=...)); or read the whole log")
        self.derived |= missing

    def add(self, rec: Recording) -> None:
        """Reduce one chunk of the log (the segment is applied here)."""
        self._check(rec)
        if rec.t.size == 0:
            return
        self._t_last = float(rec.t[-1])
        self._n_all += int(rec.t.size)
        self.warnings.extend(w for w in rec.warnings if w not in self.warnings)
        if self._geometry:
            self._grasp_sums(rec.ordered_sensors())  # the grasp is of the whole log
        if not self.derived:
            self._reduce(rec)
            return
        self._pending.append(rec)
        self._differentiate(final=False)

    def _differentiate(self, final: bool) -> None:
        """Reduce the pending samples whose derivative has its whole window."""
        if not self._pending:
            return
        vel = np.concatenate([np.hstack([r.reference_stream.linear_velocity,
                                         r.reference_stream.angular_velocity])
                              for r in self._pending])
        out = self._diff.push(vel, final)
        if out is None:
            return
        done = 0
        while self._pending and done < out.shape[0]:
            rec = self._pending[0]
            take = min(rec.t.size, out.shape[0] - done)
            piece = rec if take == rec.t.size else rec.take(slice(0, take))
            d = out[done : done + take]
            ref = piece.reference_stream
            ref = replace(ref, linear_acceleration=(ref.linear_acceleration if
                                                   ref.linear_acceleration is not None
                                                   else d[:, :3]),
                          angular_acceleration=(ref.angular_acceleration if
                                                ref.angular_acceleration is not None
                                                else d[:, 3:]))
            self._reduce(replace(piece, sensors=tuple(ref if s.name == ref.name else s
                                                      for s in piece.sensors)))
            done += take
            if take == rec.t.size:
                self._pending.pop(0)
            else:
                self._pending[0] = rec.take(slice(take, None))

    def _reduce(self, rec: Recording) -> None:
        """z of the chunk's samples in the segment, into the blocks."""
        if self._segment is not None:
            keep = np.flatnonzero((rec.t >= self._segment[0]) & (rec.t < self._segment[1]))
            if keep.size < rec.t.size:
                rec = rec.take(keep)
        if rec.t.size == 0:
            return
        first = self.n_samples == 0
        self.t_span = (float(rec.t[0]) if first else self.t_span[0], float(rec.t[-1]))
        self.n_samples += int(rec.t.size)
        kin = reference_kinematics(rec)
        z = _z_block(kin.acceleration, kin.angular_velocity, kin.angular_acceleration,
                     kin.gravity, [x for s in rec.ordered_sensors() for x in (s.force, s.torque)])
        for block in self._regroup.push(z):
            self._store(block)

    def _grasp_sums(self, sensors) -> None:
        """Sums for the chordal mean of the relative poses (:func:`~.frames.grasp_geometry`)."""
        ref = sensors[0]
        ref_t = ref.rotation.as_matrix().transpose(0, 2, 1)
        ref_inv = ref.rotation.inv()
        for i, s in enumerate(sensors):
            rel_rot = np.matmul(ref_t, s.rotation.as_matrix())
            rel_pos = ref_inv.apply(s.position - ref.position)
            self._rot_sum[i] += rel_rot.sum(axis=0)
            self._pos_sum[i] += rel_pos.sum(axis=0)
            if i:
                self._rel[i - 1].append(np.hstack([rel_pos, rel_rot.reshape(-1, 9)]
                                                  ).astype(np.float32))

    def _store(self, block: np.ndarray) -> None:
        self.zz = block.T @ block if self.zz is None else self.zz + block.T @ block
        if self._keep:
            self.blocks.append(block)

    def _blocks(self) -> Iterator[np.ndarray]:
        """The z blocks in order: kept, or made again from the source (``keep=False``)."""
        return iter(self.blocks) if self._replay is None else self._replay()

    def finish(self) -> None:
        """Close the stream: the last samples, the last short block and the grasp geometry."""
        self._differentiate(final=True)
        for block in self._regroup.flush():
            self._store(block)
        if self.zz is not None:
            self.zz = 0.5 * (self.zz + self.zz.T)
        if not self.n_samples or not self._geometry:
            return
        rots, poss, dps, das = [], [], [], []
        for i in range(len(self.sensors)):
            u, _, vt = np.linalg.svd(self._rot_sum[i] / self._n_all)
            mean_rot = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
            mean_pos = self._pos_sum[i] / self._n_all
            dp = da = 0.0
            for rel in (self._rel[i - 1] if i else ()):
                pos, rot = rel[:, :3].astype(float), rel[:, 3:].astype(float)
                dp = max(dp, float(np.max(np.linalg.norm(pos - mean_pos, axis=1))))
                tr = rot @ mean_rot.reshape(9)
                da = max(da, float(np.max(np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0)))))
            rots.append(mean_rot)
            poss.append(mean_pos)
            dps.append(dp)
            das.append(da)
        self._rel = []
        self.grasp = GraspGeometry(names=self.sensors, rotations=np.array(rots),
                                   positions=np.array(poss),
                                   max_position_deviation=np.array(dps),
                                   max_angle_deviation=np.array(das))

    def data(self, kind: str | None, offsets: bool) -> _Data:
        """The :class:`_Data` of a fit of ``kind`` on the stream."""
        model = build_model(self.template, kind, offsets=offsets, grasp=self.grasp)
        h0, n_s = BASIS_SIZE, len(self.sensors)

        def scales(m: LinearModel, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            used = [self.sensors.index(n) for n in m.sensors]
            total = self.zz[-1]  # Σ z: the constant's row
            f = sum(total[h0 + 6 * i : h0 + 6 * i + 3] for i in used) / self.n_samples
            load = model_load_scales(m, f, self.gravity, theta)
            return load, model_parameter_scales(m, load, theta)

        warns = list(self.warnings)
        if model.kind != "single":
            warns.extend(self.grasp.slips())
        maps = _Maps(self._blocks, self.n_samples, n_s)
        return _Data(model=model, n_samples=self.n_samples, t_span=self.t_span,
                     warnings=tuple(warns), derived=self.derived, zz=self.zz,
                     chunks=self._blocks, measurements=maps.measurements, scales=scales,
                     internal_wrench=maps.internal_wrench, source=self.source)


class _Differentiator:
    """:func:`~loadid_cli.frames.derivative` of a signal that arrives in pieces.

    The Savitzky–Golay filter of the whole signal is a convolution inside and a polynomial fit
    of the first and last ``w`` samples at its ends (``mode='interp'``): each piece is filtered
    with the ``w − 1`` samples before it, and its last ``w // 2`` samples wait for the next
    piece, so every value is that of the filter of the whole signal.
    """

    def __init__(self, t: np.ndarray, settings: DerivativeSettings, source: str) -> None:
        t = np.asarray(t, dtype=float)
        dts = np.diff(t)
        dt = float(np.median(dts)) if dts.size else 0.0
        if t.size < 5 or not np.max(np.abs(dts - dt)) <= 1e-3 * dt:
            raise EstimationError(
                f"{source}: the twist of a streamed log is differentiated only on evenly spaced "
                "stamps (within 0.1 %) of at least 5 samples; read the whole log instead")
        self.w = settings.samples(dt, t.size)
        self.order = min(settings.order, self.w - 1)
        self.dt = dt
        self.context = np.zeros((0, 6))

    def push(self, x: np.ndarray, final: bool) -> np.ndarray | None:
        """Derivatives of the first rows of ``x`` (all of them when ``final``), or None."""
        half = self.w // 2
        ext = np.concatenate([self.context, x])
        n_out = x.shape[0] if final else x.shape[0] - half
        if n_out <= 0 or ext.shape[0] < self.w:
            if final:
                raise EstimationError("a streamed log shorter than its derivative window")
            return None
        d = savgol_derivative(ext, self.w, self.order, self.dt)
        start = self.context.shape[0]
        end = start + n_out
        self.context = ext[max(0, end - (self.w - 1)) : end]
        return d[start:end]


def _replayed_blocks(chunks: Iterable[Recording], twin: StreamedLog) -> Iterator[np.ndarray]:
    """The z blocks of a stream made again by ``twin`` (a fresh reducer), one at a time."""
    for rec in chunks:
        twin.add(rec)
        yield from twin.blocks
        twin.blocks.clear()
    twin._differentiate(final=True)
    yield from twin.blocks
    yield from twin._regroup.flush()


def stream_log(chunks: Iterable[Recording], *, segment: tuple[float, float] | None = None,
               chunk_size: int = 20000, t: np.ndarray | None = None,
               derivative: DerivativeSettings | None = None,
               warnings: Iterable[str] = (), keep: bool = True) -> StreamedLog:
    """Consume consecutive, non-overlapping chunks of a log for a batch fit.

    Parameters
    ----------
    chunks : iterable of Recording
        Pieces of one log in time order (their concatenation is the log), each with the same
        sensors, reference and gravity.
    segment : tuple of float, optional
        ``(start, end)`` in seconds: only the samples with ``start <= t < end`` are fitted
        (the grasp and the derivatives are those of the whole log, as in
        :func:`~loadid_cli.estimators.base.make_problem`).
    chunk_size : int
        Rows per stored block; give the estimator's ``chunk_size`` so that the fit is that of
        the whole log exactly (the scores are summed per block).
    t : ndarray, optional
        The whole log's time base (``McapStream.t``): needed when the reference sensor has no
        accelerations, to differentiate its twist as :func:`~loadid_cli.frames.derivative`
        does on the whole log (evenly spaced stamps only).
    derivative : DerivativeSettings, optional
        The Savitzky–Golay settings (default :class:`~loadid_cli.frames.DerivativeSettings`).
    warnings : iterable of str
        The log's own warnings (a stream that keeps them apart from its chunks).
    keep : bool
        Keep the reduced samples (z, 200 bytes per sample for two sensors) for the residual
        statistics. ``False`` keeps only their sums and reads ``chunks`` again for each pass
        that needs the samples (the residuals, the noise, the internal wrench): memory that
        does not grow with the log, for one more read of it per pass. ``chunks`` must then be
        re-iterable (a :class:`~loadid_cli.io.mcap_stream.McapStream`, a list), not an
        iterator.

    Returns
    -------
    StreamedLog
        For :meth:`BatchLeastSquares.fit_stream`.

    Raises
    ------
    EstimationError
        A chunk with other sensors or gravity, one that overlaps the previous one, or one
        without the reference sensor's accelerations when ``t`` is not given or not evenly
        spaced.
    """
    settings = derivative or DerivativeSettings()
    if not keep and iter(chunks) is chunks:
        raise EstimationError("stream_log(keep=False) reads its chunks again: give a "
                              "re-iterable source (a McapStream or a list), not an iterator")

    def reducer(**kwargs: bool) -> StreamedLog:
        diff = None if t is None else _Differentiator(t, settings, "stream")
        return StreamedLog(chunk_size, segment, diff, **kwargs)

    out = reducer(keep=keep)
    out.warnings.extend(warnings)
    for rec in chunks:
        out.add(rec)
    out.finish()
    if not keep:
        out._replay = lambda: _replayed_blocks(chunks, reducer(geometry=False))
    if out.derived:
        out.warnings.extend(_window_warning(t, out.source, settings))
    return out


@dataclass(frozen=True)
class BatchLeastSquares:
    """Weighted least squares over a whole segment, accumulated in chunks.

    Parameters
    ----------
    threshold : float
        Largest marginal standard error, as a fraction of a parameter's scale, of a
        parameter reported as a number (see :mod:`loadid_cli.identifiability`; default
        :data:`~loadid_cli.identifiability.DEFAULT_THRESHOLD`).
    chunk_size : int
        Samples per chunk; memory does not grow with the log beyond the residuals.
    weighting : {'noise', 'none'}
        ``noise`` divides every measured channel by its noise deviation (estimated from
        third differences, then from the fit's residuals when those disagree, see
        :func:`~.core.residual_weights`), so that a noisy F_z does not drown an accurate
        torque; ``none`` gives ordinary least squares.
    robust_covariance : bool
        Correct the covariance for residuals correlated in time (a sandwich of the scores).
    solver : {'auto', 'qr', 'gram'}
        ``qr`` accumulates a tall-skinny QR, ``gram`` the equilibrated Gram matrix with one
        step of iterative refinement; ``auto`` uses the Gram path and falls back to QR when
        the observable part of the scaled regressor has a condition number above
        :data:`QR_FALLBACK_CONDITION`.

    Notes
    -----
    Rows are whitened, ``A = W Φ``. The columns are scaled by the physical parameter
    scales ``S`` before the decomposition ``A S = U Σ Vᵀ``; the directions that the data
    leave undetermined are dropped (minimum-norm solution on the kept subspace), and each
    parameter is judged by its marginal standard error
    (:func:`~loadid_cli.identifiability.judge_directions`).

    Every row is a linear map of ``z_k = [u_k, h_k, 1]`` (:class:`_Data`): one pass over the
    samples sums ``Z = Σ z_k z_kᵀ`` (25 × 25 for two sensors), and the ``gram`` path forms
    ``AᵀA = Σ_j B_j Z B_jᵀ / σ_j²`` from it for any weights (the reweighting and the net
    comparison of a stacked fit need no further pass), takes its SVD in equilibrated
    columns, and refines the solution once with the exact residuals of the residual pass,
    ``δ = (AᵀA)⁺ Aᵀ(b − Aθ)``; the error after one step is of order ``(κ² ε)²`` relative,
    below 1e-12 for κ ≤ 1e5 [3]. The ``qr`` path stacks ``[R | Qᵀb]`` with each new chunk
    of rows (rebuilt from ``z``) and re-triangularises, so the normal equations are never
    formed.

    The covariance is the sandwich ``(AᵀA)⁺ (Σ_b g_b g_bᵀ) (AᵀA)⁺`` with the score sums
    ``g_b = Σ_{k∈b} A_kᵀ e_k`` over blocks longer than the residual correlation (batch
    means), scaled by ``K/(K-1) · n/(n-rank)``; with too few blocks, the Newey–West
    estimate of the scores' long-run covariance [1] (8-sample score sums, Bartlett kernel),
    with what the fit takes from the residual scores added back
    (:func:`~.core.newey_west_fit_correction`) and the kernel's truncation of the
    correlation undone (:func:`~.core.kernel_truncation_factor`). For white residuals
    (correlation length 1) it is the classical ``s² (AᵀA)⁻¹``.

    References
    ----------
    .. [1] W. K. Newey, K. D. West, "A simple, positive semi-definite, heteroskedasticity and
       autocorrelation consistent covariance matrix", Econometrica 55(3), 1987.
    .. [2] C.-H. Menq, J.-H. Borm, "Estimation and observability measure of parameter errors
       in a robot kinematic model", 1991 (observability, (2.20)–(2.23)).
    .. [3] Å. Björck, Numerical Methods for Least Squares Problems, SIAM, 1996, §2.9
       (iterative refinement of least-squares solutions).
    """

    threshold: float = DEFAULT_THRESHOLD
    chunk_size: int = 20000
    weighting: str = "noise"
    robust_covariance: bool = True
    solver: str = "auto"

    def __post_init__(self) -> None:
        check_common_options(self.threshold, self.chunk_size, self.weighting)
        if self.solver not in ("auto", "qr", "gram"):
            raise OptionError("solver must be 'auto', 'qr' or 'gram'")

    # -- passes over the data ----------------------------------------------------------------
    def _rows(self, data: _Data, sigma: np.ndarray):
        """Whitened rows ``(A, b)`` chunk after chunk, built from ``z`` (for the QR path)."""
        b, q = data.basis_maps()
        p = data.model.n_parameters
        bw = (b / sigma[:, None, None]).reshape(-1, b.shape[2]).T  # (d, r·p)
        qw = (q / sigma[:, None]).T  # (d, r)
        for z in data.chunks():
            yield (z @ bw).reshape(-1, p), (z @ qw).reshape(-1)

    def _accumulate(self, data: _Data, sigma: np.ndarray, solver: str) -> NormalEquations:
        """The whitened normal equations: from the per-channel blocks (Gram), or by QR."""
        if solver == "qr":
            return accumulate_qr(self._rows(data, sigma), data.model.n_parameters)
        g, r, yy = data.channel_blocks()
        w = 1.0 / sigma**2
        gram = np.einsum("j,jpq->pq", w, g)
        gram = 0.5 * (gram + gram.T)
        return NormalEquations(gram, w @ r, gram_factor(gram), None, float(w @ yy))

    def _judge(self, data: _Data, normal: NormalEquations, scales: _Scales,
               noise: float) -> Identifiability:
        return judge_directions(normal.factor, scales.solve, data.model.parameter_names,
                                noise=noise, threshold=self.threshold,
                                parameter_scales=scales.judge)

    # -- the steps of the fit ------------------------------------------------------------------
    def _solve(self, data: _Data, sigma: np.ndarray, normal: NormalEquations, scales: _Scales,
               rough: np.ndarray) -> _Solution:
        """Judge the directions against the white-noise residual level and solve.

        The residual level needs a solution: the Gram path takes the residual of the rough
        solution (every direction above round-off, :func:`~.core.rough_solution`); the QR
        path has its residual sum of squares from the factorisation. With
        ``solver='auto'`` an ill-conditioned kept part is re-solved by QR.
        """
        model = data.model
        dof = max(data.n_samples * model.n_outputs - model.n_parameters, 1)
        if normal.qty is not None:
            rss0 = normal.rss
        else:
            th_tmp = rough
            rss0 = max(normal.rss - 2 * th_tmp @ normal.rhs + th_tmp @ normal.gram @ th_tmp,
                       0.0)
        s_iid = float(np.sqrt(rss0 / dof)) or 1e-300
        ident = self._judge(data, normal, scales, s_iid)
        k, sv = ident.rank, ident.singular_values
        if self.solver == "auto" and k and sv[0] / sv[k - 1] > QR_FALLBACK_CONDITION:
            normal = self._accumulate(data, sigma, "qr")
            ident = self._judge(data, normal, scales, s_iid)
        return _Solution(normal, ident, solve_observable(normal, ident), s_iid)

    def _residual_pass(self, data: _Data, sigma: np.ndarray, sol: _Solution, *,
                       out: np.ndarray | None = None) -> _Residuals:
        """Whitened residuals, per-sample scores summed over micro blocks, and ``Aᵀe``.

        ``out``: a C-ordered float64 array of shape (channels, samples) that receives the
        residuals (and is returned in :class:`_Residuals`), else a new one.

        Notes
        -----
        With ``Φ_kj = B_j z_k`` and ``y_kj = q_j · z_k`` the residual is
        ``e_kj = (q_j − B_jᵀθ) · z_k``, one product ``z C`` per chunk. The score of a micro
        block is ``Σ_k A_kᵀ ẽ_k = Σ_j B_j (Σ_k z_k ẽ_kj / σ_j)``: the block sums of
        ``z_k ẽ_kᵀ`` (d × r) times a constant map into the observable scaled coordinates,
        so the regressor is never formed.

        Only the functions of ``z`` that enter the rows (``B``'s nonzero columns: the
        kinematic basis and the constant, not the wrenches, which enter ``y`` alone) enter
        the scores and ``Aᵀe``: their sums run over those columns (13 of 25 for two arms).
        """
        model = data.model
        n, nout = data.n_samples, model.n_outputs
        ident, theta = sol.ident, sol.theta
        k = ident.rank
        b, q = data.basis_maps()
        c = (q - np.einsum("jpd,p->jd", b, theta)).T / sigma[None, :]  # (d, r): whitened e
        used = np.flatnonzero(np.any(b != 0.0, axis=(0, 1)))  # the columns in the rows
        du = used.size
        runs = _runs(used)
        bs = b[:, :, used] / sigma[:, None, None]  # whitened rows A_j = B_j / σ_j
        # (du·r, k): block sums of z ẽᵀ to scores in observable scaled coordinates
        to_scores = np.einsum("jpd,p,pk->djk", bs, ident.scales,
                              ident.right_vectors[:, :k]).reshape(du * nout, k)
        # a row per channel, as the correlation sums read it
        resid = np.empty((nout, n)) if out is None else out

        ct = np.ascontiguousarray(c.T)

        def chunk(item: tuple[np.ndarray, int]) -> tuple[np.ndarray, np.ndarray]:
            z, pos = item
            rows = z.shape[0]
            # ẽᵀ = cᵀ zᵀ written by the product straight into the chunk's columns of resid
            et = resid[:, pos : pos + rows]
            np.matmul(ct, z.T, out=et)
            nb, pad = -(-rows // _MICRO), -rows % _MICRO
            zu = np.empty((nb * _MICRO, du))  # the rows' columns, zero padded to micro blocks
            for (lo, hi), (src_lo, src_hi) in runs:  # slices: np.take is several times slower
                zu[:rows, lo:hi] = z[:, src_lo:src_hi]
            zu[rows:] = 0.0
            full = rows - rows % _MICRO  # whole micro blocks read ẽ in place; a last one
            e_blocks = et[:, :full].reshape(nout, full // _MICRO, _MICRO).transpose(1, 2, 0)
            if pad:  # that is padded, from a copy
                tail = np.zeros((1, _MICRO, nout))
                tail[0, : rows - full] = et[:, full:].T
                e_blocks = np.concatenate([e_blocks, tail])
            blocks = np.matmul(zu.reshape(nb, _MICRO, du).transpose(0, 2, 1), e_blocks)
            # Σ_k z_k ẽ_kᵀ of the chunk is the sum of its micro blocks' (the padding adds zeros)
            return blocks.sum(axis=0), blocks.reshape(nb, du * nout) @ to_scores

        micro = []
        zte = np.zeros((du, nout))
        for zte_chunk, scores_chunk in ordered_map(chunk, with_offsets(data.chunks())):
            zte += zte_chunk  # in the chunks' order
            micro.append(scores_chunk)
        scores = np.vstack(micro) if micro else np.zeros((0, k))
        atr = np.einsum("jpd,dj->p", bs, zte)
        return _Residuals(resid, scores, atr, sigma)

    def _covariance(self, data: _Data, ident: Identifiability, res: _Residuals,
                    lag: int, rho: np.ndarray) -> _Covariance:
        """The covariance in kept scaled coordinates.

        White residuals (correlation length 1): the classical ``s² Σ⁻²``. Correlated ones:
        the batch-means sandwich when there are enough blocks (:data:`MIN_SANDWICH_BLOCKS`,
        :data:`SANDWICH_BLOCKS_PER_DIRECTION`), else the Newey–West sandwich of the
        micro-block scores (:func:`~.core.newey_west_meat`), corrected for the fit
        (:func:`~.core.newey_west_fit_correction`, from the micro-block Grams of
        :func:`_micro_grams`) and for the kernel (:func:`~.core.kernel_truncation_factor`).
        """
        n, nout = data.n_samples, data.model.n_outputs
        k = ident.rank
        rank_dof = max(n * nout - k, 1)
        inv_s = 1.0 / ident.singular_values[:k]
        scores = res.scores
        block = max(1, int(np.ceil(2 * lag / _MICRO)))  # in micro blocks
        n_blocks = scores.shape[0] // block
        enough = n_blocks >= max(MIN_SANDWICH_BLOCKS, SANDWICH_BLOCKS_PER_DIRECTION * k)
        if self.robust_covariance and enough and lag > 1:
            gb = scores[: n_blocks * block].reshape(n_blocks, block, k).sum(axis=1)
            if scores.shape[0] > n_blocks * block:
                gb = np.vstack([gb, scores[n_blocks * block :].sum(axis=0, keepdims=True)])
            meat = gb.T @ gb * (gb.shape[0] / max(gb.shape[0] - 1, 1)) * (n * nout / rank_dof)
            # (AᵀA)⁺ = V Σ⁻² Vᵀ in scaled coordinates; the scores are already in V coordinates
            cz_k = (inv_s[:, None] ** 2) * meat * (inv_s[None, :] ** 2)
            return _Covariance(0.5 * (cz_k + cz_k.T), "batch-means sandwich",
                               blocks=int(gb.shape[0]), block_samples=int(block * _MICRO))
        s2 = res.sum_squares / rank_dof
        if self.robust_covariance and lag > 1 and scores.shape[0] > 1:
            # too few blocks for batch means: the Newey–West sandwich of the micro-block
            # scores, bandwidth _NW_BANDWIDTH times the residuals' correlation length
            band = max(1, int(np.ceil(_NW_BANDWIDTH * lag / _MICRO)))
            nb = scores.shape[0]
            meat = newey_west_meat(scores, band)
            # the fit takes from the residual scores what the normal equations force to
            # zero: added back exactly from the micro-block Grams, or, on long logs (where it
            # is small), as for information spread evenly over the blocks
            if k and nb <= _MAX_GRAM_BLOCKS and res.sigma is not None:
                grams = _micro_grams(data, res.sigma, ident)
                meat = meat + newey_west_fit_correction(
                    scores, grams, ident.singular_values[:k] ** 2, meat, band)
            else:
                meat = meat * (nb / max(nb - band - 1, 1))
            # and the Bartlett kernel's truncation of the correlation is undone
            meat = meat * kernel_truncation_factor(rho, _MICRO * (band + 1))
            cz_k = (inv_s[:, None] ** 2) * meat * (inv_s[None, :] ** 2)
            # its variance inflation against the classical covariance, for the details
            factor = float(np.mean(np.diag(cz_k) / (s2 * inv_s**2))) if k else 1.0
            return _Covariance(0.5 * (cz_k + cz_k.T), "Newey-West sandwich",
                               variance_inflation=factor, block_samples=int(band * _MICRO))
        cz_k = s2 * np.diag(inv_s**2)
        return _Covariance(0.5 * (cz_k + cz_k.T), "classical", variance_inflation=1.0)

    def _rejudge(self, data: _Data, sol: _Solution, cov: _Covariance, atr: np.ndarray,
                 scales: _Scales) -> tuple[_Solution, _Covariance, float]:
        """Re-judge observability with the measured (possibly inflated) noise.

        A direction that the white-noise level called observable may be lost in the
        inflated noise; it is then dropped, and the solution and covariance restricted.
        """
        ident = sol.ident
        k, sv = ident.rank, ident.singular_values
        eff_noise = (float(np.sqrt(np.max(np.diag(cov.cov_z) * sv[:k] ** 2))) if k
                     else sol.noise)
        if eff_noise > sol.noise * (1.0 + _REJUDGE_TOLERANCE):
            ident2 = self._judge(data, sol.normal, scales, eff_noise)
            if ident2.rank < k:
                keep = ident2.rank
                theta = solve_observable(sol.normal, ident2)
                if sol.normal.qty is None:
                    theta = theta + observable_pinv_apply(ident2, atr)
                sol = replace(sol, ident=ident2, theta=theta)
                cov = replace(cov, cov_z=cov.cov_z[:keep, :keep])
        return sol, cov, eff_noise

    # -- the fit -------------------------------------------------------------------------
    def fit(self, problem: Problem) -> Estimate:
        """Estimate the parameters of ``problem``.

        The steps: one pass over the samples for the second moments of ``z`` (see
        :class:`_Data`), noise weights, the weighted fit (:meth:`_fit_weighted`), the weights
        again from the fit's own residuals when the first ones were wrong
        (:func:`~.core.residual_weights`), and the misfit check
        (:func:`~.core.misfit_warning`).

        Raises
        ------
        EstimationError
            With fewer measurements than parameters.
        """
        check_enough_data(problem)
        with one_blas_thread():  # products of 25 or so columns
            return self._fit_data(_problem_data(problem, self.chunk_size))

    def fit_stream(self, log: StreamedLog | Iterable[Recording], *, model: str | None = None,
                   offsets: bool = True) -> Estimate:
        """Estimate the parameters from a log read chunk by chunk (:func:`stream_log`).

        Parameters
        ----------
        log : StreamedLog or iterable of Recording
            The reduced stream, or the chunks themselves (then reduced with this estimator's
            ``chunk_size``).
        model : {'single', 'stacked', 'net'}, optional
        offsets : bool

        Returns
        -------
        Estimate
            That of :meth:`fit` on ``make_problem(whole, model=model, offsets=offsets,
            poses=False)`` to rounding (the same blocks, summed in the same order).

        Raises
        ------
        EstimationError
            An empty stream, fewer measurements than parameters, or bad chunks
            (:func:`stream_log`; give a :class:`StreamedLog` made with ``t=`` to fit a log
            without accelerations, or with a segment).
        """
        if not isinstance(log, StreamedLog):
            log = stream_log(log, chunk_size=self.chunk_size)
        if log.n_samples == 0:
            raise EstimationError(f"{log.source or 'stream'}: no sample to fit")
        data = log.data(model, offsets)
        m = data.model
        need = max(3, int(np.ceil(m.n_parameters / m.n_outputs)))
        if data.n_samples < need:
            raise EstimationError(
                f"{log.source}: {data.n_samples} sample(s) for {m.n_parameters} parameters; "
                f"expected at least {need} samples")
        with one_blas_thread():  # products of 25 or so columns
            return self._fit_data(data)

    def _fit_data(self, data: _Data) -> Estimate:
        model = data.model
        y_all = data.measurements(model)
        # a stacked fit is compared with the net fit of the same samples (_stacked_checks),
        # which is independent of it: started on a worker thread now that the measurements'
        # pass has made the net model's too, it runs beside this fit (whose passes take the
        # other workers)
        net = (background(self._fit_data, data.with_model(model.with_kind("net")))
               if model.kind == "stacked" else None)
        try:
            return self._fit_measured(data, y_all, net)
        except BaseException:
            if net is not None:  # no work left running behind a failed fit
                net.wait()
            raise

    def _fit_measured(self, data: _Data, y_all: np.ndarray,
                      net: Pending[Estimate] | None) -> Estimate:
        """:meth:`_fit_data` once the measurements ``y_all`` are made (``net``: the net fit
        that a stacked fit is compared with)."""
        model = data.model
        data_noise = noise_weights(y_all, "noise")
        sigma = data_noise if self.weighting == "noise" else noise_weights(y_all, "none")
        est = None
        passes = 0
        while self.weighting == "noise" and passes < MAX_REWEIGHTS:
            # the weights' decisions need only each fit's residual RMS and rank: on a long
            # log they come from the per-channel blocks (no pass), and only the weights
            # finally kept get the full fit with its residual pass
            light = self._light_fit(data, sigma)
            if light is None:
                est = self._fit_weighted(data, y_all, sigma)
                light = est.residual_rms, est.details.rank
            new = residual_weights(light[0], sigma, y_all,
                                   data.n_samples * model.n_outputs, light[1])
            if new is None:
                break
            sigma, est = new, None
            passes += 1
        if est is None:  # the last fit: its residuals may take the measurements' memory
            est = self._fit_weighted(data, y_all, sigma, spend=True)
        if passes:
            est = replace(est, details=replace(est.details, weighting="noise, from residuals",
                                               reweighted=passes))
        misfit = misfit_warning(est.residual_rms, data_noise, model.output_names)
        if misfit:
            est = replace(est, warnings=(*est.warnings, misfit))
        if net is not None:  # y_all is read no more: the internal wrench may take it
            est = self._stacked_checks(data, est, net, scratch=y_all.T)
        return est

    def _light_fit(self, data: _Data, sigma: np.ndarray) -> tuple[np.ndarray, int] | None:
        """Residual RMS per channel and rank of the fit with weights ``sigma``, without a pass.

        Notes
        -----
        ``Σ_k e_kj² = Σ y_j² − 2 θᵀ Σ Φ_jᵀ y_j + θᵀ (Σ Φ_jᵀ Φ_j) θ`` from the per-channel
        blocks; the rank is that of the judgement against the white-noise level (a direction
        that only the inflated noise drops changes the weights by a common factor
        ``1 + O(1/dof)``). Used on logs of at least :data:`_LIGHT_SAMPLES` samples and when
        no channel's residual is below ``1e-8`` of its measurement (the cancellation then
        costs at most about 1e-8 of its RMS); None otherwise.
        """
        if data.n_samples < _LIGHT_SAMPLES:
            return None
        normal = self._accumulate(data, sigma, self.solver)
        rough = rough_solution(normal)
        sol = self._solve(data, sigma, normal, _Scales(*data.scales(data.model, rough)), rough)
        g, r, yy = data.channel_blocks()
        th = sol.theta
        rss = yy - 2.0 * (r @ th) + np.einsum("p,jpq,q->j", th, g, th)
        if not np.all(rss > _LIGHT_CANCELLATION * yy):
            return None
        return np.sqrt(rss / data.n_samples), sol.ident.rank

    def _fit_weighted(self, data: _Data, y_all: np.ndarray, sigma: np.ndarray, *,
                      spend: bool = False) -> Estimate:
        """The weighted fit: the whitened normal equations (from the accumulated moments),
        physical scales, judgement and solve (:meth:`_solve`), the residual pass with one step
        of iterative refinement, the covariance (:meth:`_covariance`), and the re-judgement
        against the inflated noise (:meth:`_rejudge`).

        With ``spend``, the caller reads ``y_all`` no more: the residuals are written into its
        memory when its transpose has their layout (one channel per row), instead of into
        new pages (a series of the log's length per channel), whose first touch costs more
        than the pass that writes in them."""
        model = data.model
        noise_std = sigma if self.weighting == "noise" else channel_noise(y_all)
        out = _rows_buffer(y_all.T, (model.n_outputs, data.n_samples)) if spend else None
        normal = self._accumulate(data, sigma, self.solver)
        rough = rough_solution(normal)
        both = _Scales(*data.scales(model, rough))
        scales = both.solve
        sol = self._solve(data, sigma, normal, both, rough)
        res = self._residual_pass(data, sigma, sol, out=out)
        del y_all, out  # spent
        refinement = None
        if sol.normal.qty is None:
            delta = observable_pinv_apply(sol.ident, res.atr)
            sol = replace(sol, theta=sol.theta + delta)
            refinement = float(np.max(np.abs(delta / scales)))
        # the residuals' sums first: the correlation then centres and scales them in place
        mean_squares = _row_mean_squares(res.whitened)
        res = replace(res, sum_squares=float(np.vdot(res.whitened, res.whitened)))
        lag, rho = residual_correlation_length(res.whitened, channels_first=True,
                                               overwrite=True)
        cov = self._covariance(data, sol.ident, res, lag, rho)
        sol, cov, eff_noise = self._rejudge(data, sol, cov, res.atr, both)
        # the parameters and combinations are judged on the covariance actually reported
        ident = judge_parameters(sol.ident, cov.cov_z, model.parameter_names)
        k = ident.rank
        vk = ident.right_vectors[:, :k]
        full_cov = scales[:, None] * (vk @ cov.cov_z @ vk.T) * scales[None, :]
        sv_all = ident.singular_values
        details = BatchDetails(
            weighting=self.weighting, rank=k, threshold=self.threshold,
            solver=sol.normal.solver, refinement_step=refinement,
            residual_correlation_lag=lag, covariance=cov.kind,
            variance_inflation=cov.variance_inflation, blocks=cov.blocks,
            block_samples=cov.block_samples, effective_noise=eff_noise,
            condition_number=float(sv_all[0] / sv_all[k - 1]) if k else float("inf"),
            accelerations=("derived from the twist (Savitzky-Golay)" if data.derived
                           else None),
        )
        est = _masked_estimate(data, sol.theta, full_cov, ident, details,
                               residual_rms=np.sqrt(mean_squares) * sigma,
                               noise_std=noise_std)
        return replace(est, information=observable_information(scales, vk, cov.cov_z))

    def _stacked_checks(self, data: _Data, est: Estimate, net: Pending[Estimate],
                        scratch: np.ndarray | None = None) -> Estimate:
        """The internal-wrench check and the comparison with the net model (2.11).

        ``net``: the net fit of the same samples, started by :meth:`_fit_data`. ``scratch``:
        memory of the shape (channels, samples) that the internal wrench may be written into
        (:class:`_Maps`).
        """
        iw = data.internal_wrench(data.model, scratch=scratch)
        warnings = list(est.warnings) + list(iw.warnings)
        z, against = self._against_net(data, est, net.result())
        details = replace(est.details, internal_wrench_rms=iw.rms,
                          internal_wrench_noise=iw.noise, stacked_vs_net_max_z=z)
        return replace(est, warnings=tuple(warnings + against), details=details)

    def _against_net(self, data: _Data, est: Estimate, net: Estimate
                     ) -> tuple[float, list[str]]:
        """Compare a stacked estimate with the net model's ``net`` on the same samples.

        Notes
        -----
        Both models are consistent when there is no varying internal wrench; the net model is
        consistent in any case. A difference of the ten inertial parameters larger than
        :data:`STACKED_NET_Z` combined standard errors,
        ``|θ_s − θ_n| / √(σ_s² + σ_n²)``, is a bias of the stacked model (2.11), even when
        the internal wrench is too small to see sample by sample.

        The net model's rows are the sum of the sensors' rows moved to the reference frame
        sample by sample, and its measurements are whitened by the net wrench's own noise, so
        it is a fit of its own; but both are linear maps of the same ``z``, so the moments
        accumulated for the stacked fit serve the net fit too (only its residual pass reads
        the samples again). It is a net fit, so it runs no further comparison.
        """
        theta, cov = est.theta, est.covariance
        diff = np.abs(theta[:10] - net.theta[:10])
        spread = np.sqrt(np.diag(cov)[:10] + np.diag(net.covariance)[:10])
        with np.errstate(invalid="ignore", divide="ignore"):
            z = diff / spread
        z = np.where(np.isfinite(z), z, 0.0)
        worst = int(np.argmax(z))
        if z[worst] > STACKED_NET_Z:
            name = data.model.parameter_names[worst]
            return float(z[worst]), [
                f"the stacked and net estimates of {name} differ by {z[worst]:.1f} standard "
                "errors: an internal (squeezing) wrench biases the stacked model (2.11); use "
                "--model net"
            ]
        return float(z[worst]), []


def _runs(cols: np.ndarray) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """The runs of consecutive indices in the increasing ``cols``, as pairs of slice bounds:
    ``((a, b), (c, e))`` for ``out[:, a:b] = z[:, c:e]`` gathers ``z[:, cols]`` into ``out``."""
    if cols.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(cols) != 1) + 1
    starts = np.concatenate([[0], breaks]).astype(int)
    ends = np.concatenate([breaks, [cols.size]]).astype(int)
    return [((int(a), int(b)), (int(cols[a]), int(cols[b - 1]) + 1))
            for a, b in zip(starts, ends, strict=True)]


def _row_mean_squares(x: np.ndarray) -> np.ndarray:
    """``np.mean(x**2, axis=1)`` of a C-contiguous (r, n) array, a row at a time: the same
    numbers (the same pairwise sums), without the temporary of the whole array (57 MB for
    twelve channels of ten minutes at 1 kHz, whose pages cost more than the sums)."""
    return np.array([np.add.reduce(row * row) for row in x]) / x.shape[1]


def _masked_estimate(data: _Data, th_full: np.ndarray, full_cov: np.ndarray,
                     ident: Identifiability, details: BatchDetails, *, residual_rms: np.ndarray,
                     noise_std: np.ndarray) -> Estimate:
    """The :class:`Estimate`: NaN for the unobservable parameters, combinations evaluated."""
    model = data.model
    obs = ident.observable
    theta = np.where(obs, th_full, np.nan)
    cov = full_cov.copy()
    cov[~obs, :] = np.nan
    cov[:, ~obs] = np.nan
    combos = evaluate_combinations(ident.combinations, model.parameter_names, th_full,
                                   full_cov)
    return Estimate(
        method="batch",
        model=model,
        theta=theta,
        covariance=cov,
        observable=obs,
        combinations=tuple(combos),
        n_samples=data.n_samples,
        t_span=data.t_span,
        residual_rms=residual_rms,
        noise_std=noise_std,
        singular_values=ident.singular_values,
        warnings=tuple(data.warnings),
        details=details,
        theta_free=th_full.copy(),
    )


def _micro_grams(data: _Data, sigma: np.ndarray, ident: Identifiability) -> np.ndarray:
    """The Gram matrix ``G_b = Σ_{k∈b} (A_k S V_k)ᵀ (A_k S V_k)`` of every micro block.

    In the observable scaled coordinates of the scores (``Σ_b G_b = Σ_k²``), micro blocks as
    in :meth:`BatchLeastSquares._residual_pass` (each chunk padded to whole blocks). The rows
    ``A_kj S V_k = z_kᵀ T_j`` with the per-channel maps ``T_j = B_jᵀ S V_k / σ_j``.
    """
    b, _ = data.basis_maps()
    k, nout = ident.rank, b.shape[0]
    t = np.einsum("jpd,p,pk->djk", b / sigma[:, None, None], ident.scales,
                  ident.right_vectors[:, :k]).reshape(b.shape[2], nout * k)

    def chunk(z: np.ndarray) -> list[np.ndarray]:
        rows, d = z.shape
        nb = -(-rows // _MICRO)
        if nb * _MICRO > rows:
            z = np.vstack([z, np.zeros((nb * _MICRO - rows, d))])
        out = []
        for lo in range(0, nb, _GRAM_SUB_BLOCKS):  # bounded memory: sub × 8 × r × k floats
            hi = min(lo + _GRAM_SUB_BLOCKS, nb)
            u = (z[lo * _MICRO : hi * _MICRO] @ t).reshape(hi - lo, _MICRO * nout, k)
            out.append(np.matmul(u.transpose(0, 2, 1), u))
        return out

    out = [g for grams in ordered_map(chunk, data.chunks()) for g in grams]
    return np.concatenate(out) if out else np.zeros((0, k, k))
