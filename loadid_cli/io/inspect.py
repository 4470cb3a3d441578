"""The library side of ``loadid inspect``: what streams a log holds, before a ``--map`` exists.

Stream dictionaries
-------------------
:attr:`Recording.streams <loadid_cli.types.Recording.streams>` and :class:`Inspection`
``.streams`` hold one plain dict per stream with these keys (missing keys mean "not known"):

``name``
    The stream: a role ``arm1.wrench`` for a read recording, else the topic or column group.
``topic``
    The MCAP topic, CSV column prefix or file name.
``type``
    Message type (``geometry_msgs/WrenchStamped``) or ``csv columns``.
``count``
    Number of samples (messages).
``rate_hz``
    1 / median sample period.
``jitter_s``
    Standard deviation of the sample periods, gaps left out (s).
``t_start``, ``t_end``, ``duration_s``
    Time span (s, in the recording's time scale).
``gaps``
    List of ``[start, end]`` (s) intervals longer than the gap limit (see
    :mod:`loadid_cli.io.align`); ``n_gaps`` their number.
``arm``, ``role``
    For streams read into a recording.
``encoding``
    MCAP message encoding (``cdr``, ``json``), in ``inspect``.
``clock``
    ``header`` or ``log``: which stamps the timing figures use, in ``inspect`` of MCAP
    (header stamps when the type has them and they are not all zero).
``child_frames``
    For ``/tf``-like topics in ``inspect``: the child frame names seen.
``time_origin_ns``
    The shift subtracted from wall-clock stamps (0 when none).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .align import find_gaps
from .mapping import Mapping, load_mapping

__all__ = ["Inspection", "timing_summary", "inspect_log", "format_inspection"]


def timing_summary(t: np.ndarray, max_gap: float | None = None) -> dict[str, Any]:
    """``count``, ``rate_hz``, ``jitter_s``, time span and ``gaps`` of the times ``t`` (s).

    Notes
    -----
    The rate is the inverse of the median period, which one missing sample does not move;
    the jitter is the standard deviation of the periods once the gaps are removed.
    """
    t = np.asarray(t, dtype=float)
    out: dict[str, Any] = {"count": int(t.size)}
    if t.size == 0:
        return out
    out.update(t_start=float(t[0]), t_end=float(t[-1]), duration_s=float(t[-1] - t[0]))
    if t.size < 2:
        out.update(rate_hz=None, jitter_s=None, gaps=[], n_gaps=0)
        return out
    d = np.diff(t)
    med = float(np.median(d))
    gaps = find_gaps(t, max_gap)
    limit = 5.0 * med if max_gap is None else max_gap
    inner = d[d <= limit]
    out.update(
        rate_hz=(1.0 / med) if med > 0 else None,
        jitter_s=float(np.std(inner)) if inner.size else None,
        gaps=[[float(a), float(b)] for a, b in gaps],
        n_gaps=int(gaps.shape[0]),
    )
    return out


@dataclass(frozen=True)
class Inspection:
    """What ``loadid inspect`` reports.

    Attributes
    ----------
    source : str
    format : str
        ``mcap``, ``csv``, ``plotjuggler csv`` or ``ros2 echo csv folder``.
    streams : tuple of dict
        See the module docstring for the keys.
    arms : tuple of str
        The arms detected from the default names (or the mapping).
    messages : int
        Messages (rows) in the file.
    warnings : tuple of str
        Damage, and why a recording could not be built, if it could not.
    """

    source: str
    format: str
    streams: tuple[dict, ...]
    arms: tuple[str, ...]
    messages: int
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (the output of ``loadid inspect --json``)."""
        return {"source": self.source, "format": self.format, "arms": list(self.arms),
                "messages": self.messages, "streams": [dict(s) for s in self.streams],
                "warnings": list(self.warnings)}


def _inspect_mcap(path: Path, mapping: Mapping) -> Inspection:
    from .mcap import default_arms, scan_mcap

    scan = scan_mcap(path)
    streams = []
    stamps_first = []
    for topic in sorted(scan.channels):
        ch = scan.channels[topic]
        f = ch.fields
        if mapping.time_source == "header" and "stamp" in f and f["stamp"].size and \
                np.any(f["stamp"] != 0):
            ns = np.sort(f["stamp"])
            if "child" in f:  # /tf: one stream per child frame would be long; use log time
                ns = ch.log_time
            clock = "header"
        else:
            ns = ch.log_time
            clock = "log"
        stamps_first.append(int(ns[0]) if ns.size else 0)
        streams.append((topic, ch, ns, clock))
    origin = min(stamps_first) if stamps_first else 0
    origin = origin if origin >= 10**15 else 0
    out = []
    for topic, ch, ns, clock in streams:
        d = {"name": topic, "topic": topic, "type": ch.schema or "unknown",
             "encoding": ch.encoding, "clock": clock}
        d.update(timing_summary((np.sort(ns) - origin) * 1e-9))
        d["count"] = int(ch.count)
        if "child" in ch.fields:
            d["child_frames"] = sorted({c.decode("utf-8", "replace")
                                        for c in np.unique(ch.fields["child"]).tolist()})
        d["time_origin_ns"] = int(origin)
        out.append(d)
    arms = [a for a in mapping.topics] if mapping.topics else default_arms(list(scan.channels))
    arms = sorted({a.rsplit(".", 1)[0] for a in arms}) if mapping.topics else arms
    return Inspection(source=str(path), format="mcap", streams=tuple(out), arms=tuple(arms),
                      messages=scan.messages, warnings=tuple(scan.warnings))


def inspect_log(path: str | Path, mapping: Mapping | str | Path | None = None) -> Inspection:
    """List the streams of a log: topic or column group, type, count, rate, span, gaps, arms.

    Parameters
    ----------
    path : str or Path
        An MCAP file, a CSV log (canonical or PlotJuggler), or a folder of
        ``ros2 topic echo --csv`` files.
    mapping : Mapping or path, optional

    Returns
    -------
    Inspection

    Raises
    ------
    DataFormatError
        The file cannot be read at all (for MCAP: not MCAP). A CSV log that reads but cannot
        become a recording is described with the reason in the warnings.
    """
    from . import MCAP_MAGIC, load

    path = Path(path)
    if not isinstance(mapping, Mapping):
        mapping = load_mapping(mapping)
    if path.is_file():
        with open(path, "rb") as fh:
            if fh.read(len(MCAP_MAGIC)) == MCAP_MAGIC:
                return _inspect_mcap(path, mapping)
    from .ros_csv import inspect_csv

    try:
        return inspect_csv(path, mapping)
    except NotImplementedError:
        pass
    rec = load(path, mapping)
    streams = []
    for s in rec.streams:
        d = dict(s)
        if "rate_hz" not in d:
            d.update(timing_summary(rec.t))
        streams.append(d)
    return Inspection(source=str(path), format="csv", streams=tuple(streams),
                      arms=rec.sensor_names, messages=rec.n_samples, warnings=rec.warnings)


def format_inspection(ins: Inspection) -> str:
    """The readable table that ``loadid inspect`` prints."""
    lines = [f"{ins.source}: {ins.format}, {ins.messages} messages"]
    rows = [("stream", "type", "count", "rate Hz", "jitter ms", "span s", "gaps")]
    for s in ins.streams:
        rate = s.get("rate_hz")
        jit = s.get("jitter_s")
        span = (f"{s['t_start']:.3f}–{s['t_end']:.3f}" if "t_start" in s else "-")
        rows.append((
            str(s.get("name")), str(s.get("type", "")), str(s.get("count", "")),
            f"{rate:.1f}" if rate else "-", f"{1e3 * jit:.3f}" if jit is not None else "-",
            span, str(s.get("n_gaps", 0)),
        ))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))
    for s in ins.streams:
        if s.get("child_frames"):
            lines.append(f"  {s['name']} child frames: {', '.join(s['child_frames'][:20])}")
    lines.append(f"arms: {', '.join(ins.arms) if ins.arms else 'none detected'}")
    for w in ins.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)
