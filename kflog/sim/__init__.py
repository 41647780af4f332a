"""kflog's built-in robot: a pybullet Franka Panda world with the paper's four tasks.

Quick use::

    from kflog.sim import PandaTaskEnv, CameraConfig, expert_keyframes
    env = PandaTaskEnv("close-box-1", camera=CameraConfig(width=160, height=120))
    obs, info = env.reset(seed=0)
    poses, labels = expert_keyframes("close-box-1", np.random.default_rng(0))
    ex = env.execute(poses)
    assert ex.ground_truth[-1].success

Poses are (x, y, z, qx, qy, qz, qw) in the object frame; see ``docs/simulation.md``.
"""

from kflog.robot import Execution, Robot
from kflog.sim.camera import KINECT_V1, CameraConfig
from kflog.sim.env import EnvState, PandaTaskEnv
from kflog.sim.segmentation import SegmentationConfig, mask_iou, segment_object
from kflog.sim.tasks import TASK_NAMES, TASKS, TCP_OFFSET, TaskSpec, get_task
from kflog.sim.teachers import (
    PAPER_PERTURBATIONS,
    TEACHERS,
    expert_keyframes,
    naive_keyframes,
    perturb,
)

__all__ = [
    "KINECT_V1",
    "PAPER_PERTURBATIONS",
    "TASKS",
    "TASK_NAMES",
    "TCP_OFFSET",
    "TEACHERS",
    "CameraConfig",
    "EnvState",
    "Execution",
    "PandaTaskEnv",
    "Robot",
    "SegmentationConfig",
    "TaskSpec",
    "expert_keyframes",
    "get_task",
    "mask_iou",
    "naive_keyframes",
    "perturb",
    "segment_object",
]
