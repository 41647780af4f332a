"""kflog improve / kflog reupdate: perturbation parsing, logged updates reproduced bitwise."""

import numpy as np
import pytest

import schemas as s
from kflog.constants import Topic
from kflog.errors import InputError
from kflog.execution import parse_perturbations
from kflog.log import LogReader, LogWriter
from kflog.repair import RepairLog
from kflog.repair.reupdate import reupdate
from learners.policy_search import GPUCBSampler, MeanExecution, SearchConfig, run_search
from learners.reward import normalised_return
from learners.subgoals import assess_subgoals

TARGET = np.array([0.2, 0.0, 0.1])


def test_parse_perturbations():
    got = parse_perturbations("3:0,0,0.09;4:0,0,0.06")
    assert sorted(got) == [2, 3]
    np.testing.assert_array_equal(got[2], [0, 0, 0.09])
    assert parse_perturbations("none") == {}
    paper = parse_perturbations("paper", {2: (0, 0, 0.09)})
    np.testing.assert_array_equal(paper[2], [0, 0, 0.09])
    for bad in ("3:0,0", "x:1,2,3", "0:0,0,0.1", "3:0,0,nan"):
        with pytest.raises(InputError, match="perturb"):
            parse_perturbations(bad)


class LoggedToyRunner:
    """A toy world that logs like the simulation runner: dense rewards rise near TARGET."""

    def __init__(self, log: RepairLog, k: int):
        self.log, self.k = log, k

    def _rewards(self, pos):
        final = np.exp(-np.sum((pos - TARGET) ** 2) / (2 * 0.05**2))
        return np.linspace(0.0, final, 12)

    def rollout(self, context, means, theta):
        r = self._rewards(theta[:3])
        t = self.log.clock.place(np.arange(12) * 100_000_000)
        beliefs = np.stack([1.0 - r, r], axis=1)
        self.log.rewards(context.episode + 1, context.rollout_index, t, r, beliefs)
        ret = normalised_return(r)
        self.log.rollout(episode=context.episode + 1, index=context.rollout_index,
                         pair=context.pair, state=context.state, theta=theta,
                         commanded=theta[None], rewards=r, normalised=ret,
                         sampler=context.sampler,
                         gp=(context.proposal.gp_mean, context.proposal.gp_std),
                         is_mean=False, t_ns=t)
        return ret

    def upstream(self, pair, keyframe):
        return ()

    def execute_mean(self, episode, means, focus=None):
        ok = np.linalg.norm(means[2, :3] - TARGET) < 0.015
        a = assess_subgoals([0, 1, 2], [0, 1, 2] if ok else [0, 1, 1], [0, 1, 2])
        ret = normalised_return(self._rewards(means[2, :3]))
        return MeanExecution(a, {(1, 2): ret}, ret)


class LogObserver:
    def __init__(self, log, k):
        self.log, self.k = log, k

    def on_update(self, record, means):
        self.log.update(record, self.k)

    def on_episode(self, record):
        self.log.episode(record)


def _toy_log(path, k=3, quaternion=(0, 0, 0, 1)):
    means = np.array([[0.0, 0, 0.3, 0, 0, 0, 1], [0.1, 0, 0.2, 0, 0, 0, 1],
                      [0.2, 0, 0.16, *quaternion]], dtype=float)
    info = s.SessionInfo(kind="improve", task="toy", object_name="toy", software_version="t")
    with LogWriter(path, session=info) as w:
        log = RepairLog(w)
        sampler = GPUCBSampler(n_candidates=16, gp_restarts=0)
        cfg = SearchConfig(rollouts_per_episode=k, max_episodes=3)
        result = run_search(LoggedToyRunner(log, k), sampler, means, config=cfg,
                            observer=LogObserver(log, k), seed=3)
    return result


# a DBN action mean is an average of quaternions, a little off unit norm
OFF_UNIT = tuple(0.998 * np.array([0.1, 0.2, 0.3, 0.9]) / np.linalg.norm([0.1, 0.2, 0.3, 0.9]))


@pytest.mark.parametrize("quaternion", [(0, 0, 0, 1), OFF_UNIT])
def test_reupdate_reproduces_every_logged_update_bitwise(tmp_path, quaternion):
    path = tmp_path / "toy.mcap"
    result = _toy_log(path, quaternion=quaternion)
    report = reupdate(path)
    # flat episodes make no update (and widen the next rollouts, which reupdate needs
    # no record of: an update depends on its samples and the state's distribution)
    assert 1 <= len(report.checks) <= result.episodes
    assert report.equal, report.to_json()


def test_reupdate_detects_a_changed_update(tmp_path):
    src, dst = tmp_path / "toy.mcap", tmp_path / "tampered.mcap"
    _toy_log(src)
    reader = LogReader(src)
    first = next(m.message.episode for m in reader.messages(Topic.POLICY_UPDATE))
    with LogWriter(dst, session=reader.session) as w:
        for lm in reader.messages():
            msg = lm.message
            if isinstance(msg, s.PolicyUpdate) and msg.episode == first:
                mean = list(msg.new_mean)
                mean[0] = float(np.nextafter(mean[0], 1.0))  # one ulp
                msg = msg.model_copy(update={"new_mean": mean})
            if lm.topic != Topic.SESSION:
                w.write(lm.topic, msg, lm.log_time_ns)
    report = reupdate(dst)
    assert not report.equal
    assert [c.episode for c in report.checks if not c.mean_equal] == [first]


def test_reupdate_rejects_a_log_without_updates(tmp_path):
    path = tmp_path / "empty.mcap"
    info = s.SessionInfo(kind="improve", task="toy", object_name="toy", software_version="t")
    with LogWriter(path, session=info):
        pass
    with pytest.raises(InputError, match="no /policy/update"):
        reupdate(path)


@pytest.mark.slow
def test_bo_pi2_repairs_perturbed_close_box_1_and_reupdate_matches(tmp_path):
    from kflog.record import learn_sim_skill
    from kflog.repair.session import improve
    from kflog.sim.camera import learning_camera
    from kflog.sim.tasks import get_task

    cam = learning_camera()
    skill = learn_sim_skill("close-box-1", seed=0, camera=cam)
    out = tmp_path / "run.mcap"
    perturb = dict(get_task("close-box-1").perturbations)
    result = improve(skill, "close-box-1", perturb, "bo-pi2", 0, out=str(out), camera=cam,
                     settings={"rollouts_per_episode": 6}, max_episodes=6,
                     show_progress=False)
    assert result.initial_pairs  # the perturbation made a sub-goal fail
    assert result.assessed_success and result.task_success  # repaired (ground truth agrees)
    assert result.final_return > result.initial_return
    assert result.euclidean_displacement > 0.02
    topics = LogReader(out).topics
    for topic in (Topic.ROLLOUT, Topic.STEP_REWARD, Topic.POLICY_UPDATE, Topic.EPISODE_SUMMARY,
                  Topic.MODEL_SNAPSHOT, Topic.SUBGOAL_FAILURE, Topic.DBN_ESTIMATE,
                  Topic.EE_POSE, Topic.OBJECT_CLOUD):
        assert topics[topic].count > 0, topic
    rollouts = [m.message for m in LogReader(out).messages(Topic.ROLLOUT)]
    assert any(r.gp_mean is not None for r in rollouts if not r.is_mean_rollout)
    assert all(r.commanded_poses and r.end_time_ns >= r.start_time_ns for r in rollouts)
    failures = [m.message for m in LogReader(out).messages(Topic.SUBGOAL_FAILURE)]
    assert all(f.observed_progress is not None and f.progress_floor is not None
               for f in failures)  # the skill has a progress axis: every failure says where
    assert all(f.short_of_floor or f.observed_goal_state != f.expected_goal_state
               for f in failures)  # every logged failure has its reason
    report = reupdate(out)
    assert report.equal and len(report.checks) == result.episodes
