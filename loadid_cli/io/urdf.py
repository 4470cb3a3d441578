"""The sensor's pose and twist from ``/joint_states`` and the robot's URDF (forward kinematics).

With a mapping such as::

    [urdf]
    file = "robot.urdf"          # relative to the mapping file
    topic = "/joint_states"      # the default

    [frames]
    fixed = "base_link"          # the URDF's root link (or a link fixed to it)
    arm1 = "left_ft_sensor_link"

the pose of each sensor frame in the fixed frame and its twist (the velocity of its origin and
its angular velocity, world axes) are computed by pinocchio from the joint positions and
velocities, interpolated linearly at the wrench stamps (never extrapolated). Pinocchio is the
optional extra ``loadid[urdf]``. Joint states without velocities are differentiated (with a
warning). Only the joints that move the sensor frame need to be in the joint states.

Notes
-----
``getFrameVelocity(..., LOCAL_WORLD_ALIGNED)`` gives the spatial velocity of the frame
expressed at its origin in world axes, ``(ṗ, ω)``: loadid's twist convention.

References
----------
.. [1] J. Carpentier et al., "The Pinocchio C++ library", IEEE/SICE SII 2019.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataFormatError, MappingError
from ..frames import DerivativeSettings, derivative
from .align import interpolate, support_mask
from .mapping import Mapping
from .mcap_container import McapScan
from .messages import printable

__all__ = ["URDF_TOPIC", "UrdfConfig", "urdf_config", "joint_series", "UrdfKinematics"]

#: The default joint states topic.
URDF_TOPIC = "/joint_states"
_INSTALL = "pip install 'loadid[urdf]' (pinocchio, the `pin` package)"


@dataclass(frozen=True)
class UrdfConfig:
    """``[urdf]``: the URDF file and the joint states topic."""

    file: Path
    topic: str = URDF_TOPIC


def urdf_config(mapping: Mapping) -> UrdfConfig | None:
    """The mapping's ``[urdf]`` table, or None.

    Raises
    ------
    MappingError
        Not a table with ``file`` (and optionally ``topic``), or the file does not exist.
    """
    raw = mapping.raw.get("urdf")
    if raw is None:
        return None
    if not isinstance(raw, dict) or not isinstance(raw.get("file"), str) or \
            set(raw) - {"file", "topic"} or not isinstance(raw.get("topic", ""), str):
        raise MappingError(f"{mapping.source}: [urdf] takes file = \"robot.urdf\" and "
                           f"optionally topic = \"{URDF_TOPIC}\"")
    path = Path(raw["file"])
    if not path.is_absolute() and mapping.source != "<defaults>":
        path = Path(mapping.source).parent / path
    if not path.is_file():
        raise MappingError(f"{mapping.source}: [urdf] file {str(path)!r} not found")
    return UrdfConfig(file=path, topic=raw.get("topic", URDF_TOPIC))


def joint_series(src: str, scan: McapScan, topic: str
                 ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``joint -> (stamps ns, positions, velocities)`` from a ``sensor_msgs/JointState`` topic.

    Several publishers (one per arm) on one topic are fine: each joint is its own series.

    Raises
    ------
    DataFormatError
        The topic is missing, of another type, or has no messages.
    """
    ch = scan.channels.get(topic)
    if ch is None or ch.schema != "sensor_msgs/JointState" or not ch.fields:
        have = ", ".join(sorted(t for t, c in scan.channels.items()
                                if c.schema == "sensor_msgs/JointState")) or "none"
        raise DataFormatError(f"{src}: no sensor_msgs/JointState messages on {topic} "
                              f"(JointState topics: {have})")
    f = ch.fields
    stamps = f["stamp"]
    if stamps.size and np.all(stamps == 0):
        stamps = f["log_time"]
    out = {}
    names = np.array([printable(n.decode("utf-8", "replace")) for n in f["joint"].tolist()])
    for name in np.unique(names).tolist():
        rows = np.flatnonzero(names == name)
        order = rows[np.argsort(stamps[rows], kind="stable")]
        st = stamps[order]
        keep = np.concatenate([[True], np.diff(st) > 0])
        order = order[keep]
        out[name] = (stamps[order].astype(np.int64), f["position"][order], f["velocity"][order])
    return out


def _pinocchio() -> Any:
    try:
        import pinocchio
    except ImportError as err:
        raise DataFormatError(f"poses from joint states and a URDF need {_INSTALL}") from err
    return pinocchio


class UrdfKinematics:
    """Forward kinematics of one URDF, evaluated from joint-state series.

    Raises
    ------
    DataFormatError
        The URDF cannot be parsed, or pinocchio is missing.
    """

    def __init__(self, path: Path) -> None:
        self.pin = _pinocchio()
        self.path = path
        try:
            self.model = self.pin.buildModelFromXML(path.read_text())
        except (ValueError, RuntimeError, OSError) as err:
            raise DataFormatError(f"{path}: not a URDF that pinocchio can read "
                                  f"({' '.join(str(err).split())})") from err
        self.data = self.model.createData()

    def _frame(self, name: str) -> int:
        if not self.model.existFrame(name):
            names = sorted({f.name for f in self.model.frames})
            raise DataFormatError(f"{self.path}: no link or frame {name!r}; frames: "
                                  f"{', '.join(names[:30])}")
        return self.model.getFrameId(name)

    def _chain_joints(self, fid: int) -> list[int]:
        """The joints that move frame ``fid`` (from the root), without the universe."""
        joint = self.model.frames[fid].parentJoint
        return [j for j in self.model.supports[joint].tolist() if j != 0]

    def sensor_motion(self, src: str, joints: dict, sensor: str, fixed: str | None,
                      stamp: np.ndarray, settings: DerivativeSettings, warnings: list[str]
                      ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Pose and twist of ``sensor`` at the ``stamp`` (ns) that the joint states cover.

        Returns
        -------
        stamp : ndarray of int64
        values : dict
            ``position`` (M, 3), ``orientation`` (M, 4) scalar last, ``linear`` and
            ``angular`` (M, 3), world (fixed-frame) axes.

        Raises
        ------
        DataFormatError
            A missing frame or joint, a fixed frame that moves, an unsupported joint type, or
            no common time span.
        """
        pin, model, data = self.pin, self.model, self.data
        fid = self._frame(sensor)
        if fixed is not None and self._chain_joints(self._frame(fixed)):
            raise DataFormatError(f"{self.path}: the fixed frame {fixed!r} moves with joints; "
                                  "expected the URDF's root link or a link fixed to it")
        chain = self._chain_joints(fid)
        origin = int(stamp[0])
        q_t = (stamp - origin) * 1e-9
        keep = np.ones(stamp.size, bool)
        series = {}
        for j in chain:
            name = model.names[j]
            if name not in joints:
                raise DataFormatError(f"{src}: joint {name!r} of {self.path.name} (it moves "
                                      f"{sensor!r}) is not in the joint states; joints there: "
                                      f"{', '.join(sorted(joints)[:30]) or 'none'}")
            st, pos, vel = joints[name]
            t = (st - origin) * 1e-9
            mask, _ = support_mask(t, q_t)
            if np.any(keep & ~mask):
                warnings.append(f"{src}: dropped {int(np.sum(keep & ~mask))} sample(s) outside "
                                f"the time span or inside a gap of joint {name!r}")
            keep &= mask
            if np.any(~np.isfinite(vel)):
                vel = derivative(t, pos[:, None], settings)[:, 0]
                warnings.append(f"{src}: joint {name!r} has no velocities; differentiated its "
                                "positions")
            series[j] = (t, pos, vel)
        if not np.any(keep):
            raise DataFormatError(f"{src}: the joint states have no common time span with the "
                                  "wrench")
        tq = q_t[keep]
        q = np.tile(pin.neutral(model), (tq.size, 1))
        v = np.zeros((tq.size, model.nv))
        for j, (t, pos, vel) in series.items():
            jm = model.joints[j]
            p_j, v_j = interpolate(t, pos, tq), interpolate(t, vel, tq)
            if jm.nq == 1 and jm.nv == 1:
                q[:, jm.idx_q] = p_j
            elif jm.nq == 2 and jm.nv == 1:  # continuous joint: (cos θ, sin θ)
                q[:, jm.idx_q], q[:, jm.idx_q + 1] = np.cos(p_j), np.sin(p_j)
            else:
                raise DataFormatError(f"{self.path}: joint {model.names[j]!r} has "
                                      f"{jm.nq} coordinates; loadid reads 1-DoF joints")
            v[:, jm.idx_v] = v_j
        pos, rot, lin, ang = (np.zeros((tq.size, 3)), np.zeros((tq.size, 3, 3)),
                              np.zeros((tq.size, 3)), np.zeros((tq.size, 3)))
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for k in range(tq.size):
            pin.forwardKinematics(model, data, q[k], v[k])
            pin.updateFramePlacements(model, data)
            m = data.oMf[fid]
            pos[k], rot[k] = m.translation, m.rotation
            vel = pin.getFrameVelocity(model, data, fid, frame)
            lin[k], ang[k] = vel.linear, vel.angular
        if fixed is not None:
            # the fixed frame does not move: re-express in its axes, about its origin
            b = data.oMf[self._frame(fixed)]
            r_b, p_b = b.rotation, b.translation
            pos = (pos - p_b) @ r_b
            rot = np.einsum("ji,kjl->kil", r_b, rot)
            lin, ang = lin @ r_b, ang @ r_b
        from scipy.spatial.transform import Rotation

        return stamp[keep], {"position": pos, "orientation": Rotation.from_matrix(rot).as_quat(),
                             "linear": lin, "angular": ang}
