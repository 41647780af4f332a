"""The shared loop on a toy world: sub-goal (1, 2) fails until a state is moved back."""

import dataclasses

import numpy as np
import pytest

from learners.policy_search import (
    RULES,
    GaussianSampler,
    GPUCBSampler,
    MeanExecution,
    RolloutOutcome,
    Rules,
    SearchConfig,
    run_search,
)
from learners.subgoals import assess_subgoals

TARGET = np.array([[0.0, 0.0, 0.3], [0.1, 0.0, 0.2], [0.2, 0.0, 0.1]])
IDENTITY = [0.0, 0.0, 0.0, 1.0]
_RULE_FIELDS = {f.name for f in dataclasses.fields(Rules)}


def _cfg(rules: Rules | None = None, **kw) -> SearchConfig:
    """A SearchConfig; keyword arguments naming a rule change kflog's rules."""
    changes = {k: kw.pop(k) for k in list(kw) if k in _RULE_FIELDS}
    return SearchConfig(rules=dataclasses.replace(rules or RULES["kflog"], **changes), **kw)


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

    def upstream(self, pair, keyframe):
        return ()  # the paper's s <-> e

    def execute_mean(self, episode, means, focus=None):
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
#: The paper's rules with the fixed first covariance: the toy runners have no DBN
PAPER_FIXED = dataclasses.replace(RULES["paper"], exploration="fixed")


@pytest.mark.parametrize("sampler", [BO, GaussianSampler()])
def test_both_methods_repair_a_perturbed_end_state(sampler):
    rec = Recorder()
    # 3 cm exploration on a 6 cm offset: state 2 alone is repaired, no stall or switch
    result = run_search(ToyRunner(), sampler, _means(2, 0.06), observer=rec, seed=0,
                        config=_cfg(rollouts_per_episode=5, position_std=0.03))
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
    cfg = _cfg(rollouts_per_episode=4, patience=2, max_episodes=6)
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
    cfg = _cfg(rollouts_per_episode=3, max_episodes=2)
    a = run_search(ToyRunner(), BO, _means(2, 0.06), config=cfg, seed=5)
    b = run_search(ToyRunner(), BO, _means(2, 0.06), config=cfg, seed=5)
    assert a.means.tobytes() == b.means.tobytes() and a.episodes == b.episodes


class UpstreamToyRunner(ToyRunner):
    """Only state 0, executed before pair (1, 2)'s start, matters (a cascaded failure)."""

    def upstream(self, pair, keyframe):
        return tuple(range(pair[0] - 1, -1, -1))


def test_flat_sub_goal_hands_the_update_upstream():
    cfg = _cfg(rollouts_per_episode=4, max_episodes=8)
    rec = Recorder()
    result = run_search(UpstreamToyRunner(key=0), BO, _means(0, 0.05), config=cfg,
                        observer=rec, seed=1)
    states = [e.state for e in rec.episodes]
    # e and s do not change the return (flat rollouts): the update moves on to p = 0
    assert states[:3] == [2, 1, 0]
    assert result.success
    # flat episodes are not updates: e and s keep their means
    assert len(rec.updates) < len(rec.episodes)
    np.testing.assert_array_equal(result.means[1:], _means(0, 0.05)[1:])
    assert result.euclidean_displacement == pytest.approx(
        np.linalg.norm(result.means[0, :3] - _means(0, 0.05)[0, :3]))


def test_paper_switch_rule_without_upstream():
    cfg = _cfg(rollouts_per_episode=4, max_episodes=4, upstream=False)
    rec = Recorder()
    result = run_search(UpstreamToyRunner(key=0), BO, _means(0, 0.05), config=cfg,
                        observer=rec, seed=1)
    assert {e.state for e in rec.episodes} == {1, 2}  # s <-> e only: never repaired
    assert not result.success and result.episodes == 4


def _pair_state(cycle, state=2):
    from learners.policy_search.loop import _PairState

    return _PairState((1, 2), state, last_return=100.0, cycle=cycle)


def test_switch_cycles_e_s_p_and_skips_flat_states():
    from learners.policy_search.loop import _switch

    cfg = _cfg(patience=1, switch_threshold=5.0)
    varied, flat = np.array([90.0, 120.0, 100.0]), np.array([100.0, 101.0, 100.0])
    ps = _pair_state((2, 1, 0))
    _switch(ps, 101.0, varied, cfg)  # stalled, responsive: e -> s
    assert ps.state == 1 and not ps.flat
    _switch(ps, 102.0, flat, cfg)  # stalled, flat: s -> p
    assert ps.state == 0 and ps.flat == {1}
    _switch(ps, 103.0, varied, cfg)  # stalled: p -> e (s is skipped while flat)
    assert ps.state == 2
    _switch(ps, 103.0, flat, cfg)  # e flat too: p is the only responsive state
    assert ps.state == 0 and ps.flat == {1, 2}
    _switch(ps, 120.0, varied, cfg)  # improved: no switch, flat flags cleared
    assert ps.state == 0 and not ps.flat and ps.stalled == 0


def test_switch_with_every_state_flat_follows_the_cycle():
    from learners.policy_search.loop import _switch

    cfg = _cfg(patience=1)
    flat = np.full(4, 50.0)
    ps = _pair_state((2, 1))
    ps.last_return = 50.0
    _switch(ps, 50.0, flat, cfg)
    _switch(ps, 50.0, flat, cfg)
    assert ps.state == 2 and ps.flat == {1, 2}  # the paper's toggle: e -> s -> e


def test_rollouts_all_better_than_their_mean_are_not_flat():
    from learners.policy_search.loop import _switch

    cfg = _cfg(patience=1)
    ps = _pair_state((2, 1, 0))
    ps.last_return = 227.0
    _switch(ps, 227.0, np.array([250.0, 250.0, 247.0, 250.0]), cfg)  # the mean lags
    assert not ps.flat and ps.state == 1


class TwoPairRunner:
    """Pairs (1, 2) and (2, 3) fail; (1, 2) is repaired by moving state 2, after which
    (2, 3)'s window earns 100 whatever its states do (it cannot be repaired)."""

    def __init__(self):
        self.target = np.array([0.2, 0.0, 0.1])

    def _ok(self, means):
        return bool(np.linalg.norm(means[2, :3] - self.target) < 0.02)

    def _r12(self, pos):
        return float(250.0 * np.exp(-np.sum((pos - self.target) ** 2) / (2 * 0.06**2)))

    def rollout(self, context, means, theta):
        if context.pair == (1, 2):
            return self._r12(theta[:3] if context.state == 2 else means[2, :3])
        return 100.0 if self._ok(means) else 0.0

    def upstream(self, pair, keyframe):
        return ()

    def execute_mean(self, episode, means, focus=None):
        ok = self._ok(means)
        a = assess_subgoals([0, 1, 2, 3], [0, 1, 2, 2] if ok else [0, 1, 1, 1], [0, 1, 2, 3])
        seg = {(1, 2): self._r12(means[2, :3]), (2, 3): 100.0 if ok else 0.0}
        return MeanExecution(a, seg, seg[(1, 2)])


def test_a_new_pair_is_judged_against_the_latest_mean_execution():
    means = np.array([[*p, *IDENTITY] for p in [*TARGET, [0.3, 0.0, 0.1]]])
    means[2, 2] += 0.05
    rec = Recorder()
    result = run_search(TwoPairRunner(), BO, means, observer=rec, seed=0,
                        config=_cfg(rollouts_per_episode=4, max_episodes=8))
    assert result.initial_assessment.pairs == ((1, 2), (2, 3))
    later = [e for e in rec.episodes if e.pair == (2, 3)]
    assert later, "pair (1, 2) must be repaired first"
    # (2, 3)'s rollouts return what its mean earns now (100), not the 0 of the initial
    # execution: every episode is flat, so no update moves its states
    assert not [u for u in rec.updates if u.pair == (2, 3)]
    assert not result.success


def test_switch_reaches_further_upstream_once_the_whole_cycle_is_flat():
    from learners.policy_search.loop import _PairState, _switch

    cfg = _cfg(patience=1)
    flat = np.full(4, 80.0)
    ps = _PairState((2, 3), 3, last_return=80.0, cycle=(3, 2, 1), reserve=(0,))
    _switch(ps, 80.0, flat, cfg)
    _switch(ps, 80.0, flat, cfg)
    assert ps.state == 1 and ps.cycle == (3, 2, 1)  # p is still untried
    _switch(ps, 80.0, flat, cfg)  # e, s and p all flat: state 0 joins the cycle
    assert ps.cycle == (3, 2, 1, 0) and ps.reserve == () and ps.state == 0


def test_cycle_from_the_runner_upstream_states():
    from learners.policy_search.loop import _cycle

    class R:
        def upstream(self, pair, keyframe):
            return (3, 1, 3, 0)  # a state executed twice counts once

    assert _cycle(R(), (4, 5), 5, _cfg()) == ((5, 4, 3), (1, 0))
    assert _cycle(R(), (4, 5), 5, _cfg(upstream=False)) == ((5, 4), ())
    assert _cycle(R(), (4, 5), 5, SearchConfig(rules=PAPER_FIXED)) == ((5, 4), ())


def test_flat_means_no_rollout_beats_the_mean_by_the_threshold():
    from learners.policy_search.loop import _flat

    cfg = _cfg()
    one_knock = np.array([100.0, 101.0, 30.0, 100.0])  # one rollout knocked the lid
    assert _flat(one_knock, 100.0, cfg)
    better = np.array([100.0, 106.0, 100.0])  # one rollout beats the mean by 6
    assert not _flat(better, 100.0, cfg)
    lagging = np.array([250.0, 249.0, 250.0])  # all beat a mean of 227
    assert not _flat(lagging, 227.0, cfg)
    with pytest.raises(ValueError, match="widen"):
        Rules(widen=3.0, max_widen=2.25)
    with pytest.raises(ValueError, match="needs hold_flat"):
        Rules(hold_flat=False)  # widening 1.5 without holding: nothing would widen


class FlatRunner(ToyRunner):
    """Nothing any state does changes the return: every episode is flat."""

    def __init__(self):
        super().__init__(key=2)
        self.thetas: dict[int, list[np.ndarray]] = {}

    def rollout(self, context, means, theta):
        self.thetas.setdefault(context.episode, []).append(np.array(theta[:3]))
        return 50.0

    def execute_mean(self, episode, means, focus=None):
        a = assess_subgoals([0, 1, 2], [0, 1, 1], [0, 1, 2])
        return MeanExecution(a, {(1, 2): 50.0}, 50.0)


def test_flat_episodes_widen_the_next_rollouts_of_that_state():
    runner = FlatRunner()
    cfg = _cfg(rollouts_per_episode=400, max_episodes=6, upstream=False,
                       position_std=0.04)
    rec = Recorder()
    result = run_search(runner, GaussianSampler(), _means(2, 0.05), config=cfg,
                        observer=rec, seed=3)
    states = [e.state for e in rec.episodes]
    assert states == [2, 1, 2, 1, 2, 1]  # e <-> s, both flat
    std = [float(np.std(np.asarray(runner.thetas[k]) - _means(2, 0.05)[states[k], :3]))
           for k in range(6)]
    # 4 cm, then x1.5 after each flat episode of that state, capped at x2.25
    np.testing.assert_allclose(std, [0.04, 0.04, 0.06, 0.06, 0.09, 0.09], rtol=0.1)
    assert not rec.updates and not result.success
    np.testing.assert_array_equal(result.means, _means(2, 0.05))


def test_no_widening_with_widen_one():
    runner = FlatRunner()
    cfg = _cfg(rollouts_per_episode=400, max_episodes=3, upstream=False, widen=1.0)
    run_search(runner, GaussianSampler(), _means(2, 0.05), config=cfg, seed=3)
    std = [float(np.std(np.asarray(runner.thetas[k]) - _means(2, 0.05)[[2, 1, 2][k], :3]))
           for k in range(3)]
    np.testing.assert_allclose(std, [0.04] * 3, rtol=0.1)


class GoalFirstRunner(ToyRunner):
    """The skill return reaches 250 at the target while keyframe 1 still decodes a goal
    state other than the expected one (an intermediate sub-goal 'fails')."""

    def execute_mean(self, episode, means, focus=None):
        r = self._ret(means[self.key, :3])
        a = assess_subgoals([0, 1, 2], [0, 0, 2] if r >= 249.0 else [0, 1, 1], [0, 1, 2])
        return MeanExecution(a, {(1, 2): r, (0, 1): 100.0}, r)


def test_the_repair_stops_once_the_skill_return_reaches_its_goal():
    cfg = _cfg(rollouts_per_episode=5, position_std=0.03)
    result = run_search(GoalFirstRunner(), GaussianSampler(), _means(2, 0.06), seed=0,
                        config=cfg)
    assert result.success and result.final_return >= 245.0
    assert not result.final_assessment.success  # Alg. 1 still flags keyframe 1
    # without the goal return the repair goes on to the intermediate pair and fails
    off = run_search(GoalFirstRunner(), GaussianSampler(), _means(2, 0.06), seed=0,
                     config=_cfg(rollouts_per_episode=5, position_std=0.03,
                                         goal_return=None))
    assert not off.success and off.episodes > result.episodes


class TwoFailRunner(ToyRunner):
    """State 2 is off its target, and Alg. 1 flags keyframes 1 and 2: the first pair,
    (0, 1), cannot change the return (its rollouts leave state 2 alone); (1, 2) can."""

    def execute_mean(self, episode, means, focus=None):
        ok = np.linalg.norm(means[self.key, :3] - TARGET[self.key]) < 0.02
        a = assess_subgoals([0, 1, 2], [0, 1, 2] if ok else [0, 0, 1], [0, 1, 2])
        r = self._ret(means[self.key, :3])
        return MeanExecution(a, {(0, 1): r, (1, 2): r}, r)


def _give_up_cfg(**kw) -> SearchConfig:
    return _cfg(rollouts_per_episode=5, position_std=0.03, max_episodes=8, upstream=False,
                **kw)


def test_give_up_flat_leaves_a_flat_sub_goal_for_the_next_failed_one():
    rec = Recorder()
    result = run_search(TwoFailRunner(), GaussianSampler(), _means(2, 0.06), seed=0,
                        config=_give_up_cfg(), observer=rec)
    assert result.initial_assessment.pairs == ((0, 1), (1, 2))
    pairs = [e.pair for e in rec.episodes]
    assert pairs[:2] == [(0, 1), (0, 1)]  # e flat, s flat: (0, 1) is left
    assert set(pairs[2:]) == {(1, 2)} and result.success
    # the paper's rule: the flat pair uses its whole budget
    keep = Recorder()
    run_search(TwoFailRunner(), GaussianSampler(), _means(2, 0.06), seed=0,
               config=_give_up_cfg(give_up_flat=False), observer=keep)
    assert [e.pair for e in keep.episodes][:9] == [(0, 1)] * 8 + [(1, 2)]


def test_give_up_flat_keeps_the_only_failed_sub_goal():
    # with no other failed pair to try, leaving would end the repair with budget left
    cfg = _cfg(rollouts_per_episode=4, max_episodes=8, upstream=False)
    assert cfg.rules.give_up_flat  # the default
    result = run_search(FlatRunner(), GaussianSampler(), _means(2, 0.05), seed=3,
                        config=cfg)
    assert not result.success and result.episodes == 8


def test_the_paper_rules_update_every_episode_and_toggle_s_and_e():
    # kflog holds every flat episode of FlatRunner (no update, wider rollouts next); the
    # paper's loop updates after each one, never widens, and toggles e <-> s
    runner = FlatRunner()
    rec = Recorder()
    cfg = SearchConfig(rollouts_per_episode=400, max_episodes=4, position_std=0.04,
                       rules=PAPER_FIXED)
    result = run_search(runner, GaussianSampler(), _means(2, 0.05), config=cfg,
                        observer=rec, seed=3)
    assert [e.state for e in rec.episodes] == [2, 1, 2, 1]
    assert [u.episode for u in rec.updates] == [0, 1, 2, 3]
    std = [float(np.std(np.asarray(runner.thetas[k]) - _means(2, 0.05)[[2, 1, 2, 1][k], :3]))
           for k in range(2)]  # the first episode of each state: no widening before it
    np.testing.assert_allclose(std, [0.04, 0.04], rtol=0.1)
    assert result.episodes == 4 and not result.success


def test_the_paper_rules_ignore_upstream_states_and_the_goal_return():
    paper = SearchConfig(rollouts_per_episode=4, max_episodes=4, rules=PAPER_FIXED)
    rec = Recorder()
    run_search(UpstreamToyRunner(key=0), BO, _means(0, 0.05), config=paper, observer=rec,
               seed=1)
    assert {e.state for e in rec.episodes} <= {1, 2}
    # GoalFirstRunner reaches a return of 250 with keyframe 1 still flagged: kflog stops,
    # the paper's loop goes on to the intermediate pair
    kflog = run_search(GoalFirstRunner(), GaussianSampler(), _means(2, 0.06), seed=0,
                       config=_cfg(rollouts_per_episode=5, position_std=0.03))
    pap = run_search(GoalFirstRunner(), GaussianSampler(), _means(2, 0.06), seed=0,
                     config=SearchConfig(rollouts_per_episode=5, position_std=0.03,
                                         rules=PAPER_FIXED))
    assert kflog.success and not pap.success and pap.episodes > kflog.episodes


def test_the_paper_rules_draw_first_rollouts_from_the_emission_covariance():
    # each state's first rollouts come from its own emission covariance, which is also
    # the ceiling of its updates; kflog's preset keeps the fixed 4 cm
    runner = FlatRunner()
    rec = Recorder()
    stds = np.array([0.002, 0.01, 0.02])
    emission = np.stack([np.diag([sd**2] * 3 + [1e-6] * 4) for sd in stds])
    cfg = SearchConfig(rollouts_per_episode=400, max_episodes=2, position_std=0.04,
                       rules=RULES["paper"])
    run_search(runner, GaussianSampler(), _means(2, 0.05), config=cfg, observer=rec, seed=3,
               emission_covariances=emission)
    assert [e.state for e in rec.episodes] == [2, 1]
    got = [float(np.std(np.asarray(runner.thetas[k]) - _means(2, 0.05)[s, :3]))
           for k, s in enumerate([2, 1])]
    np.testing.assert_allclose(got, [0.02, 0.01], rtol=0.1)
    floor = SearchConfig().cov_floor
    for u in rec.updates:  # floored at cov_floor, so state 0's 2 mm would become 5 mm
        np.testing.assert_allclose(u.cov_ceiling[:3, :3],
                                   np.diag([max(stds[u.state] ** 2, floor)] * 3), atol=1e-12)
    with pytest.raises(ValueError, match="emission_covariances"):
        run_search(FlatRunner(), GaussianSampler(), _means(2, 0.05), config=cfg)
    with pytest.raises(ValueError, match="exploration"):
        dataclasses.replace(RULES["kflog"], exploration="wide")


def test_rule_presets_have_names():
    from learners.policy_search import rules_preset

    assert rules_preset("kflog").name == "kflog" and rules_preset("paper").name == "paper"
    assert dataclasses.replace(RULES["kflog"], widen=1.0).name == "custom"
    with pytest.raises(ValueError, match="unknown rules"):
        rules_preset("fast")


class PassingRunner(ToyRunner):
    """ToyRunner whose rollouts also say whether their window passed (within 2 cm)."""

    def rollout(self, context, means, theta):
        ret = super().rollout(context, means, theta)
        pos = theta[:3] if context.state == self.key else means[self.key, :3]
        return RolloutOutcome(ret, bool(np.linalg.norm(pos - TARGET[self.key]) < 0.02))


@pytest.mark.parametrize("method", ["gaussian", "cma-es"])
def test_accept_ends_the_episode_at_the_first_passing_rollout(method):
    # the lean preset: the first rollout that passes becomes the state's mean, the
    # episode's mean execution confirms it, and the rollouts after it are never run
    from learners.policy_search import METHODS

    sampler = (GaussianSampler() if method == "gaussian"
               else METHODS["cma-es"].make_sampler({"rollouts_per_episode": 40}))
    cfg = SearchConfig(rollouts_per_episode=40, max_episodes=4, position_std=0.02,
                       rules=RULES["lean"])
    runner, rec = PassingRunner(), Recorder()
    result = run_search(runner, sampler, _means(2, 0.03), config=cfg, observer=rec, seed=2)
    assert result.success
    last = rec.updates[-1]
    k = int(np.argmax(last.weights))
    assert last.weights[k] == 1.0 and len(last.weights) == k + 1 < 40  # stopped there
    np.testing.assert_array_equal(result.means[2], last.new.mean)
    assert np.linalg.norm(result.means[2, :3] - TARGET[2]) < 0.02
    np.testing.assert_array_equal(last.new.covariance, last.old.covariance)
    # the same search without the rule runs every rollout of its episodes
    full = Recorder()
    run_search(PassingRunner(), sampler, _means(2, 0.03), observer=full, seed=2,
               config=dataclasses.replace(cfg, rules=RULES["kflog"]))
    assert all(len(u.returns) == 40 for u in full.updates)
    assert sum(len(u.returns) for u in rec.updates) < sum(len(u.returns) for u in full.updates)


def test_a_plain_float_return_never_accepts():
    # runners that return only a float (no sub-goal test) run the whole episode
    cfg = SearchConfig(rollouts_per_episode=8, max_episodes=2, position_std=0.02,
                       rules=RULES["lean"])
    rec = Recorder()
    run_search(ToyRunner(), GaussianSampler(), _means(2, 0.03), config=cfg, observer=rec, seed=2)
    assert rec.updates and all(len(u.returns) == 8 for u in rec.updates)
