"""A segment rollout at the current mean must replay what the mean skill execution did.

The search compares rollout returns with the mean execution's return of the same
window (GP data, the switch rule); both must describe the same motion. Regression:
rollouts that updated a sub-goal's start state executed ``[theta, mu_e]`` as one
chunk, so the second segment started from the *commanded* pose while the skill starts
it from the *measured* one; where a press on the lid stops the arm they differed by
up to 215 of 250 (close-box-2).
"""

import numpy as np
import pytest

from kflog.execution import prepare
from kflog.repair import RepairLog, RobotRunner
from kflog.sim.camera import learning_camera
from kflog.sim.env import PandaTaskEnv
from kflog.sim.tasks import get_task
from learners.policy_search import Focus, RolloutContext
from learners.policy_search.samplers import Proposal


@pytest.fixture(scope="module", params=["snapshot", "replay"])
def runner(request, sim_skill):
    cam = learning_camera()
    task = "close-box-2"
    skill = sim_skill(task, seed=1, camera=cam)  # learn_sim_skill's, learned once (conftest)
    ready = prepare(skill, dict(get_task(task).perturbations))
    env = PandaTaskEnv(task, camera=cam)
    r = RobotRunner(ready.executor, env, RepairLog(None), seed=1, rollouts_per_episode=6,
                    reset=request.param)
    yield r, ready.means
    env.close()


def test_rollout_at_the_mean_replays_the_mean_execution(runner):
    runner, means = runner
    first = runner.execute_mean(-1, means.copy())
    assert first.assessment.pairs, "the perturbation must make a sub-goal fail"
    checked = 0
    for pair in first.assessment.pairs:
        j_e = first.assessment.keyframe_of(pair)
        for state in (*pair, *runner.upstream(pair, j_e)[:2]):  # e, s, two states before s
            mean = runner.execute_mean(0, means.copy(), Focus(pair, state, "test", j_e))
            ctx = RolloutContext(0, 0, pair, state, Proposal(means[state].copy()), "test",
                                 j_e, mean=mean)
            mean_run = mean.world.mean.run
            progress_mean = mean_run.ground_truth[int(mean_run.kf_sample[j_e])].progress
            run = runner.run_rollout(ctx, means.copy(), means[state].copy())
            ret = run.normalised_return
            # the rollout's last sample is the mean execution's sample at keyframe j_e
            assert run.ground_truth[-1].progress == pytest.approx(
                progress_mean, abs=0.02), (pair, state)
            # under replay every reset after the first draws a new start state (lid
            # jitter +-2 deg): on pair (1, 2) one mean execution earned 94.8 where the
            # rollout and the other mean executions earned 101.7-101.9, at the same
            # progress (0.335); the regression was up to 215
            tol = 5.0 if runner.reset == "snapshot" else 10.0
            assert ret == pytest.approx(mean.segment_returns[pair], abs=tol), (pair, state)
            checked += 1
    assert checked >= 2


def test_rollout_logs_upstream_means_whose_quaternion_is_off_unit(runner):
    # DBN action means average quaternions: their norm can be off by a few 1e-3, which
    # the Pose schema rejects; the logged commanded poses are re-normalised
    runner, means = runner
    means = means.copy()
    first = runner.execute_mean(-1, means)
    pair = first.assessment.pairs[-1]
    j_e = first.assessment.keyframe_of(pair)
    p = runner.upstream(pair, j_e)[0]
    means[pair[0], 3:] *= 0.997  # s is commanded after theta (the update of p)
    mean = runner.execute_mean(0, means, Focus(pair, p, "test", j_e))
    ctx = RolloutContext(0, 0, pair, p, Proposal(means[p].copy()), "test", j_e, mean=mean)
    out = runner.rollout(ctx, means, means[p].copy())
    assert 0.0 <= out.normalised_return <= 250.0 and isinstance(out.subgoal_passed, bool)


@pytest.mark.parametrize("reset", ["snapshot", "replay"])
def test_the_same_rollouts_in_another_order_give_the_same_returns(reset):
    # the runner keeps nothing between calls: a rollout depends on the mean execution it
    # is given (its snapshots, poses, beliefs) and on its own reset seed only. On a robot
    # without memory (the simulator has a little, see tests/toy_robot.py) the returns are
    # then bit for bit the same in any order.
    import json
    from pathlib import Path

    from toy_robot import ToyRobot

    from kflog.skill import skill_from_json

    golden = json.loads((Path(__file__).parent / "data" / "repair_558b771.json").read_text())
    ready = prepare(skill_from_json(golden["skill"]), {})
    robot = ToyRobot()
    runner = RobotRunner(ready.executor, robot, RepairLog(None), seed=3,
                         rollouts_per_episode=4, reset=reset)
    means = ready.means
    traj = runner.traj
    j_e = len(traj.action_states) - 1
    pair = (int(traj.action_states[j_e - 1]), int(traj.action_states[j_e]))
    states = [pair[1], pair[0], *runner.upstream(pair, j_e)[:2]]
    rng = np.random.default_rng(4)
    thetas = [means[a] + np.r_[rng.normal(0, 0.05, 3), np.zeros(4)] for a in states]

    def returns(order, between=None):
        mean = runner.execute_mean(0, means.copy(), Focus(pair, states[0], "test", j_e))
        if between is not None:  # another mean execution after the one rollouts start from
            runner.execute_mean(1, between)
        out = {}
        for i in order:
            ctx = RolloutContext(0, i, pair, states[i], Proposal(thetas[i]), "test", j_e,
                                 mean=mean)
            out[i] = runner.rollout(ctx, means.copy(), thetas[i])
        return out

    forward = returns(range(len(states)))
    backward = returns(reversed(range(len(states))), between=means.copy() + 0.03)
    assert forward == backward
    assert len(set(forward.values())) > 1  # the rollouts did differ from one another
