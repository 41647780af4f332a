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

from kflog._lazy import lazy_getattr

# Imported lazily (PEP 562): ``kflog --help`` and ``kflog.sim.tasks`` users do not pay
# for pybullet and open3d until they use the simulation.
_WHERE = {
    "Execution": "kflog.robot", "Robot": "kflog.robot",
    "KINECT_V1": "kflog.sim.camera", "CameraConfig": "kflog.sim.camera",
    "learning_camera": "kflog.sim.camera",
    "EnvState": "kflog.sim.env", "PandaTaskEnv": "kflog.sim.env",
    "SegmentationConfig": "kflog.sim.segmentation", "mask_iou": "kflog.sim.segmentation",
    "segment_object": "kflog.sim.segmentation",
    "TASK_NAMES": "kflog.sim.tasks", "TASKS": "kflog.sim.tasks",
    "TCP_OFFSET": "kflog.sim.tasks", "TaskSpec": "kflog.sim.tasks",
    "get_task": "kflog.sim.tasks",
    "PAPER_PERTURBATIONS": "kflog.sim.teachers", "TEACHERS": "kflog.sim.teachers",
    "expert_keyframes": "kflog.sim.teachers", "naive_keyframes": "kflog.sim.teachers",
    "perturb": "kflog.sim.teachers",
}

__getattr__ = lazy_getattr(__name__, _WHERE)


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
    "learning_camera",
    "mask_iou",
    "naive_keyframes",
    "perturb",
    "segment_object",
]
