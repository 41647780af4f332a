"""Every method preset in the shared loop on a toy world (docs/algorithms.md §8): CMA-ES
and random search own their update, run through the same state selection and budget,
improve the return, and are a function of the seed."""

import dataclasses

import numpy as np
import pytest

from learners.policy_search import (
    METHODS,
    CMAESSampler,
    RandomSearchSampler,
    SearchConfig,
    SearchDistribution,
    check_settings,
    initial_covariance,
    run_search,
)
from tests.test_policy_loop import Recorder, ToyRunner, _means

#: A 6 cm offset of the end state, searched with 4 cm exploration under the paper's rules
CFG = dict(rollouts_per_episode=6, position_std=0.04)


def _config(method: str, rules: str = "paper") -> SearchConfig:
    overrides = {} if METHODS[method].owns_update else {"h": 10.0}
    cfg = METHODS[method].search_config({**CFG, **overrides}, rules=rules, max_episodes=8)
    # the toy runner has no DBN: the paper's rules with CFG's fixed first covariance
    return dataclasses.replace(cfg, rules=dataclasses.replace(cfg.rules, exploration="fixed"))


def _sampler(method: str):
    m = METHODS[method]
    if m.sampler == "gp-ucb":
        from learners.policy_search import GPUCBSampler

        return GPUCBSampler(n_candidates=32, gp_restarts=0)
    return m.make_sampler(CFG)


@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_method_improves_the_return_of_a_perturbed_state(method):
    rec = Recorder()
    result = run_search(ToyRunner(), _sampler(method), _means(2, 0.06), observer=rec,
                        config=_config(method), seed=1)
    assert result.initial_assessment.pairs == ((1, 2),)
    assert result.final_return > result.initial_return + 20.0, method
    assert rec.updates, method
    for u in rec.updates:  # logged like the PI2 update: weights (K,) summing to 1
        assert u.weights.shape == (6,) and u.weights.sum() == pytest.approx(1.0)
    # only the updated states move
    np.testing.assert_array_equal(result.means[:1], _means(2, 0.06)[:1])


@pytest.mark.parametrize("method", ["cma-es", "random"])
def test_same_seed_same_search_and_other_seed_another(method):
    cfg = _config(method, rules="kflog")

    def run(seed):
        return run_search(ToyRunner(), _sampler(method), _means(2, 0.06), config=cfg,
                          seed=seed)

    a, b = run(4), run(4)
    assert a.means.tobytes() == b.means.tobytes() and a.episodes == b.episodes
    assert [r.mean_return for r in a.episode_records] == [
        r.mean_return for r in b.episode_records]
    assert run(5).means.tobytes() != a.means.tobytes()


def test_cma_es_leaves_numpys_global_generator_alone():
    # pycma draws from numpy's legacy global generator unless given its own ``randn``
    before = np.random.get_state()[1].copy()  # noqa: NPY002 - the global state is the point
    run_search(ToyRunner(), _sampler("cma-es"), _means(2, 0.06), config=_config("cma-es"),
               seed=0)
    assert np.array_equal(np.random.get_state()[1], before)  # noqa: NPY002


def test_cma_es_first_generation_is_drawn_from_the_search_distribution():
    mean = _means(2, 0.0)[2]
    dist = SearchDistribution(mean, initial_covariance(0.04, 0.02))
    cma = CMAESSampler(popsize=500)
    state = cma.start(dist, np.random.default_rng(0))
    draws = np.array([cma.propose_from(state, 1.0, None).theta for _ in range(500)])
    np.testing.assert_allclose(draws[:, :3].std(0), [0.04] * 3, rtol=0.15)
    np.testing.assert_allclose(draws[:, :3].mean(0), mean[:3], atol=0.01)
    np.testing.assert_allclose(np.linalg.norm(draws[:, 3:], axis=1), 1.0)
    # told the returns, its mean moves towards the better half
    returns = -np.linalg.norm(draws[:, :3] - (mean[:3] + [0.05, 0, 0]), axis=1)
    new, weights = cma.tell(state, draws, returns, reference=0.0)
    assert new.mean[0] > mean[0] + 0.01
    assert weights.sum() == pytest.approx(1.0) and (weights > 0).sum() == 250
    assert weights[np.argmax(returns)] == weights.max()


def test_cma_es_refuses_a_partial_generation():
    dist = SearchDistribution(_means(2, 0.0)[2], initial_covariance())
    cma = CMAESSampler(popsize=4)
    state = cma.start(dist, np.random.default_rng(0))
    thetas = [cma.propose_from(state, 1.0, None).theta for _ in range(3)]
    with pytest.raises(ValueError, match="whole generation of 4"):
        cma.tell(state, np.array(thetas), np.zeros(3), 0.0)


def test_random_search_draws_from_the_initial_distribution_and_keeps_the_best():
    mean = _means(2, 0.0)[2]
    dist = SearchDistribution(mean, initial_covariance(0.04, 0.02))
    rs = RandomSearchSampler()
    state = rs.start(dist, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    thetas = np.array([rs.propose_from(state, 1.0, rng).theta for _ in range(400)])
    np.testing.assert_allclose(thetas[:, :3].std(0), [0.04] * 3, rtol=0.15)
    returns = np.arange(400.0)
    new, weights = rs.tell(state, thetas, returns, reference=10.0)
    assert new.mean.tobytes() == thetas[-1].tobytes() and weights[-1] == 1.0
    np.testing.assert_array_equal(new.covariance, dist.covariance)  # never adapted
    assert rs.tell(state, thetas, returns, reference=399.0) is None  # nothing better
    # later proposals still come from the initial distribution, not the new mean
    later = np.array([rs.propose_from(state, 1.5, rng).theta for _ in range(400)])
    np.testing.assert_allclose(later[:, :3].mean(0), mean[:3], atol=0.01)
    np.testing.assert_allclose(later[:, :3].std(0), [0.06] * 3, rtol=0.15)  # widened


@pytest.mark.parametrize("method", ["cma-es", "random"])
def test_methods_with_their_own_update_have_no_pi2_temperature(method):
    with pytest.raises(ValueError, match=f"{method}.h: only methods with the PI2-ES-Cov"):
        check_settings(method, {"h": 5.0})
    with pytest.raises(ValueError, match="GP-UCB"):
        check_settings(method, {"alpha": 1.0})
    check_settings(method, {"position_std": 0.05, "rollouts_per_episode": 4})
    assert METHODS[method].owns_update and not METHODS[method].has_setting("h")


def test_cma_es_needs_a_population_of_three():
    with pytest.raises(ValueError, match=r"cma-es.rollouts_per_episode: CMA-ES \(pycma\) needs"):
        check_settings("cma-es", {"rollouts_per_episode": 2})
    assert METHODS["cma-es"].make_sampler({"rollouts_per_episode": 4}).popsize == 4


@pytest.mark.parametrize("method", ["cma-es", "random"])
def test_kflog_rules_hold_and_widen_flat_episodes_of_every_method(method):
    from tests.test_policy_loop import FlatRunner

    runner, rec = FlatRunner(), Recorder()
    cfg = METHODS[method].search_config({"rollouts_per_episode": 300}, max_episodes=4,
                                        rules="kflog")
    result = run_search(runner, METHODS[method].make_sampler({"rollouts_per_episode": 300}),
                        _means(2, 0.05), config=cfg, observer=rec, seed=3)
    assert not rec.updates  # flat: held, as for the PI2 update
    np.testing.assert_array_equal(result.means, _means(2, 0.05))
    states = [e.state for e in rec.episodes]
    std = [float(np.std(np.asarray(runner.thetas[k]) - _means(2, 0.05)[states[k], :3]))
           for k in range(4)]
    np.testing.assert_allclose(std, [0.04, 0.04, 0.06, 0.06], rtol=0.15)
