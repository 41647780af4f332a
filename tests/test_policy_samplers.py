"""Samplers: UCB on a known GP and the PI2-ES-Cov Gaussian sampler."""

import numpy as np

from learners.policy_search import (
    METHODS,
    GaussianSampler,
    GPUCBSampler,
    SearchDistribution,
    gp_predict,
    initial_covariance,
    samplers,
    ucb,
)


def test_ucb_hand_values():
    np.testing.assert_allclose(ucb(np.array([1.0, 2.0]), np.array([0.5, 0.0]), 2.0), [2.0, 2.0])
    np.testing.assert_allclose(ucb(np.array([1.0]), np.array([3.0]), 0.0), [1.0])


def _data():
    rng = np.random.default_rng(0)
    x = rng.uniform(-0.05, 0.05, size=(12, 3))
    x[:, 0] = np.abs(x[:, 0]) * 0.5  # nothing observed far out at negative x
    y = 250.0 * np.exp(-np.sum((x - [0.02, 0.0, 0.0]) ** 2, axis=1) / (2 * 0.03**2))
    return x, y


def _dist():
    return SearchDistribution(np.array([0, 0, 0, 0, 0, 0, 1.0]), initial_covariance(0.05, 0.01))


def test_ucb_selection_is_the_argmax_on_the_fitted_gp():
    x, y = _data()
    for alpha in (0.0, 2.0, 50.0):
        sampler = GPUCBSampler(n_candidates=32, alpha=alpha)
        prop = sampler.propose(_dist(), x, y, np.random.default_rng(7))
        # replay the generator: same candidates, same GP seed
        rng = np.random.default_rng(7)
        cands = _dist().sample(32, rng)
        mu, sigma = gp_predict(x, y, cands[:, :3], int(rng.integers(2**31 - 1)))
        best = int(np.argmax(mu + alpha * sigma))
        np.testing.assert_array_equal(prop.theta, cands[best])
        assert prop.gp_mean == mu[best] and prop.gp_std == max(sigma[best], 0.0)


def test_alpha_trades_predicted_mean_for_uncertainty():
    x, y = _data()
    greedy = GPUCBSampler(n_candidates=64, alpha=0.0).propose(
        _dist(), x, y, np.random.default_rng(1))
    explore = GPUCBSampler(n_candidates=64, alpha=100.0).propose(
        _dist(), x, y, np.random.default_rng(1))
    assert np.linalg.norm(greedy.theta[:3] - [0.02, 0, 0]) < 0.03  # near the known peak
    assert explore.gp_std > greedy.gp_std
    assert greedy.gp_mean > explore.gp_mean


def test_no_data_takes_first_candidate_and_gaussian_sampler_ignores_data():
    prop = GPUCBSampler(n_candidates=8).propose(
        _dist(), np.zeros((0, 3)), np.zeros(0), np.random.default_rng(2))
    np.testing.assert_array_equal(prop.theta, _dist().sample(8, np.random.default_rng(2))[0])
    assert prop.gp_mean is None
    g = GaussianSampler().propose(_dist(), *_data(), np.random.default_rng(2))
    np.testing.assert_array_equal(g.theta, _dist().sample(1, np.random.default_rng(2))[0])
    assert METHODS["pi2-es-cov"].make_sampler().name == "pi2-es-cov"
    assert METHODS["bo-pi2"].make_sampler({"alpha": 1.0}).alpha == 1.0


def test_candidates_are_the_scored_positions_and_the_best_is_theta():
    x, y = _data()
    rng = np.random.default_rng(7)
    prop = GPUCBSampler(n_candidates=32, alpha=2.0).propose(_dist(), x, y, rng)
    assert prop.candidates.shape == (32, 3) and prop.scores.shape == (32,)
    np.testing.assert_array_equal(prop.candidates[int(np.argmax(prop.scores))], prop.theta[:3])
    # the same draws as without candidates: the candidates are the Gaussian's samples,
    # the scores its UCB, and the generator is left where it was
    replay = np.random.default_rng(7)
    cands = _dist().sample(32, replay)
    mu, sigma = gp_predict(x, y, cands[:, :3], int(replay.integers(2**31 - 1)))
    np.testing.assert_array_equal(prop.candidates, cands[:, :3])
    np.testing.assert_array_equal(prop.scores, ucb(mu, sigma, 2.0))
    assert rng.integers(2**31 - 1) == replay.integers(2**31 - 1)


def test_no_candidates_without_data_or_for_pi2_es_cov():
    first = GPUCBSampler(n_candidates=8).propose(
        _dist(), np.zeros((0, 3)), np.zeros(0), np.random.default_rng(2))
    g = GaussianSampler().propose(_dist(), *_data(), np.random.default_rng(2))
    assert first.candidates is None and first.scores is None
    assert g.candidates is None and g.scores is None



def test_gp_targets_are_standardised_unless_their_spread_is_below_the_floor(monkeypatch):
    x, y = _data()  # returns spread over ~100 points: the floor does not act
    query = _dist().sample(16, np.random.default_rng(4))[:, :3]
    mu, sd = gp_predict(x, y, query, 0)
    monkeypatch.setattr(samplers, "TARGET_SCALE_FLOOR", 0.0)
    mu0, sd0 = gp_predict(x, y, query, 0)
    np.testing.assert_allclose(mu, mu0, rtol=1e-9)
    np.testing.assert_allclose(sd, sd0, rtol=1e-9)
    # a spread of 0.3 points is scaled by the 5-point floor, not blown up to unit variance
    flat = 200.0 + 0.3 * (y - y.mean()) / y.std()
    monkeypatch.setattr(samplers, "TARGET_SCALE_FLOOR", 5.0)
    mu, sd = gp_predict(x, flat, query, 0)
    monkeypatch.setattr(samplers, "TARGET_SCALE_FLOOR", 0.0)
    mu0, sd0 = gp_predict(x, flat, query, 0)
    assert not np.allclose(sd, sd0)
    # plain standardisation rescales the same shape (std 0.3 against 1 unit of y)
    mu_std, sd_std = gp_predict(x, 200.0 + (y - y.mean()) / y.std(), query, 0)
    np.testing.assert_allclose(sd0, 0.3 * sd_std, rtol=1e-6)
