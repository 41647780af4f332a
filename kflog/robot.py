"""The robot side of kflog: a small protocol any arm can implement.

kflog needs three things from a robot: move the tool through a sequence of poses
(straight segments, position linear and orientation slerp), report the tool pose, and
give the segmented point cloud of the object of interest. Every pose is an array
``(x, y, z, qx, qy, qz, qw)`` in the OBJECT frame (metres, unit quaternion); clouds are
float32 arrays of shape (n, 3) in the object frame; times are integer nanoseconds since
the session started. The simulation (:class:`kflog.sim.PandaTaskEnv`) is the built-in
implementation; a real arm plugs in by implementing :class:`Robot`. Every skill
execution goes through :mod:`kflog.execution`, which needs nothing else from a robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from schemas import ObjectGroundTruth


@dataclass
class Execution:
    """What the robot observed while moving through keyframe poses (sampled at 10 Hz).

    Attributes
    ----------
    t_ns : array of shape (n,), int64
        Time of each sample (ns since the session started; monotonic).
    ee_pose : array of shape (n, 7)
        Measured tool pose in the object frame.
    clouds : list of arrays of shape (n_i, 3), float32
        Object cloud at each sample (empty list when clouds were not captured).
    ground_truth : list of ObjectGroundTruth
        Simulator ground truth at each sample (empty on a real robot).
    keyframe_sample : array of shape (K,), int64
        Index of the sample at which each commanded pose was reached.
    keyframe_clouds : list of arrays of shape (n_k, 3), float32
        Object cloud at each keyframe instant (K entries, or empty when not captured).
    keyframe_ee_pose : array of shape (K, 7)
        Measured tool pose at each keyframe instant.
    commanded : array of shape (K, 7)
        The commanded keyframe poses.
    """

    t_ns: np.ndarray
    ee_pose: np.ndarray
    clouds: list[np.ndarray]
    ground_truth: list[ObjectGroundTruth]
    keyframe_sample: np.ndarray
    keyframe_clouds: list[np.ndarray]
    keyframe_ee_pose: np.ndarray
    commanded: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def keyframe_ground_truth(self) -> list[ObjectGroundTruth]:
        """Ground truth at each keyframe instant (empty without ground truth)."""
        if not self.ground_truth:
            return []
        return [self.ground_truth[int(i)] for i in self.keyframe_sample]

    @property
    def final_ground_truth(self) -> ObjectGroundTruth | None:
        """Ground truth at the last sample, or None."""
        return self.ground_truth[-1] if self.ground_truth else None


@runtime_checkable
class Robot(Protocol):
    """What kflog needs from a robot (simulated or real)."""

    def execute(self, poses: np.ndarray, *, capture_clouds: bool = True,
                capture_keyframe_clouds: bool = True) -> Execution:
        """Move through ``poses`` (K, 7) (object frame) from the current pose; block until done.

        Each segment starts from the pose the tool is at (not the previous commanded
        pose). ``capture_clouds``: the object cloud at every sample;
        ``capture_keyframe_clouds``: at each keyframe instant.
        """
        ...

    def ee_pose(self) -> np.ndarray:
        """Current tool pose (7,) in the object frame."""
        ...

    def object_cloud(self) -> np.ndarray:
        """Segmented object cloud (n, 3) float32 in the object frame, now."""
        ...
