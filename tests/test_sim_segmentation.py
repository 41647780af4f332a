"""Object segmentation (open3d pipeline) vs pybullet's segmentation mask and synthetic clouds."""

from __future__ import annotations

import numpy as np
import pytest

from kflog.sim import (
    TASKS,
    CameraConfig,
    PandaTaskEnv,
    expert_keyframes,
    learning_camera,
    mask_iou,
)
from kflog.sim.segmentation import LinkBox, segment_object


def _synthetic_scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A 1 m table at z = 0, a 10 cm cube on it and a far small blob: (points, truth)."""
    table = np.column_stack([rng.uniform(-0.5, 0.5, (4000, 2)), np.zeros(4000)])
    cube = rng.uniform([-0.05, -0.05, 0.0], [0.05, 0.05, 0.1], (1500, 3))
    blob = rng.normal([0.35, 0.35, 0.05], 0.005, (30, 3))
    pts = np.concatenate([table, cube[cube[:, 2] > 0.006], blob])
    truth = np.zeros(len(pts), dtype=bool)
    truth[4000:4000 + int((cube[:, 2] > 0.006).sum())] = True
    return pts, truth


def test_synthetic_cube_is_found_and_robot_points_are_removed():
    pts, truth = _synthetic_scene(np.random.default_rng(0))
    lo, hi = np.array([-0.5, -0.5, -0.02]), np.array([0.5, 0.5, 0.3])
    mask = segment_object(pts, lo, hi)
    assert mask_iou(mask, truth) > 0.95
    # a "gripper" box over the cube's top removes those points
    gripper = LinkBox(np.eye(4), np.array([-0.06, -0.06, 0.08]), np.array([0.06, 0.06, 0.2]))
    mask2 = segment_object(pts, lo, hi, robot_links=[gripper])
    assert mask2.sum() < mask.sum() and pts[mask2][:, 2].max() < 0.08 - 0.01
    # NaN rows (invalid pixels) and points outside the crop are never selected
    pts[:10] = np.nan
    assert not segment_object(pts, lo, hi)[:10].any()
    assert not segment_object(pts, lo, np.array([0.5, 0.5, 0.05]))[truth & (pts[:, 2] > 0.06)].any()


def test_seeded_ransac_is_deterministic():
    pts, _ = _synthetic_scene(np.random.default_rng(1))
    lo, hi = np.array([-0.5, -0.5, -0.02]), np.array([0.5, 0.5, 0.3])
    np.testing.assert_array_equal(segment_object(pts, lo, hi), segment_object(pts, lo, hi))


@pytest.mark.slow
@pytest.mark.parametrize("task", list(TASKS))
def test_segmentation_matches_simulator_mask(task):
    with PandaTaskEnv(task, camera=CameraConfig(width=160, height=120)) as env:
        env.reset(seed=0)
        _, mask, sim = env.segment(with_mask=True)
        assert mask_iou(mask, sim) >= 0.9
        # mid-task, with the gripper touching the object, the robot is filtered out
        poses, _ = expert_keyframes(task, np.random.default_rng(0))
        env.execute(poses[:3], capture_clouds=False, capture_keyframe_clouds=False)
        _, mask, sim = env.segment(with_mask=True)
        assert mask_iou(mask, sim) >= 0.85
        robot = env.camera.capture(with_mask=True).mask.ravel() == env.world.robot
        assert not (mask & robot).any()


def test_depth_noise_keeps_segmentation_usable():
    cam = CameraConfig(width=160, height=120, noise_std=0.0015)
    with PandaTaskEnv("close-box-2", camera=cam) as env:
        env.reset(seed=0)
        _, mask, sim = env.segment(with_mask=True)
        assert mask_iou(mask, sim) >= 0.85
        env.reset(seed=0)
        a = env.object_cloud()
        env.reset(seed=0)
        b = env.object_cloud()
        np.testing.assert_array_equal(a, b)  # the noise is drawn from the seeded generator


def test_camera_config_is_validated():
    with pytest.raises(ValueError, match="resolution"):
        CameraConfig(width=4, height=4)
    with pytest.raises(ValueError, match="noise_std"):
        CameraConfig(noise_std=-1.0)


@pytest.mark.slow
def test_segmentation_at_low_resolution():
    # the clustering radius follows the pixel footprint, so sparse surfaces stay attached
    for task in TASKS:
        with PandaTaskEnv(task, camera=learning_camera()) as env:
            env.reset(seed=0)
            _, mask, sim = env.segment(with_mask=True)
            assert mask_iou(mask, sim) >= 0.9, task
