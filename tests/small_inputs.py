"""Small real input files for command-line tests: demonstration logs, a skill, a bag.

Each is written to the given folder with kflog's own writers (no mocks): a demonstration
log takes milliseconds, the skill is the one stored in ``tests/data``, a bag is a
40 x 30 simulated demonstration exported with ``kflog export ros2`` (a few seconds:
make it once per module).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import schemas as s
from kflog.constants import Topic
from kflog.log import LogWriter

DATA = Path(__file__).parent / "data"
#: The stored skill's task (an open-box-2 skill learned by kflog learn).
SKILL_TASK = "open-box-2"


def _cloud(angle: float, rng: np.random.Generator) -> np.ndarray:
    body = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.1], (150, 3))
    u, v = rng.uniform(0, 0.2, 100), rng.uniform(-0.1, 0.1, 100)
    lid = np.stack([0.1 - u * np.cos(angle), v, 0.1 + u * np.sin(angle)], axis=1)
    return np.concatenate([body, lid]).astype(np.float32)


def write_demo(path: Path, seed: int) -> Path:
    """A small demonstration log of close-box-1: 4 keyframes with clouds and poses."""
    rng = np.random.default_rng(seed)
    session = s.SessionInfo(task="close-box-1", object_name="box", teacher="expert",
                            software_version="test", seed=seed)
    base = np.array([[0.2, 0, 0.35], [0.05, 0, 0.3], [-0.02, 0, 0.22], [-0.05, 0, 0.13]])
    with LogWriter(path, session=session, threaded=False, fsync=False) as w:
        for i, (p, a) in enumerate(zip(base, np.linspace(np.pi / 2, 0, 4), strict=True)):
            t = (i + 1) * 1_000_000_000
            pose = s.Pose(position=(p + rng.normal(0, 0.005, 3)).tolist(),
                          orientation=[1.0, 0, 0, 0])
            w.write(Topic.EE_POSE, s.EndEffectorPose(pose=pose), t - 50_000_000)
            w.write(Topic.KEYFRAME, s.Keyframe(index=i, pose=pose, label=f"k{i}"), t)
            w.write(Topic.KEYFRAME_CLOUD, s.PointCloud(points=_cloud(a, rng),
                                                       frame_id="object"), t)
    return path


def write_demos(folder: Path, n: int = 3) -> list[Path]:
    """``n`` demonstration logs ``demo0.mcap`` ... in ``folder`` (created)."""
    folder.mkdir(parents=True, exist_ok=True)
    return [write_demo(folder / f"demo{i}.mcap", i) for i in range(n)]


def skill_text() -> str:
    """The JSON text of the stored open-box-2 skill."""
    return json.loads((DATA / "repair_558b771.json").read_text())["skill"]


def write_skill(path: Path) -> Path:
    """Write the stored open-box-2 skill to ``path``."""
    path.write_text(skill_text())
    return path


def recorded_bag(folder: Path) -> Path:
    """A rosbag2 bag (folder ``folder/demo0``) of one simulated close-box-1 demonstration."""
    from kflog.record import record_demonstrations
    from kflog.ros2 import export_log
    from kflog.sim.camera import CameraConfig

    demo = record_demonstrations("close-box-1", "expert", 1, 0, folder / "demos",
                                 camera=CameraConfig(width=40, height=30))[0].path
    return export_log(demo, folder / "demo0").bag


#: ``kflog import ros2`` options for a bag from :func:`recorded_bag`.
IMPORT_ARGS = ["--task", "close-box-1", "--cloud-topic", "/camera/camera/depth/color/points",
               "--keyframe-topic", "/keyframe", "--ee-frame", "fr3_hand_tcp",
               "--object-frame", "tag36h11:0"]


__all__ = ["IMPORT_ARGS", "SKILL_TASK", "recorded_bag", "skill_text", "write_demo",
           "write_demos", "write_skill"]
