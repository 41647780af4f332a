"""The simulated Panda: tasks succeed for the expert, fail under the paper's perturbations."""

from __future__ import annotations

import numpy as np
import pytest

from kflog.robot import Robot
from kflog.sim import (
    PAPER_PERTURBATIONS,
    TASKS,
    CameraConfig,
    PandaTaskEnv,
    expert_keyframes,
    learning_camera,
    perturb,
)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def envs():
    made = {name: PandaTaskEnv(name, camera=learning_camera()) for name in TASKS}
    yield made
    for env in made.values():
        env.close()


def _run(env: PandaTaskEnv, seed: int, perturbed: bool = False):
    env.reset(seed=seed)
    poses, _ = expert_keyframes(env.task.name, np.random.default_rng(seed))
    if perturbed:
        poses = perturb(poses, PAPER_PERTURBATIONS[env.task.name])
    return env.execute(poses, capture_clouds=False, capture_keyframe_clouds=False)


@pytest.mark.parametrize("task", list(TASKS))
def test_expert_succeeds_and_paper_perturbation_fails(envs, task):
    env = envs[task]
    for seed in (1, 2):
        gt = _run(env, seed).ground_truth[-1]
        assert gt.success, f"{task} seed {seed}: expert failed with q={gt.joint_positions}"
        assert gt.progress > 0.9
        bad = _run(env, seed, perturbed=True).ground_truth[-1]
        assert not bad.success, f"{task} seed {seed}: perturbed demo still succeeded"
        assert bad.progress < gt.progress


def test_reset_observation_is_in_object_frame(envs):
    env = envs["close-box-1"]
    obs, info = env.reset(seed=0)
    assert obs["ee_pose"].shape == (7,)
    np.testing.assert_allclose(obs["ee_pose"][:3], env.task.home_tcp[:3], atol=0.01)
    cloud = obs["cloud"]
    assert cloud.dtype == np.float32 and cloud.shape[1] == 3 and len(cloud) > 50
    # the box (0.14 x 0.18 x 0.08 m, lid up to ~0.23 m) sits at the object-frame origin
    assert np.all(np.abs(cloud[:, :2]).max(axis=0) < [0.12, 0.1])
    assert cloud[:, 2].min() >= 0.0 and cloud[:, 2].max() < 0.26
    gt = info["ground_truth"]
    assert gt.joint_names == ["lid_hinge"] and not gt.success and gt.progress < 0.05


def test_execution_streams_are_10hz_and_keyframes_are_reached(envs):
    env = envs["open-drawer"]
    env.reset(seed=3)
    poses, _ = expert_keyframes("open-drawer", np.random.default_rng(3))
    ex = env.execute(poses)
    n = len(ex.t_ns)
    assert ex.ee_pose.shape == (n, 7) and len(ex.clouds) == n and len(ex.ground_truth) == n
    np.testing.assert_array_equal(np.diff(ex.t_ns), 100_000_000)
    assert np.all(np.diff(ex.keyframe_sample) > 0) and ex.keyframe_sample[-1] == n - 1
    assert len(ex.keyframe_clouds) == len(poses)
    np.testing.assert_array_equal(ex.keyframe_ee_pose, ex.ee_pose[ex.keyframe_sample])
    # quaternions stay in one hemisphere (qx > 0, fingers-down reference): no sign flips
    assert (ex.ee_pose[:, 3] > 0.5).all() and (poses[:, 3] > 0.5).all()
    # in free space (approach, retreat) the tool reaches the commanded pose within 1 cm
    for k in (0, len(poses) - 1):
        assert np.linalg.norm(ex.keyframe_ee_pose[k, :3] - poses[k, :3]) < 0.01
    # drawer travel grows while pulling and the cloud follows the drawer front
    q = np.array([g.joint_positions[0] for g in ex.ground_truth])
    assert q[ex.keyframe_sample[1]] < 0.01 and q[ex.keyframe_sample[2]] > 0.1
    front_before = ex.clouds[ex.keyframe_sample[1]][:, 0].min()
    front_after = ex.clouds[ex.keyframe_sample[2]][:, 0].min()
    assert front_after < front_before - 0.08


def test_same_seed_same_execution(envs):
    env = envs["close-box-2"]
    a, b = _run(env, 5), _run(env, 5)
    np.testing.assert_array_equal(a.commanded, b.commanded)
    np.testing.assert_allclose(a.ee_pose, b.ee_pose, atol=1e-9)
    assert a.ground_truth == b.ground_truth
    c = _run(env, 6)
    assert not np.allclose(a.commanded, c.commanded)


def test_snapshot_restore_replays_a_segment(envs):
    env = envs["open-box-2"]
    env.reset(seed=0)
    poses, _ = expert_keyframes("open-box-2", np.random.default_rng(0))
    env.execute(poses[:2], capture_clouds=False)
    state = env.snapshot()
    q_saved = env.ground_truth().joint_positions
    first = env.execute(poses[2:4], capture_clouds=False)
    env.restore(state)
    assert env.ground_truth().joint_positions == q_saved
    second = env.execute(poses[2:4], capture_clouds=False)
    assert second.t_ns[0] >= first.t_ns[-1]  # the session clock never goes back
    np.testing.assert_allclose(first.ee_pose, second.ee_pose, atol=1e-6)
    assert first.ground_truth[-1].joint_positions == pytest.approx(
        second.ground_truth[-1].joint_positions, abs=1e-6)
    assert first.ground_truth[-1].progress > 0.3  # the lid was lifted to ~45 deg


def test_set_object_joint_moves_the_cloud(envs):
    env = envs["close-box-1"]
    env.reset(seed=0)
    top_open = env.object_cloud()[:, 2].max()
    env.set_object_joint(0.0)
    assert env.ground_truth().success
    top_closed = env.object_cloud()[:, 2].max()
    assert top_open > 0.2 and top_closed < 0.1


def test_env_is_a_robot_and_close_is_idempotent():
    env = PandaTaskEnv("open-drawer", camera=CameraConfig(width=32, height=24))
    assert isinstance(env, Robot)
    env.close()
    env.close()


def test_reset_options_and_unknown_task():
    from kflog.errors import InputError

    with pytest.raises(InputError, match="close-box-1"):
        PandaTaskEnv("close-box-3")
    with PandaTaskEnv("close-box-1", camera=CameraConfig(width=32, height=24)) as env:
        _, info = env.reset(seed=0, options={"start_q": 0.05})
        assert info["ground_truth"].success
