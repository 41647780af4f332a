"""kflog's Gymnasium environments: registration, check_env, rewards, seeding, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import kflog.gym  # noqa: E402
from kflog.errors import InputError  # noqa: E402
from kflog.execution import SkillExecutor  # noqa: E402
from kflog.record import learn_sim_skill  # noqa: E402
from kflog.sim import TASK_NAMES, CameraConfig, PandaTaskEnv, get_task  # noqa: E402
from kflog.skill import save_skill  # noqa: E402

SMALL = CameraConfig(width=32, height=24)  # fast captures; the learner's is 80 x 60


@pytest.fixture(scope="module")
def skill_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("skill") / "skill.json"
    save_skill(path, learn_sim_skill("close-box-1", seed=0, camera=SMALL))
    return path


def test_one_registered_environment_per_task():
    assert sorted(kflog.gym.ENV_IDS) == sorted(TASK_NAMES)
    assert kflog.gym.ENV_IDS["close-box-1"] == "kflog/CloseBox1-v0"
    assert kflog.gym.ENV_IDS["open-drawer"] == "kflog/OpenDrawer-v0"
    for task, env_id in kflog.gym.ENV_IDS.items():
        env = gym.make(f"kflog.gym:{env_id}", camera=SMALL)
        try:
            sim = env.unwrapped.sim
            assert env.unwrapped.task.name == task and sim.task.name == task
            ws = sim.workspace
            np.testing.assert_allclose(env.action_space.low[:3], ws.lower, atol=1e-6)
            np.testing.assert_allclose(env.action_space.high[:3], ws.upper, atol=1e-6)
            assert env.observation_space["goal_features"].shape == (1049,)
            assert env.unwrapped.max_keyframes == len(get_task(task).keyframes)
        finally:
            env.close()


# a recommendation, not a check: the action is a pose in metres, whose bounds are the
# arm's workspace (RescaleAction gives [-1, 1] to agents that want it)
@pytest.mark.filterwarnings("ignore:.*For Box action spaces, we recommend")
@pytest.mark.parametrize("with_skill", [False, True], ids=["success-reward", "learned-reward"])
def test_passes_gymnasiums_env_checker(with_skill, request):
    skill = str(request.getfixturevalue("skill_file")) if with_skill else None
    env = gym.make("kflog/CloseBox1-v0", camera=SMALL, max_keyframes=3, skill=skill)
    try:
        check_env(env.unwrapped)
    finally:
        env.close()


def test_expert_keyframes_succeed_and_a_robot_that_waits_is_truncated():
    env = gym.make("kflog/CloseBox1-v0", camera=SMALL)
    try:
        obs, info = env.reset(seed=0)
        assert obs["ee_pose"].dtype == np.float32 and obs["ee_pose"].shape == (7,)
        assert not info["success"] and info["progress"] < 0.05
        rewards, terminated = [], False
        for pose in get_task("close-box-1").keyframes:
            obs, reward, terminated, truncated, info = env.step(pose.astype(np.float32))
            rewards.append(reward)
            np.testing.assert_allclose(obs["ee_pose"][:3], pose[:3], atol=0.03)
            if terminated or truncated:
                break
        assert terminated and not truncated and info["success"]
        assert rewards[-1] == 1.0 and sum(rewards) == 1.0  # 0/1 success at termination
        assert len(rewards) < 5  # the lid is shut by the press, before the retreat
        with pytest.raises(RuntimeError, match="reset"):
            env.step(env.action_space.sample())
        # holding the start pose never closes the lid: no reward, truncated at the limit
        env.unwrapped.max_keyframes = 2
        obs, info = env.reset(seed=0)
        hold = obs["ee_pose"].copy()
        out = [env.step(hold) for _ in range(2)]
        assert [o[1:4] for o in out] == [(0.0, False, False), (0.0, False, True)]
    finally:
        env.close()


def test_seeded_resets_are_deterministic():
    env = gym.make("kflog/CloseBox1-v0", camera=SMALL)
    try:
        a, ia = env.reset(seed=3)
        b, ib = env.reset(seed=3)
        c, ic = env.reset(seed=4)
        np.testing.assert_array_equal(a["goal_features"], b["goal_features"])
        assert ia == ib
        # the seed draws the lid's start jitter
        assert ic["sim_seed"] != ia["sim_seed"] and ic["joint_position"] != ia["joint_position"]
        action = get_task("close-box-1").keyframes[0].astype(np.float32)
        env.reset(seed=3)
        first = env.step(action)
        env.reset(seed=3)
        second = env.step(action)
        np.testing.assert_array_equal(first[0]["ee_pose"], second[0]["ee_pose"])
        assert first[1:4] == second[1:4]
    finally:
        env.close()


def test_actions_are_clipped_to_the_workspace_and_normalised():
    env = gym.make("kflog/OpenDrawer-v0", camera=SMALL, max_keyframes=3)
    try:
        obs, _ = env.reset(seed=0)
        ws = env.unwrapped.workspace
        far = np.array([5.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0], dtype=np.float32)
        _, _, _, _, info = env.step(far)
        pose = info["commanded_pose"]
        assert pose[0] == ws.upper[0] and pose[2] == pytest.approx(0.3)
        np.testing.assert_allclose(pose[3:], obs["ee_pose"][3:], atol=1e-6)  # kept
        _, _, _, _, info = env.step(np.array([0, 0, 0.3, 0, 0, 0, 2], dtype=np.float32))
        np.testing.assert_allclose(info["commanded_pose"][3:], [0, 0, 0, 1])
        with pytest.raises(ValueError, match="7 finite numbers"):
            env.step(np.full(7, np.nan))
        with pytest.raises(ValueError, match="shape"):
            env.step(np.zeros(3))
    finally:
        env.close()


def test_learned_reward_is_kflogs_reward_of_the_same_execution(skill_file):
    env = gym.make("kflog/CloseBox1-v0", skill=str(skill_file), camera=SMALL)
    try:
        u = env.unwrapped
        traj = u.skill.trajectory()
        assert u.max_keyframes == len(traj.poses)
        assert env.observation_space["goal_features"].shape == (u.skill.dbn.means_goal_.shape[1],)
        obs, info = env.reset(seed=11)
        steps = []
        for pose in traj.poses:  # float64, as the executor commands them
            steps.append(env.step(pose))
            if steps[-1][2] or steps[-1][3]:
                break
        assert steps[-1][2], "the learned skill closes the lid"
        # the same poses, one chunk each from the same start, through kflog's executor
        with PandaTaskEnv("close-box-1", camera=SMALL) as sim:
            sim.reset(seed=info["sim_seed"])
            run = SkillExecutor(u.skill).run(sim, traj.poses[: len(steps)])
        kf = run.kf_sample
        rewards = np.array([s[1] for s in steps])
        np.testing.assert_allclose(rewards, run.rewards[kf], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(steps[-1][4]["rewards"], run.rewards[kf[-2] + 1: kf[-1] + 1],
                                   rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(steps[-1][0]["goal_features"], run.features[kf[-1]],
                                   rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(steps[-1][4]["goal_belief"], run.beliefs[-1], atol=1e-9)
        assert rewards[-1] > rewards[0]  # the reward rises as the lid shuts
    finally:
        env.close()


def test_bad_skill_or_parameters_are_named(tmp_path, skill_file):
    with pytest.raises(InputError, match=r"skill\.json: field task: .*'close-box-1', not "
                                         r"'open-drawer'"):
        gym.make("kflog/OpenDrawer-v0", skill=str(skill_file), camera=SMALL)
    bad = tmp_path / "bad.json"
    raw = json.loads(skill_file.read_text())
    raw["dbn"]["reg_covar"] = "lots"
    bad.write_text(json.dumps(raw))
    with pytest.raises(InputError, match=r"bad\.json.*reg_covar"):
        gym.make("kflog/CloseBox1-v0", skill=bad)
    with pytest.raises(InputError, match="cannot read skill file"):
        gym.make("kflog/CloseBox1-v0", skill=tmp_path / "missing.json")
    with pytest.raises(InputError, match="max_keyframes must be >= 1"):
        gym.make("kflog/CloseBox1-v0", max_keyframes=0)
    with pytest.raises(InputError, match="unknown task"):
        gym.make("kflog/CloseBox1-v0", task="close-box-9")
