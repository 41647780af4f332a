"""A robot for ``kflog improve --robot scene_reset_robot:ResetOnlyPanda`` in the tests.

It is the simulated Panda seen as a real arm would be: it moves, reports its tool pose,
gives the object cloud and can have its scene reset, but it cannot save or restore a
state, so the repair must run with ``--reset replay``.
"""

from __future__ import annotations

import numpy as np

from kflog.robot import Execution
from kflog.sim import PandaTaskEnv, learning_camera


class ResetOnlyPanda:
    """:class:`kflog.robot.ResettableRobot` around the simulation, without snapshots."""

    name = "reset_only_panda"

    def __init__(self, task: str) -> None:
        self._env = PandaTaskEnv(task, camera=learning_camera())
        self.task = self._env.task
        self.resets = 0

    def execute(self, poses: np.ndarray, *, capture_clouds: bool = True,
                capture_keyframe_clouds: bool = True) -> Execution:
        return self._env.execute(poses, capture_clouds=capture_clouds,
                                 capture_keyframe_clouds=capture_keyframe_clouds)

    def ee_pose(self) -> np.ndarray:
        return self._env.ee_pose()

    def object_cloud(self) -> np.ndarray:
        return self._env.object_cloud()

    def reset(self, *, seed: int | None = None) -> None:
        self.resets += 1
        self._env.reset(seed=seed)

    def close(self) -> None:
        self._env.close()


class NotARobot:
    """Has no ``reset``: refused by ``--robot``."""

    def __init__(self, task: str) -> None:
        self.task = task

    def execute(self, poses, **kw):  # noqa: ANN001, ANN003 - deliberately incomplete
        raise AssertionError("never called")
