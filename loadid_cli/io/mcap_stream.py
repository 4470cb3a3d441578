"""Streaming reader of long MCAP logs: the Recording of ``read_mcap``, window by window.

An hour of two arms at 1 kHz is about 14 million messages; as one :class:`Recording` it
needs several GB. :func:`stream_mcap` reads it in two passes over the chunks and never holds
more than a window of values:

1. *Plan.* The file is scanned once keeping only the stamps of each message (and checking
   its values: finite, below :data:`~loadid_cli.io.common.MAX_ABS_VALUE`, unit quaternions).
   The stamps alone decide everything that :func:`~loadid_cli.io.mcap.read_mcap` decides for
   the whole log: the topics of each arm, the sorting and the repeated stamps, the time
   origin, the gaps (whose default limit is a median over the whole stream), the base samples
   kept, the warnings and :attr:`Recording.streams`. The same functions make them
   (:func:`~loadid_cli.io.mcap.timed_roles`, :func:`~loadid_cli.io.assemble.plan_recording`).
2. *Windows.* Each ``iter()`` reads the file again; the decoded values of each stream wait
   in a buffer until a window of the time base (``window`` seconds) has every sample that
   brackets it, and then that window is resampled with the same functions as the whole log
   (:func:`~loadid_cli.io.assemble.plan_sensors`). Linear interpolation and slerp use only
   the two samples around each time, so the windows joined end to end are the Recording of
   ``read_mcap``: equal, except rotations at a sample that one path copies and the other
   renormalises (1 ulp).

Logs that need the whole of a stream at once are read whole and cut into the same windows,
with the same result (:attr:`McapStream.streamed` is False and
:attr:`McapStream.not_streamed` says why): poses from ``/tf`` (tf trees, URDF), a twist
differentiated from the pose (a Savitzky–Golay filter on the whole stream), ``/extras``
series, and values that the reader rejects or drops (NaN, inf, huge values, non-unit
quaternions: ``read_mcap`` gives its error or its ``--drop-nan`` result).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import DataFormatError, OptionError
from ..types import Recording
from .assemble import (
    RecordingPlan,
    TimedRole,
    fixed_frame,
    frames_table,
    plan_recording,
    plan_sensors,
    plan_series,
)
from .common import MAX_ABS_VALUE, QUATERNION_NORM_TOLERANCE
from .mapping import Mapping
from .mcap import mcap_role_topics, read_mcap, timed_roles, wanted_channel
from .mcap_container import ChannelData, McapScan, iter_parts, scan_mcap
from .urdf import urdf_config

__all__ = ["DEFAULT_WINDOW", "McapStream", "stream_mcap"]

#: Seconds of the time base in each window of :class:`McapStream`.
DEFAULT_WINDOW = 60.0

#: Message types whose messages are one sample each, decoded to fixed-size arrays.
_SAMPLE_TYPES = ("geometry_msgs/WrenchStamped", "geometry_msgs/PoseStamped",
                 "geometry_msgs/TwistStamped", "geometry_msgs/AccelStamped", "sensor_msgs/Imu")
_ROW = "_row"  # the index of each sample in the stream as scanned (before sorting)


def stream_mcap(path: str | Path, mapping: Mapping | None = None, reference: str | None = None,
                gravity: np.ndarray | None = None, drop_nan: bool = False,
                window: float = DEFAULT_WINDOW) -> McapStream:
    """Read an MCAP log as consecutive :class:`Recording` windows, in bounded memory.

    Parameters
    ----------
    path, mapping, reference, gravity, drop_nan
        As in :func:`~loadid_cli.io.mcap.read_mcap`.
    window : float
        Seconds of the time base per window (default :data:`DEFAULT_WINDOW`).

    Returns
    -------
    McapStream
        Re-iterable: each ``iter()`` reads the file again and yields the windows in time
        order. Joined end to end (``t`` and every :class:`SensorStream` field) they equal
        ``read_mcap(path, ...)`` (rotations to 1e-15). Each window has the log's sensors,
        reference, gravity, source and streams; the log's warnings are on the stream object
        (:attr:`McapStream.warnings`), not repeated on every window.

    Raises
    ------
    DataFormatError, MappingError, SyncError
        As :func:`~loadid_cli.io.mcap.read_mcap`, when the stream is made (the plan reads the
        whole file once).
    """
    return McapStream(path, mapping, reference, gravity, drop_nan, window)


@dataclass(frozen=True)
class _Role:
    """One ``(arm, role)`` of the plan."""

    key: tuple[str, str]
    topic: str
    rows: np.ndarray  # index in the scanned stream of each sample kept (sorted, no repeats)
    meta: dict


@dataclass
class _Buffer:
    """The values of one role that wait for their window, during one iteration."""

    parts: list  # (scanned index, values)
    done: np.ndarray  # scanned samples that no later window needs


class McapStream:
    """A log read window by window; see :func:`stream_mcap`.

    Attributes
    ----------
    source : str
    window : float
    warnings : tuple of str
        The warnings of ``read_mcap`` on the same file.
    streams : tuple of dict
        :attr:`Recording.streams` of ``read_mcap``.
    sensor_names : tuple of str
    reference : str
    gravity : ndarray
    t : ndarray
        The whole time base (what the windows' ``t`` join to).
    streamed : bool
        False when the log is read whole and cut (see the module notes).
    not_streamed : str or None
        Why not.
    """

    def __init__(self, path: str | Path, mapping: Mapping | None = None,
                 reference: str | None = None, gravity: np.ndarray | None = None,
                 drop_nan: bool = False, window: float = DEFAULT_WINDOW) -> None:
        if not (np.isfinite(window) and window > 0):
            raise OptionError(f"window must be a positive number of seconds, not {window!r}")
        self.path = Path(path)
        self.source = str(self.path)
        self.window = float(window)
        self._mapping = mapping or Mapping()
        self._whole: Recording | None = None
        self.not_streamed = self._plan(reference, gravity, drop_nan)
        if self.not_streamed is not None:
            self._whole = read_mcap(self.path, self._mapping, reference, gravity, drop_nan)
            rec = self._whole
            self.t, self.warnings, self.streams = rec.t, rec.warnings, rec.streams
            self.reference, self.gravity = rec.reference, rec.gravity
            self.sensor_names = rec.sensor_names
            self._edges = self._window_edges()
        self.streamed = self._whole is None

    # -- pass 1 ---------------------------------------------------------------------------------
    def _plan(self, reference: str | None, gravity: np.ndarray | None, drop_nan: bool
              ) -> str | None:
        """Scan the stamps and plan the windows; the reason when the log is not streamed."""
        src, mapping = self.source, self._mapping
        checks = _ValueChecks(keep_log=mapping.time_source == "log")
        self._stat = _file_stat(self.path)
        want = wanted_channel(mapping)
        scan = scan_mcap(self.path, want, sink=checks)
        reason = _not_streamable(scan, mapping, checks.bad,
                                 set() if checks.keep_log else checks.zero_stamps)
        if reason is not None:
            return reason
        for ch in scan.channels.values():
            if "stamp" in ch.fields:
                ch.fields[_ROW] = np.arange(ch.fields["stamp"].size, dtype=np.int32)
        data, warnings = timed_roles(src, scan, mapping, drop_nan)
        plan = plan_recording(src, data, mapping, reference, gravity, warnings)
        # the windows' series are made from the stamps kept by the roles (see _spans)
        self._plan_data = replace(plan, series=(), times=replace(plan.times, support={}))
        self.t = plan.times.t
        self.warnings, self.streams = plan.warnings, plan.streams
        self.reference, self.gravity = plan.reference, plan.gravity
        self.sensor_names = plan.arms
        self._want = {d.meta["topic"] for d in data.values()}
        self._decode_topic = want
        # where the samples of each channel sit in a topic's scanned stream
        self._offsets: dict[int, tuple[str, int]] = {}
        for topic in self._want:
            base = 0
            for cid in scan.channel_ids.get(topic, []):
                self._offsets[cid] = (topic, base)
                base += checks.counts.get(cid, 0)
        self._counts = {cid: checks.counts.get(cid, 0) for cid in self._offsets}
        self._roles = [_Role(key=k, topic=d.meta["topic"], rows=d.values[_ROW], meta=d.meta)
                       for k, d in data.items()]
        self._sizes = {topic: int(scan.channels[topic].fields[_ROW].size)
                       for topic in self._want}
        self._log_time = checks.keep_log
        # the windows and the samples each needs; the stamps themselves are read again with
        # the values (kept: 5 bytes per message, the row index and a flag)
        self._edges = self._window_edges()
        self._spans = self._bracket_spans(plan, data, self._edges)
        self._need = [self._needed(sp) for sp in self._spans]
        return None

    # -- the windows ----------------------------------------------------------------------------
    def _window_edges(self) -> np.ndarray:
        """Start index in :attr:`t` of each window, and its end."""
        t = self.t
        n = int(np.floor((t[-1] - t[0]) / self.window)) + 1
        edges = np.searchsorted(t, t[0] + self.window * np.arange(1, n))
        return np.unique(np.concatenate([[0], edges, [t.size]]))

    def __len__(self) -> int:
        """The number of windows."""
        return int(self._edges.size - 1)

    def __iter__(self) -> Iterator[Recording]:
        edges = self._edges
        if self._whole is not None:
            for a, b in zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True):
                yield _quiet(self._whole.take(slice(a, b)))
            return
        yield from self._windows(edges)

    def _windows(self, edges: np.ndarray) -> Iterator[Recording]:
        if _file_stat(self.path) != self._stat:
            raise DataFormatError(f"{self.source}: the file changed since it was opened")
        plan = self._plan_data
        t = self.t
        spans, need = self._spans, self._need
        buffers = {}
        for r in self._roles:
            done = np.ones(self._sizes[r.topic], dtype=bool)
            done[r.rows] = False  # the samples kept by the plan; repeats are never needed
            buffers[r.key] = _Buffer(parts=[], done=done)
        got = dict.fromkeys(self._offsets, 0)
        by_topic: dict[str, list[_Role]] = {}
        for r in self._roles:
            by_topic.setdefault(r.topic, []).append(r)
        want = self._decode_topic
        topics = self._want
        w = 0
        for info, times, part in iter_parts(self.path,
                                            lambda tp, sc: tp in topics and want(tp, sc)):
            if part is None or info.id not in self._offsets:
                continue
            topic, base = self._offsets[info.id]
            n = part["stamp"].size
            idx = base + got[info.id] + np.arange(n)
            got[info.id] += n
            values = {k: v for k, v in part.items() if k != "frame_id"}
            if self._log_time:
                values["stamp"] = times
            for r in by_topic[topic]:
                buf = buffers[r.key]
                keep = ~buf.done[idx]
                if np.any(keep):
                    buf.parts.append((idx[keep], {k: v[keep] for k, v in values.items()}))
            while w < len(spans) and all(got[c] >= k for c, k in need[w].items()):
                yield self._window(plan, buffers, t[edges[w]:edges[w + 1]], spans[w],
                                   spans[w + 1] if w + 1 < len(spans) else None)
                w += 1
        if got != self._counts or w < len(spans):
            raise DataFormatError(f"{self.source}: the file changed since it was opened")

    def _bracket_spans(self, plan: RecordingPlan, data: dict[tuple[str, str], TimedRole],
                       edges: np.ndarray) -> list[dict]:
        """Per window and role: the samples ``[lo, hi]`` that bracket the window's times.

        Interpolation at ``t`` uses the sample at or before it and the one after it, so a
        window ``[a, b]`` needs from the last sample at or before ``a`` to the first at or
        after ``b`` (see :func:`~loadid_cli.io.align.resample`).
        """
        first, last = self.t[edges[:-1]], self.t[edges[1:] - 1]
        spans: list[dict] = [{} for _ in first]
        for r in self._roles:
            secs = plan.alignment.secs(data[r.key].stamp)  # as the plan's series
            lo = np.maximum(np.searchsorted(secs, first, side="right") - 1, 0)
            hi = np.minimum(np.searchsorted(secs, last, side="left"), secs.size - 1)
            for w, (a, b) in enumerate(zip(lo.tolist(), hi.tolist(), strict=True)):
                spans[w][r.key] = (a, b)
        return spans

    def _needed(self, span: dict) -> dict[int, int]:
        """``channel id -> samples`` that must have been read before a window is built."""
        need: dict[int, int] = {}
        for r in self._roles:
            lo, hi = span[r.key]
            rows = r.rows[lo:hi + 1]
            for cid, (topic, base) in self._offsets.items():
                if topic != r.topic:
                    continue
                mine = rows[(rows >= base) & (rows < base + self._counts.get(cid, 0))]
                if mine.size:
                    need[cid] = max(need.get(cid, 0), int(mine.max()) - base + 1)
        return need

    def _window(self, plan: RecordingPlan, buffers: dict[tuple[str, str], _Buffer],
                t: np.ndarray, span: dict, nxt: dict | None) -> Recording:
        data = {}
        for r in self._roles:
            buf = buffers[r.key]
            lo, hi = span[r.key]
            want = r.rows[lo:hi + 1]
            idx = np.concatenate([p[0] for p in buf.parts])
            keys = buf.parts[0][1].keys()
            vals = {k: np.concatenate([p[1][k] for p in buf.parts]) for k in keys}
            order = np.argsort(idx, kind="stable")
            at = order[np.searchsorted(idx, want, sorter=order)]
            data[r.key] = TimedRole(stamp=vals["stamp"][at], meta=r.meta,
                                    values={k: v[at] for k, v in vals.items() if k != "stamp"})
            # what no later window needs leaves the buffer
            buf.done[r.rows[:nxt[r.key][0]] if nxt is not None else r.rows] = True
            keep = ~buf.done[idx]
            buf.parts = [(idx[keep], {k: v[keep] for k, v in vals.items()})]
        sensors = plan_sensors(plan, plan_series(plan, data), t, [])
        return Recording(t=t, sensors=sensors, reference=plan.reference, gravity=plan.gravity,
                         source=self.source, warnings=(), streams=plan.streams)


def _quiet(rec: Recording) -> Recording:
    """A window without the log's warnings (they are on the stream)."""
    return Recording(t=rec.t, sensors=rec.sensors, reference=rec.reference,
                     gravity=rec.gravity, source=rec.source, extras=rec.extras, warnings=(),
                     streams=rec.streams)


def _file_stat(path: Path) -> tuple[int, int]:
    try:
        st = os.stat(path)
    except OSError as err:
        raise DataFormatError(f"{path}: cannot be read ({err})") from err
    return st.st_size, st.st_mtime_ns


class _ValueChecks:
    """The plan's sink: keeps the stamps of one-sample messages, and notes the channels whose
    values ``read_mcap`` would reject or drop (then the log is read whole)."""

    def __init__(self, keep_log: bool) -> None:
        self.keep_log = keep_log  # else only the header stamps are kept, not the log times
        self.bad: set[int] = set()
        self.zero_stamps: set[int] = set()  # channels whose header stamps are all 0 so far
        self.counts: dict[int, int] = {}

    def __call__(self, info: ChannelData, times: np.ndarray, part: dict | None
                 ) -> tuple[np.ndarray, dict | None]:
        if part is None or info.schema not in _SAMPLE_TYPES:
            return times, part
        first = info.id not in self.counts
        self.counts[info.id] = self.counts.get(info.id, 0) + part["stamp"].size
        if first and not np.any(part["stamp"]):
            self.zero_stamps.add(info.id)  # read_mcap would take the log times instead
        elif info.id in self.zero_stamps and np.any(part["stamp"]):
            self.zero_stamps.discard(info.id)
        for v in part.values():
            if v.dtype.kind != "f":
                continue
            with np.errstate(invalid="ignore"):
                if not np.all(np.abs(v) <= MAX_ABS_VALUE):  # NaN fails too
                    self.bad.add(info.id)
        if info.schema == "geometry_msgs/PoseStamped":
            norm = np.linalg.norm(part["orientation"], axis=1)
            if np.any(np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE):
                self.bad.add(info.id)
        if self.keep_log:
            return times, {"stamp": times}
        return np.zeros(0, np.int64), {"stamp": part["stamp"]}


def _not_streamable(scan: McapScan, mapping: Mapping, bad: set[int], zero: set[int]
                    ) -> str | None:
    """Why the log must be read whole, or None."""
    if fixed_frame(mapping) is not None or urdf_config(mapping) is not None:
        return "its poses are composed from the tf tree or a URDF"
    for topic, ch in scan.channels.items():
        if topic.startswith("/extras/") and ch.schema == "std_msgs/Float64" and ch.fields:
            return "it has /extras series"
    try:
        roles = mcap_role_topics(scan.path, mapping, list(scan.channels), frames_table(mapping))
    except DataFormatError:
        return "read_mcap reports an error"
    for arm, r in roles.items():
        if "twist" not in r:
            return f"the twist of {arm} is differentiated from its pose"
        for topic in r.values():
            ch = scan.channels.get(topic)
            if ch is None or ch.schema not in _SAMPLE_TYPES or not ch.fields:
                return f"topic {topic} is not a stream of one-sample messages"
            ids = scan.channel_ids.get(topic, [])
            if any(cid in bad for cid in ids):
                return f"topic {topic} has values that read_mcap rejects or drops"
            if any(cid in zero for cid in ids):
                return f"topic {topic} has zero header stamps (its log times are used)"
    return None
