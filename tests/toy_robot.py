"""A deterministic kinematic robot with snapshots, for tests of the runner's logic.

The simulator keeps a little history between executions (pybullet warm-starts its motor
solver), so two runs of the same rollout from the same snapshot differ by ~1e-6 m when
other executions ran in between. This robot has none: the tool moves in straight lines,
and the object (a block of points) follows the tool's x and is pushed down wherever the
tool goes below its top. Same state, same commands: same samples, bit for bit.
"""

from __future__ import annotations

import numpy as np

from kflog.robot import Execution

_HOME = np.array([0.0, 0.0, 0.4, 1.0, 0.0, 0.0, 0.0])
_SAMPLES_PER_POSE = 6


class ToyRobot:
    """:class:`kflog.robot.SnapshotRobot` with no physics and no memory."""

    name = "toy_robot"

    def __init__(self) -> None:
        self.pose = _HOME.copy()
        self.top = 0.2
        self.shift = 0.0
        self.clock = 0

    def reset(self, *, seed: int | None = None) -> None:
        rng = np.random.default_rng(seed)
        self.pose = _HOME.copy()
        self.top = 0.2 + float(rng.uniform(-0.005, 0.005))
        self.shift = 0.0

    def snapshot(self) -> tuple[np.ndarray, float, float]:
        return self.pose.copy(), self.top, self.shift

    def restore(self, state: tuple[np.ndarray, float, float]) -> None:
        self.pose, self.top, self.shift = state[0].copy(), float(state[1]), float(state[2])

    def ee_pose(self) -> np.ndarray:
        return self.pose.copy()

    def object_cloud(self) -> np.ndarray:
        g = np.linspace(-0.1, 0.1, 8)
        x, y = np.meshgrid(g, g)
        top = np.stack([x.ravel(), y.ravel(), np.full(x.size, self.top)], axis=1)
        side = np.stack([x.ravel(), np.full(x.size, -0.1), (y.ravel() + 0.1) * self.top], axis=1)
        cloud = np.concatenate([top, side])
        cloud[:, 0] += self.shift
        return cloud.astype(np.float32)

    def execute(self, poses: np.ndarray, *, capture_clouds: bool = True,
                capture_keyframe_clouds: bool = True) -> Execution:
        poses = np.asarray(poses, dtype=float).reshape(-1, 7)
        t, ee, clouds, kf, kf_clouds = [], [], [], [], []

        def sample() -> None:
            self.clock += 100_000_000
            t.append(self.clock)
            ee.append(self.pose.copy())
            clouds.append(self.object_cloud() if capture_clouds else np.zeros((0, 3), "f4"))

        sample()
        for goal in poses:
            start = self.pose.copy()
            for s in np.linspace(0.0, 1.0, _SAMPLES_PER_POSE + 1)[1:]:
                self.pose = start + s * (goal - start)
                self.pose[3:] /= np.linalg.norm(self.pose[3:])
                self.top = max(0.0, min(self.top, self.pose[2]))  # pressed down
                self.shift = 0.5 * float(self.pose[0])  # dragged along
                sample()
            kf.append(len(t) - 1)
            if capture_keyframe_clouds:
                kf_clouds.append(self.object_cloud())
        return Execution(t_ns=np.asarray(t, dtype=np.int64), ee_pose=np.asarray(ee),
                         clouds=clouds, ground_truth=[],
                         keyframe_sample=np.asarray(kf, dtype=np.int64),
                         keyframe_clouds=kf_clouds,
                         keyframe_ee_pose=np.asarray(ee)[kf].reshape(-1, 7), commanded=poses)
