"""Static pose-set logs: recognise the held poses and average the samples of each.

A calibration log that holds the load still in a few poses has thousands of samples but only a
few independent equations: the error of a pose (the robot's pose error, a cable, the sensor's
drift) is shared by all of its samples. Fitted sample by sample, 1,000 samples of a pose count
as 1,000 independent poses and the standard errors come out far too small; the per-axis noise
weights from third differences measure the jumps between poses, not the sensor noise. Averaged,
each pose is one sample whose error the residuals of the fit measure honestly.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import EstimationError
from ..types import Recording, SensorStream

__all__ = [
    "HELD_ANGULAR_SPEED",
    "HELD_LINEAR_SPEED",
    "POSE_ANGLE_TOLERANCE",
    "POSE_POSITION_TOLERANCE",
    "HELD_SHARE",
    "PoseSet",
    "find_poses",
    "average_poses",
]

#: A sample is held when every sensor turns slower than this (rad/s, 0.3°/s: the drift of a
#: position-controlled arm) …
HELD_ANGULAR_SPEED = 5e-3
#: … and moves slower than this (m/s).
HELD_LINEAR_SPEED = 1e-3
#: Consecutive held samples belong to the same pose while the reference sensor turns by less
#: than this (rad, 0.1°) …
POSE_ANGLE_TOLERANCE = np.deg2rad(0.1)
#: … and moves by less than this (m).
POSE_POSITION_TOLERANCE = 5e-4
#: A log is a pose set when at least this share of its samples is held (the rest, the moves
#: between poses, is dropped).
HELD_SHARE = 0.9


@dataclass(frozen=True)
class PoseSet:
    """The held poses of a log.

    Attributes
    ----------
    index : tuple of ndarray of int
        The samples of every pose, in time order.
    dropped : int
        Samples that belong to no pose (moves between poses).
    """

    index: tuple[np.ndarray, ...]
    dropped: int = 0

    @property
    def n_poses(self) -> int:
        return len(self.index)

    @property
    def counts(self) -> np.ndarray:
        return np.array([i.size for i in self.index])


def _held(recording: Recording) -> np.ndarray:
    held = np.ones(recording.n_samples, dtype=bool)
    for s in recording.sensors:
        # squared speeds against squared limits: no square root of every sample
        w, v = s.angular_velocity, s.linear_velocity
        held &= np.einsum("ti,ti->t", w, w) <= HELD_ANGULAR_SPEED**2
        held &= np.einsum("ti,ti->t", v, v) <= HELD_LINEAR_SPEED**2
    return held


def find_poses(recording: Recording, *, force: bool = False) -> PoseSet | None:
    """The held poses of ``recording``, or None when it is not a pose-set log.

    Parameters
    ----------
    recording : Recording
    force : bool
        The user says the log is a pose set (``--poses``): the held samples are grouped even
        when fewer than :data:`HELD_SHARE` of them are held.

    Returns
    -------
    PoseSet or None
        None unless at least two poses are found and (without ``force``) at least
        :data:`HELD_SHARE` of the samples are held.

    Notes
    -----
    A sample is held when every sensor's twist is below :data:`HELD_ANGULAR_SPEED` and
    :data:`HELD_LINEAR_SPEED` (a log without a twist has zeros there: every sample is held).
    Consecutive held samples form one pose while the reference sensor's pose changes from one
    sample to the next by less than :data:`POSE_ANGLE_TOLERANCE` and
    :data:`POSE_POSITION_TOLERANCE`, so a log of one row per pose (time stamps that move on,
    poses that jump) and a log of long holds are recognised alike.
    """
    n = recording.n_samples
    held = _held(recording)
    if n < 2 or (not force and held.mean() < HELD_SHARE):
        return None
    ref = recording.reference_stream
    step_angle = (ref.rotation[:-1].inv() * ref.rotation[1:]).magnitude()
    step_dist = np.linalg.norm(np.diff(ref.position, axis=0), axis=1)
    same = (step_angle <= POSE_ANGLE_TOLERANCE) & (step_dist <= POSE_POSITION_TOLERANCE)
    same &= held[:-1] & held[1:]
    # a pose starts at every held sample that does not continue the previous one
    starts = np.flatnonzero(held & ~np.r_[False, same])
    if starts.size < 2:
        return None
    ends = np.r_[starts[1:], n]
    poses = tuple(i[held[i]] for i in (np.arange(a, b) for a, b in zip(starts, ends,
                                                                           strict=True)))
    return PoseSet(poses, int(np.sum(~held)))


def _mean_stream(s: SensorStream, poses: PoseSet) -> SensorStream:
    # imported where used: io.csv loads scipy beside the parse
    from scipy.spatial.transform import Rotation

    idx = poses.index
    zeros = np.zeros((len(idx), 3))
    return SensorStream(
        name=s.name,
        force=np.array([s.force[i].mean(axis=0) for i in idx]),
        torque=np.array([s.torque[i].mean(axis=0) for i in idx]),
        position=np.array([s.position[i].mean(axis=0) for i in idx]),
        rotation=Rotation.concatenate([s.rotation[i].mean() for i in idx]),
        linear_velocity=zeros, angular_velocity=zeros.copy(),
        linear_acceleration=zeros.copy(), angular_acceleration=zeros.copy(),
    )


def average_poses(recording: Recording, poses: PoseSet) -> Recording:
    """The recording with one sample per pose: mean wrench and pose, zero twist.

    The time of a pose is the mean time of its samples; accelerations are set to zero (held),
    so that nothing is differentiated across the jumps between poses.

    Raises
    ------
    EstimationError
        When a pose holds no sample.
    """
    if any(i.size == 0 for i in poses.index):
        raise EstimationError(f"{recording.source}: a pose holds no sample")
    t = np.array([recording.t[i].mean() for i in poses.index])
    sensors = tuple(_mean_stream(s, poses) for s in recording.sensors)
    extras = {k: np.array([v[i].mean(axis=0) for i in poses.index])
              for k, v in recording.extras.items()
              if np.issubdtype(np.asarray(v).dtype, np.number)}
    return replace(recording, t=t, sensors=sensors, extras=extras)
