"""Physical bounds: the workspace box, the motion bound of one call, and what the repair
does with a sample outside the box (issue 17).

Every refusal happens before the robot moves: the simulated clock and the tool pose are
the same afterwards.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kflog.app.cli import main
from kflog.errors import InputError
from kflog.execution import check_commanded, run_chunks
from kflog.execution.execute import execute_skill
from kflog.repair import RobotRunner
from kflog.robot import DEFAULT_WORKSPACE, Execution, Workspace, robot_workspace
from kflog.sim.env import (
    MAX_CALL_S,
    WORKSPACE_WORLD_LOWER,
    WORKSPACE_WORLD_UPPER,
    PandaTaskEnv,
    task_workspace,
)
from kflog.sim.tasks import TASKS
from kflog.skill import skill_from_json

GOLDEN = json.loads((Path(__file__).parent / "data" / "repair_558b771.json").read_text())
DOWN = [1.0, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def env():
    from kflog.sim.camera import learning_camera

    with PandaTaskEnv(GOLDEN["task"], camera=learning_camera()) as e:
        e.reset(seed=0)
        yield e


def _frozen(env) -> tuple[int, np.ndarray]:
    return env.clock_ns, env.ee_pose()


@pytest.mark.parametrize("name", sorted(TASKS))
def test_every_task_keyframe_perturbation_and_home_lies_in_the_workspace(name):
    task = TASKS[name]
    ws = task_workspace(task)
    kf = np.asarray(task.keyframes)[:, :3]
    assert ws.contains(kf).all()
    assert ws.contains(np.asarray(task.home_tcp)[:3])[0]
    for k, off in task.perturbations:
        assert ws.contains(kf[k] + np.asarray(off))[0]
    # the box is the world box moved into the object frame (objects stand at yaw 0)
    offset = np.asarray(task.world_T_object)[:3, 3]
    np.testing.assert_allclose(np.asarray(ws.lower) + offset, WORKSPACE_WORLD_LOWER, atol=1e-9)
    np.testing.assert_allclose(np.asarray(ws.upper) + offset, WORKSPACE_WORLD_UPPER, atol=1e-9)


def test_a_pose_outside_the_workspace_is_refused_before_any_motion(env):
    before = _frozen(env)
    far = np.array([[0.0, 0.0, 0.2, *DOWN], [1e6, 0.0, 0.2, *DOWN]])
    with pytest.raises(InputError, match=r"commanded pose 2 at position \[1000000.0, 0.0, 0.2\] m "
                                         r"is outside the workspace"):
        env.execute(far)
    for bad in ([np.nan, 0, 0.2, *DOWN], [0, 0, 0.2, 0, 0, 0, 0]):
        with pytest.raises(InputError, match="finite values and a non-zero quaternion"):
            env.execute(np.array([bad], dtype=float))
    after = _frozen(env)
    assert after[0] == before[0]
    np.testing.assert_array_equal(after[1], before[1])


def test_one_call_is_bounded_in_time_before_it_moves(env):
    ws = env.workspace
    lo = [ws.lower[0] + 0.01, ws.lower[1] + 0.01, 0.3, *DOWN]
    hi = [ws.upper[0] - 0.01, ws.upper[1] - 0.01, 0.3, *DOWN]
    # each corner-to-corner segment takes about 12 s: 12 of them exceed MAX_CALL_S
    poses = np.array([lo, hi] * 6)
    before = _frozen(env)
    with pytest.raises(InputError, match=rf"more than the {MAX_CALL_S:g} s one call may take"):
        env.execute(poses)
    with pytest.raises(InputError, match="at most 1000 poses"):
        env.execute(np.tile(lo, (1001, 1)))
    assert _frozen(env)[0] == before[0]


class _Recorder:
    """A robot that declares a small workspace and records what it is asked to do."""

    workspace = Workspace((-0.1, -0.1, 0.0), (0.1, 0.1, 0.2), max_poses=3)

    def __init__(self) -> None:
        self.calls: list[np.ndarray] = []

    def execute(self, poses, *, capture_clouds=True, capture_keyframe_clouds=True):
        self.calls.append(np.asarray(poses))
        n = len(poses)
        return Execution(t_ns=np.arange(n + 1, dtype=np.int64), ee_pose=np.zeros((n + 1, 7)),
                         clouds=[], ground_truth=[], keyframe_sample=np.arange(1, n + 1),
                         keyframe_clouds=[], keyframe_ee_pose=np.zeros((n, 7)),
                         commanded=np.asarray(poses))

    def ee_pose(self):
        return np.array([0, 0, 0.1, *DOWN])

    def object_cloud(self):
        return np.zeros((0, 3), np.float32)


def test_run_chunks_checks_the_whole_call_against_the_robots_own_workspace():
    robot = _Recorder()
    assert robot_workspace(robot) is robot.workspace
    assert robot_workspace(object()) is DEFAULT_WORKSPACE
    ok = np.array([[0.05, 0, 0.1, *DOWN]])
    out = np.array([[0.05, 0, 0.3, *DOWN]])  # 10 cm above this robot's box
    with pytest.raises(InputError, match=r"commanded pose 3 at position \[0.05, 0.0, 0.3\] m"):
        run_chunks(robot, [ok, ok, out])
    assert robot.calls == []  # nothing was moved, not even the first two chunks
    with pytest.raises(InputError, match="at most 3 poses"):
        run_chunks(robot, [np.tile(ok, (4, 1))])
    ex = run_chunks(robot, [ok, ok], capture_clouds=False)
    assert len(robot.calls) == 2 and ex.commanded.shape == (2, 7)
    clipped = robot.workspace.clip(out)
    np.testing.assert_array_equal(clipped[0], [0.05, 0, 0.2, *DOWN])
    check_commanded(clipped, robot.workspace)  # a clipped pose is always accepted


def test_execute_refuses_a_perturbed_skill_outside_the_workspace_before_moving(tmp_path):
    skill = skill_from_json(GOLDEN["skill"], source="repair_558b771.json")
    log = tmp_path / "exec.mcap"
    with pytest.raises(InputError, match="keyframe 3 at position .* outside the robot's"):
        execute_skill(skill, task=GOLDEN["task"], perturbations={2: np.array([0.9, 0, 0])},
                      width=80, height=60, log_path=log)
    assert not log.exists()


def test_cli_refuses_huge_perturbations_and_out_of_workspace_skills(tmp_path, capsys):
    path = tmp_path / "skill.json"
    path.write_text(GOLDEN["skill"])
    assert main(["execute", str(path), "--perturb", "3:1e5,0,0"]) == 1
    err = capsys.readouterr().err
    assert "--perturb item '3:1e5,0,0': the offset must be at most 1 m long (got 100000 m)" in err
    out = tmp_path / "run.mcap"
    assert main(["improve", str(path), "--task", GOLDEN["task"], "--perturb",
                 "2:0.5,0,0", "--out", str(out), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "keyframe 2 at position" in err and "outside the robot's workspace" in err
    assert not out.exists() and not Path(str(out) + ".partial").exists()


def test_a_repair_sample_outside_the_workspace_is_clipped_not_fatal(env):
    from kflog.execution import prepare
    from kflog.repair import RepairLog
    from learners.policy_search import RolloutContext
    from learners.policy_search.samplers import Proposal

    skill = skill_from_json(GOLDEN["skill"], source="repair_558b771.json")
    ready = prepare(skill, {}, task=GOLDEN["task"])
    runner = RobotRunner(ready.executor, env, RepairLog(None), seed=0,
                         rollouts_per_episode=4, reset="snapshot")
    means = ready.means.copy()
    far_mean = means.copy()
    far_mean[0, 2] = 3.0  # an updated mean 3 m above the table: run at the box's top
    mean = runner.execute_mean(-1, far_mean)
    traj = runner.traj
    assert mean.world.mean.run.execution.commanded[0][2] == pytest.approx(
        env.workspace.upper[2])
    j = 3
    e = int(traj.action_states[j])
    theta = means[e].copy()
    theta[0] += 5.0  # a sample 5 m away
    ctx = RolloutContext(episode=0, rollout_index=0, pair=(int(traj.action_states[j - 1]), e),
                         state=e, proposal=Proposal(theta=theta), sampler="test", keyframe=j,
                         mean=mean)
    run = runner.run_rollout(ctx, means, theta)
    assert 0.0 <= run.normalised_return <= 250.0
    commanded = run.execution.commanded[0]
    assert commanded[0] == pytest.approx(env.workspace.upper[0])
    np.testing.assert_array_equal(commanded[1:3], theta[1:3])  # y, z as sampled
