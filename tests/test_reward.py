"""POMRP reward (docs/algorithms.md §4) on hand-built goal chains."""

import numpy as np
import pytest
from scipy.stats import multivariate_normal, spearmanr

from learners import reward as rw
from learners.dbn import log_density


def test_state_values_match_hand_solution():
    chain = np.array([[0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.0, 0.0, 1.0]])
    # V2 = 1/(1-0.9) = 10; V1 = 0.45 V1 + 4.5 -> 8.1818; V0 = 0.45 V0 + 0.45 V1 -> 6.6942
    raw = np.array([0.45 * (4.5 / 0.55) / 0.55, 4.5 / 0.55, 10.0])
    expected = (raw - raw[0]) / (raw[2] - raw[0])
    np.testing.assert_allclose(rw.state_values(chain, np.array([2])), expected, rtol=1e-12)
    np.testing.assert_allclose(expected, [0.0, 0.45, 1.0], atol=1e-12)


def test_state_values_constant_gives_zeros_and_bad_gamma_rejected():
    chain = np.full((2, 2), 0.5)
    np.testing.assert_array_equal(rw.state_values(chain, np.array([0, 1])), [0.0, 0.0])
    with pytest.raises(ValueError, match="gamma"):
        rw.state_values(chain, np.array([0]), gamma=1.0)


def test_goal_chain_weights_actions_and_absorbs_termination():
    t_g = np.zeros((2, 2, 2))
    t_g[0, 0] = [0.0, 1.0]  # action 0 in goal 0 moves on
    t_g[1, 0] = [1.0, 0.0]  # action 1 in goal 0 stays
    t_g[:, 1] = [0.5, 0.5]
    w = np.array([[0.25, 0.5], [0.75, 0.5]])  # w(a|g): columns sum to 1
    np.testing.assert_allclose(rw.goal_chain(t_g, w), [[0.75, 0.25], [0.5, 0.5]])
    tau = np.array([[0.0, 1.0], [0.0, 1.0]])  # sequences always end in goal 1
    np.testing.assert_allclose(rw.goal_chain(t_g, w, tau), [[0.75, 0.25], [0.0, 1.0]])


def test_action_given_goal_and_occupancy_from_paths():
    occ = rw.occupancy_from_paths([np.array([0, 1, 1])], [np.array([0, 0, 1])], 2, 2)
    np.testing.assert_array_equal(occ, [[1, 0], [1, 1]])
    w = rw.action_given_goal(occ, pseudo_count=0.0)
    np.testing.assert_allclose(w, [[0.5, 0.0], [0.5, 1.0]])
    np.testing.assert_array_equal(rw.final_goal_states([np.array([0, 2]), np.array([1, 2])]), [2])


def test_stream_transition_mixes_with_identity():
    chain = np.array([[0.0, 1.0], [0.0, 1.0]])
    p = rw.stream_transition(chain, 10.0)
    np.testing.assert_allclose(p, [[0.9, 0.1], [0.0, 1.0]])
    # expected dwell in state 0 is n samples, as one keyframe step
    assert 1.0 / (1.0 - p[0, 0]) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="samples_per_keyframe"):
        rw.stream_transition(chain, 0.5)


def test_gaussian_loglik_matches_scipy():
    rng = np.random.default_rng(0)
    means = rng.normal(size=(3, 4))
    a = rng.normal(size=(3, 4, 4))
    covars = a @ a.transpose(0, 2, 1) + np.eye(4)
    y = rng.normal(size=(5, 4))
    got = rw.gaussian_loglik(y, means, covars)
    for j in range(3):
        np.testing.assert_allclose(got[:, j], multivariate_normal(means[j], covars[j]).logpdf(y))


def test_gaussian_loglik_with_diagonal_variances_matches_the_diagonal_formula():
    rng = np.random.default_rng(2)
    means = rng.normal(size=(3, 4))
    y = rng.normal(size=(6, 4))
    var = rng.uniform(0.5, 2.0, size=(3, 4))
    np.testing.assert_allclose(rw.gaussian_loglik(y, means, var),
                               log_density(y, means, var, "diag"), rtol=1e-12)


def test_forward_filter_equals_explicit_recursion():
    rng = np.random.default_rng(1)
    trans = rng.dirichlet(np.ones(3), size=3)
    lik = rng.uniform(0.1, 1.0, size=(4, 3))
    prior = np.array([0.6, 0.3, 0.1])
    b, expected = prior, []
    for t in range(4):
        b = (b @ trans) * lik[t]
        b = b / b.sum()
        expected.append(b)
    np.testing.assert_allclose(rw.forward_filter(np.log(lik), trans, prior), expected)


def _toy_reward() -> rw.POMRPReward:
    """Three goal states on a 1-D feature at 0, 1, 2 (e.g. lid open, half, closed)."""
    t_g = np.zeros((1, 3, 3))
    t_g[0] = [[0.2, 0.8, 0.0], [0.0, 0.2, 0.8], [0.0, 0.0, 1.0]]
    return rw.fit_pomrp_reward(
        transmat_goal=t_g, occupancy=np.ones((1, 3)), goal_paths=[np.array([0, 1, 2])],
        means_goal=np.array([[0.0], [1.0], [2.0]]), covars_goal=np.full((3, 1, 1), 0.05),
        startprob_goal=np.array([1.0, 0.0, 0.0]), terminal=np.array([[0.0, 0.0, 1.0]]),
        samples_per_keyframe=10.0,
    )


def test_return_tracks_progress_on_synthetic_rollouts():
    model = _toy_reward()
    np.testing.assert_allclose(model.values[[0, 2]], [0.0, 1.0])
    rng = np.random.default_rng(2)
    progress = rng.uniform(0.0, 1.0, size=20)
    returns = []
    for p in progress:
        feature = np.linspace(0.0, 2.0 * p, 30) + rng.normal(0.0, 0.05, 30)
        rewards = model.rewards(model.beliefs(feature[:, None]))
        assert np.all((rewards >= 0.0) & (rewards <= 1.0))
        returns.append(rw.normalised_return(rewards))
    assert all(0.0 <= r <= 250.0 for r in returns)
    assert spearmanr(returns, progress).statistic > 0.9


def test_normalised_return_is_the_absorbing_average_reward():
    assert rw.normalised_return(np.array([1.0, 0.2])) == pytest.approx(50.0)
    assert rw.normalised_return(np.array([0.0, 0.0, 1.0])) == pytest.approx(250.0)
    assert rw.normalised_return(np.array([])) == 0.0


def test_emission_scale_puts_neighbouring_means_the_set_evidence_apart():
    means = np.array([[0.0], [1.0]])
    covars = np.full((2, 1, 1), 1e-4)  # mean 1 is 5000 nats from mean 0
    kappa = rw.emission_scale(means, covars, nats=16.0)
    assert kappa == pytest.approx(16.0 / 5000.0)
    assert rw.emission_scale(means, np.full((2, 1, 1), 10.0), nats=16.0) == 1.0


def test_progress_term_separates_rollouts_within_one_goal_state():
    from dataclasses import replace

    from learners.progress import fit_progress_axis

    base = _toy_reward()
    axis = fit_progress_axis(base.means, base.covars, 0, 2)
    model = replace(base, progress=axis)
    with pytest.raises(ValueError, match="goal observations"):
        model.rewards(np.ones((1, 3)) / 3)
    # both end nearest the final state's mean (2.0); the staircase reward cannot tell them
    # apart, the progress term ranks the further one higher
    ends = []
    for end in (1.7, 2.0):
        y = np.linspace(0.0, end, 30)[:, None]
        b = model.beliefs(y)
        assert b[-1].argmax() == 2
        ends.append(rw.normalised_return(model.rewards(b, y)))
        assert rw.normalised_return(base.rewards(base.beliefs(y))) == pytest.approx(250, abs=1)
    assert ends[0] < ends[1] - 10 and ends[1] == pytest.approx(250, abs=1)
