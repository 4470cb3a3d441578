"""The sensor's pose from a tree of transforms (``/tf`` and ``/tf_static``).

``robot_state_publisher`` publishes a robot link by link: each ``TransformStamped`` gives the
pose of a *child* frame in its *parent* frame, dynamic ones on ``/tf``, fixed ones (a sensor
mount) once on ``/tf_static``. With ``[frames] fixed = "base_link"`` and
``arm1 = "ft_sensor_link"`` the pose of ``ft_sensor_link`` in ``base_link`` is the product of
the links along the chain between them, each dynamic link interpolated at the wrench stamps
(slerp for the rotation, linear for the translation; never extrapolated; samples inside a
link's gap are dropped and the link named).

Notes
-----
A link ``parent → child`` is the pose ``(p, R)`` of the child frame in the parent frame, so a
point ``x`` in child axes is ``p + R x`` in parent axes. Along the chain
``fixed = f_0 → f_1 → … → f_n = sensor``,

.. math:: R = R_1 R_2 \\cdots R_n, \\qquad p = p_1 + R_1 p_2 + R_1 R_2 p_3 + \\dots

Each frame has one parent: a frame published with two parents, a loop, or a chain that does
not reach the fixed frame is an error that names the frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DataFormatError
from .align import interpolate, slerp, support_mask, timing_summary
from .common import quaternion_rotation
from .mcap_container import McapScan
from .messages import printable

if TYPE_CHECKING:  # imported where used: the MCAP reader loads scipy beside its scan
    from scipy.spatial.transform import Rotation

__all__ = ["TF_TOPICS", "TfLink", "tf_links", "tf_chain", "compose_chain",
           "static_wrench_transform", "tf_tree_summary"]

#: Dynamic and static transform topics.
TF_TOPICS = ("/tf", "/tf_static")
_TF_TYPES = ("tf2_msgs/TFMessage", "geometry_msgs/TransformStamped")


@dataclass(frozen=True)
class TfLink:
    """One link of the tree: the pose of ``child`` in ``parent`` over time.

    Attributes
    ----------
    parent, child : str
    static : bool
        From ``/tf_static``: one pose for the whole log (the last one published).
    stamp : ndarray of int64
        Stamps (ns), increasing, without repeats.
    position : ndarray, shape (N, 3)
    orientation : ndarray, shape (N, 4)
        Quaternions, scalar last.
    """

    parent: str
    child: str
    static: bool
    stamp: np.ndarray
    position: np.ndarray
    orientation: np.ndarray

    @property
    def name(self) -> str:
        return f"{self.parent} -> {self.child}"


def _decode_names(a: np.ndarray) -> list[str]:
    return [printable(x.decode("utf-8", "replace")) for x in a.tolist()]


def _topic_links(scan: McapScan, topic: str, use_log_time: bool) -> dict[tuple[str, str], dict]:
    ch = scan.channels.get(topic)
    if ch is None or ch.schema not in _TF_TYPES or not ch.fields:
        return {}
    f = ch.fields
    stamps = f["stamp"]
    if use_log_time or (stamps.size and np.all(stamps == 0)):
        stamps = f["log_time"] if "log_time" in f else ch.log_time
    parents, children = _decode_names(f["parent"]), _decode_names(f["child"])
    out: dict[tuple[str, str], dict] = {}
    for i, key in enumerate(zip(parents, children, strict=True)):
        out.setdefault(key, {"rows": []})["rows"].append(i)
    for d in out.values():
        rows = np.asarray(d["rows"])
        order = np.argsort(stamps[rows], kind="stable")
        rows = rows[order]
        st = stamps[rows]
        keep = np.concatenate([[True], np.diff(st) > 0])  # repeated stamps: the first
        rows = rows[keep]
        d.update(stamp=stamps[rows].astype(np.int64), position=f["position"][rows],
                 orientation=f["orientation"][rows])
    return out


def tf_links(src: str, scan: McapScan, use_log_time: bool = False) -> dict[str, TfLink]:
    """Every link of the log's ``/tf`` and ``/tf_static``, by child frame.

    Raises
    ------
    DataFormatError
        A frame with two parents (naming the frame and both parents).
    """
    links: dict[str, TfLink] = {}
    for topic in TF_TOPICS:
        static = topic == "/tf_static"
        for (parent, child), d in _topic_links(scan, topic, use_log_time).items():
            old = links.get(child)
            if old is not None and old.parent != parent:
                raise DataFormatError(
                    f"{src}: frame {child!r} has two parents in the tf tree, {old.parent!r} and "
                    f"{parent!r}; each frame must have one"
                )
            if old is not None:  # the same link on /tf and /tf_static: dynamic
                static = False
            links[child] = TfLink(parent=parent, child=child, static=static,
                                  stamp=d["stamp"], position=d["position"],
                                  orientation=d["orientation"])
    return links


def tf_chain(src: str, links: dict[str, TfLink], fixed: str, frame: str) -> list[TfLink]:
    """The links from ``fixed`` down to ``frame``.

    Raises
    ------
    DataFormatError
        ``frame`` is not in the tree, the chain loops, or it ends at a root other than
        ``fixed``; the message names the frames of the chain.
    """
    frames = sorted(set(links) | {link.parent for link in links.values()})
    if frame not in frames:
        raise DataFormatError(f"{src}: frame {frame!r} is not in the tf tree; frames: "
                              f"{', '.join(frames[:30]) or 'none'}")
    chain: list[TfLink] = []
    seen = [frame]
    while seen[-1] != fixed:
        link = links.get(seen[-1])
        if link is None:
            raise DataFormatError(
                f"{src}: no tf chain from {fixed!r} to {frame!r}: the chain "
                f"{' <- '.join(seen)} ends at {seen[-1]!r}, which has no parent (missing link)"
            )
        if link.parent in seen:
            raise DataFormatError(f"{src}: the tf tree has a loop: "
                                  f"{' <- '.join([*seen, link.parent])}")
        chain.append(link)
        seen.append(link.parent)
    return chain[::-1]


def compose_chain(src: str, chain: list[TfLink], stamp: np.ndarray, max_gap: float | None,
                  warnings: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pose of the chain's last frame in its first, at the stamps it supports.

    Parameters
    ----------
    src : str
    chain : list of TfLink
        From :func:`tf_chain`.
    stamp : ndarray of int64
        Query stamps (ns), e.g. the wrench stamps.
    max_gap : float, optional
        Gap limit (s) of the dynamic links; default 5 median periods of each.
    warnings : list of str
        Dropped query stamps are reported here, with the link that lacks them.

    Returns
    -------
    stamp : ndarray of int64
        The query stamps that every dynamic link covers.
    position : ndarray, shape (M, 3)
    orientation : ndarray, shape (M, 4)
        Scalar-last quaternions.

    Raises
    ------
    DataFormatError
        A link's quaternion is not unit, or no query stamp is covered.
    """
    origin = int(stamp[0]) if stamp.size else 0

    def secs(ns: np.ndarray) -> np.ndarray:
        return (ns - origin).astype(np.float64) * 1e-9

    q = secs(stamp)
    keep = np.ones(q.size, dtype=bool)
    for link in chain:
        if link.static:
            continue
        mask, _ = support_mask(secs(link.stamp), q, max_gap)
        if np.any(keep & ~mask):
            warnings.append(f"{src}: dropped {int(np.sum(keep & ~mask))} sample(s) outside the "
                            f"time span or inside a gap of tf link {link.name}")
        keep &= mask
    if not np.any(keep):
        raise DataFormatError(f"{src}: the tf links {', '.join(k.name for k in chain)} have no "
                              "common time span with the wrench")
    from scipy.spatial.transform import Rotation

    qk = q[keep]
    rot = Rotation.identity(qk.size)
    pos = np.zeros((qk.size, 3))
    for link in chain:
        r = quaternion_rotation(link.orientation, src, f"tf link {link.name} rotation")
        if link.static:
            r_k = Rotation.from_quat(np.repeat(r[-1].as_quat()[None, :], qk.size, axis=0))
            p_k = np.repeat(link.position[-1:], qk.size, axis=0)
        else:
            t = secs(link.stamp)
            r_k, p_k = slerp(t, r, qk), interpolate(t, link.position, qk)
        pos = pos + rot.apply(p_k)
        rot = rot * r_k
    return stamp[keep], pos, rot.as_quat()


def _static_pose(chain: list[TfLink]) -> tuple[np.ndarray, Rotation]:
    from scipy.spatial.transform import Rotation

    rot, pos = Rotation.identity(), np.zeros(3)
    for link in chain:
        pos = pos + rot.apply(link.position[-1])
        rot = rot * Rotation.from_quat(link.orientation[-1])
    return pos, rot


def static_wrench_transform(src: str, links: dict[str, TfLink], frame: str, sensor: str,
                            topic: str) -> tuple[np.ndarray, Rotation]:
    """Pose ``(p, R)`` of the wrench's ``frame`` in the ``sensor`` frame, from static links.

    A wrench ``(f, τ)`` measured in ``frame`` is, in ``sensor`` axes and about its origin,
    ``f' = R f`` and ``τ' = R τ + p × f'``.

    Raises
    ------
    DataFormatError
        The frames are not joined by a chain in the tree, or the chain has a dynamic link
        (then the wrench frame moves relative to the sensor frame, and the user must map the
        wrench's frame as the sensor frame).
    """
    for top, bottom, invert in ((sensor, frame, False), (frame, sensor, True)):
        try:
            chain = tf_chain(src, links, top, bottom)
        except DataFormatError:
            continue
        moving = [k.name for k in chain if not k.static]
        if moving:
            raise DataFormatError(
                f"{src}: the wrench of {topic} is in frame {frame!r}, joined to the sensor "
                f"frame {sensor!r} by the dynamic tf link(s) {', '.join(moving)}; map the "
                f"wrench's own frame as the sensor frame ([frames] ... = {frame!r})"
            )
        p, r = _static_pose(chain)
        return (-r.inv().apply(p), r.inv()) if invert else (p, r)
    raise DataFormatError(
        f"{src}: the wrench of {topic} is in frame {frame!r} (header.frame_id), which no chain "
        f"of tf links joins to the sensor frame {sensor!r}; map {frame!r} as the sensor frame "
        "or publish the static transform between them"
    )


def tf_tree_summary(links: dict[str, TfLink]) -> list[dict]:
    """One dict per link for ``inspect``: parent, child, kind, count, rate (dynamic links)."""
    out = []
    for link in sorted(links.values(), key=lambda k: (k.parent, k.child)):
        d = {"parent": link.parent, "child": link.child,
             "kind": "static" if link.static else "dynamic", "count": int(link.stamp.size)}
        if not link.static:
            d["rate_hz"] = timing_summary((link.stamp - link.stamp[0]) * 1e-9).get("rate_hz")
        out.append(d)
    return out
