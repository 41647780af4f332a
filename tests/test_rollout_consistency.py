"""A segment rollout at the current mean must replay what the mean skill execution did.

The search compares rollout returns with the mean execution's return of the same
window (GP data, the switch rule); both must describe the same motion. Regression:
rollouts that updated a sub-goal's start state executed ``[theta, mu_e]`` as one
chunk, so the second segment started from the *commanded* pose while the skill starts
it from the *measured* one; where a press on the lid stops the arm they differed by
up to 215 of 250 (close-box-2).
"""

import pytest

from kflog.execution import prepare
from kflog.record import learn_sim_skill
from kflog.repair import RepairLog, RobotRunner
from kflog.sim.camera import learning_camera
from kflog.sim.env import PandaTaskEnv
from kflog.sim.tasks import get_task
from learners.policy_search import Focus, RolloutContext
from learners.policy_search.samplers import Proposal


@pytest.fixture(scope="module", params=["snapshot", "replay"])
def runner(request):
    cam = learning_camera()
    task = "close-box-2"
    skill = learn_sim_skill(task, seed=1, camera=cam)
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
            ctx = RolloutContext(0, 0, pair, state, Proposal(means[state].copy()), "test",
                                 j_e)
            mean = runner.execute_mean(0, means.copy(), Focus(pair, state, "test", j_e))
            kf = runner.mean_run.kf_sample
            progress_mean = runner.mean_run.ground_truth[int(kf[j_e])].progress
            ret = runner.rollout(ctx, means.copy(), means[state].copy())
            # the rollout's last sample is the mean execution's sample at keyframe j_e
            assert runner.last_rollout.ground_truth[-1].progress == pytest.approx(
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
    ctx = RolloutContext(0, 0, pair, p, Proposal(means[p].copy()), "test", j_e)
    runner.execute_mean(0, means, Focus(pair, p, "test", j_e))
    ret = runner.rollout(ctx, means, means[p].copy())
    assert 0.0 <= ret <= 250.0
