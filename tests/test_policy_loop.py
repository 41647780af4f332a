"""The shared loop on a toy world: sub-goal (1, 2) fails until a state is moved back."""

import numpy as np
import pytest

from learners.policy_search import (
    GaussianSampler,
    GPUCBSampler,
    MeanExecution,
    SearchConfig,
    run_search,
)
from learners.subgoals import assess_subgoals

TARGET = np.array([[0.0, 0.0, 0.3], [0.1, 0.0, 0.2], [0.2, 0.0, 0.1]])
IDENTITY = [0.0, 0.0, 0.0, 1.0]


class ToyRunner:
    """Return peaks where state `key` is at its target; keyframe 2 fails beyond 2 cm."""

    def __init__(self, key: int = 2):
        self.key = key
        self.calls: list[tuple[int, int]] = []

    def _ret(self, pos):
        return float(250.0 * np.exp(-np.sum((pos - TARGET[self.key]) ** 2) / (2 * 0.06**2)))

    def rollout(self, context, means, theta):
        self.calls.append((context.episode, context.rollout_index))
        pos = theta[:3] if context.state == self.key else means[self.key, :3]
        return self._ret(pos)

    def execute_mean(self, episode, means):
        ok = np.linalg.norm(means[self.key, :3] - TARGET[self.key]) < 0.02
        observed_goal = [0, 1, 2] if ok else [0, 1, 1]
        a = assess_subgoals([0, 1, 2], observed_goal, [0, 1, 2])
        r = self._ret(means[self.key, :3])
        return MeanExecution(a, {(1, 2): r}, r)


class Recorder:
    def __init__(self):
        self.updates, self.episodes = [], []

    def on_update(self, record, means):
        self.updates.append(record)

    def on_episode(self, record):
        self.episodes.append(record)


def _means(key: int, offset: float) -> np.ndarray:
    m = np.array([[*p, *IDENTITY] for p in TARGET])
    m[key, 2] += offset
    return m


BO = GPUCBSampler(n_candidates=32, gp_restarts=0)


@pytest.mark.parametrize("sampler", [BO, GaussianSampler()])
def test_both_methods_repair_a_perturbed_end_state(sampler):
    rec = Recorder()
    # 3 cm exploration on a 6 cm offset: state 2 alone is repaired, no stall or switch
    result = run_search(ToyRunner(), sampler, _means(2, 0.06), observer=rec, seed=0,
                        config=SearchConfig(rollouts_per_episode=5, position_std=0.03))
    assert result.initial_assessment.pairs == ((1, 2),)
    assert result.success and 1 <= result.episodes <= 8
    assert result.final_assessment.success
    assert result.euclidean_displacement == pytest.approx(
        np.linalg.norm(result.means[2, :3] - _means(2, 0.06)[2, :3]))
    # each update starts from the previous one's result for that state
    for prev, nxt in zip(rec.updates, rec.updates[1:], strict=False):
        if prev.state == nxt.state:
            assert nxt.old.mean.tobytes() == prev.new.mean.tobytes()
    assert [e.episode for e in rec.episodes] == list(range(result.episodes))
    np.testing.assert_array_equal(result.means[:2], _means(2, 0.06)[:2])


def test_switches_to_the_start_state_when_the_end_state_does_not_help():
    # only state 1 (the start of pair (1, 2)) matters; keyframe 2 still flags the failure
    runner = ToyRunner(key=1)
    cfg = SearchConfig(rollouts_per_episode=4, patience=2, max_episodes=6)
    rec = Recorder()
    result = run_search(runner, BO, _means(1, 0.05), config=cfg,
                        observer=rec, seed=1)
    states = [e.state for e in rec.episodes]
    assert states[:2] == [2, 2] and 1 in states
    assert result.success


def test_already_successful_skill_runs_no_episode():
    result = run_search(ToyRunner(), GaussianSampler(), _means(2, 0.0), seed=0)
    assert result.success and result.episodes == 0


def test_same_seed_same_search():
    cfg = SearchConfig(rollouts_per_episode=3, max_episodes=2)
    a = run_search(ToyRunner(), BO, _means(2, 0.06), config=cfg, seed=5)
    b = run_search(ToyRunner(), BO, _means(2, 0.06), config=cfg, seed=5)
    assert a.means.tobytes() == b.means.tobytes() and a.episodes == b.episodes
