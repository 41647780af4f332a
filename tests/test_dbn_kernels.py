"""Log-space kernels against brute-force path enumeration and a hand-computed example."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from learners.dbn import _kernels as k


def _random_hmm(rng: np.random.Generator, s: int, t: int):
    start = rng.dirichlet(np.ones(s))
    trans = rng.dirichlet(np.ones(s), size=s)
    tau = rng.uniform(0.1, 0.5, s)
    frames = rng.uniform(0.05, 1.0, (t, s))
    return start, trans, tau, frames


def _path_probs(start, trans, tau, frames):
    """P(O, path) for every path, by enumeration."""
    t, s = frames.shape
    out = {}
    for path in itertools.product(range(s), repeat=t):
        p = start[path[0]] * frames[0, path[0]]
        for i in range(1, t):
            p *= (1 - tau[path[i - 1]]) * trans[path[i - 1], path[i]] * frames[i, path[i]]
        out[path] = p * tau[path[-1]]
    return out


def _logs(start, trans, tau, frames):
    log_trans = np.log(trans) + np.log(1 - tau)[:, None]
    return np.log(start), log_trans, np.log(tau), np.log(frames)


def test_two_state_two_frame_by_hand():
    start = np.array([0.6, 0.4])
    trans = np.array([[0.7, 0.3], [0.2, 0.8]])
    tau = np.array([0.5, 0.5])
    frames = np.array([[0.9, 0.1], [0.2, 0.8]])
    # P = sum_{z1,z2} pi(z1) b1(z1) 0.5 A(z1,z2) b2(z2) 0.5
    # z1=0: 0.6*0.9*0.5*(0.7*0.2 + 0.3*0.8)*0.5 = 0.0513; z1=1: 0.4*0.1*0.5*(0.2*0.2+0.8*0.8)*0.5
    expected = 0.0513 + 0.4 * 0.1 * 0.25 * 0.68
    ls, lt, le, lf = _logs(start, trans, tau, frames)
    _, lp = k.forward(ls, lt, le, lf[None], np.array([2]))
    assert lp[0] == pytest.approx(np.log(expected), abs=1e-12)
    best, path = k.viterbi(ls, lt, le, lf)
    assert path.tolist() == [0, 1]
    assert best == pytest.approx(np.log(0.6 * 0.9 * 0.5 * 0.3 * 0.8 * 0.5))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernels_match_enumeration(seed):
    rng = np.random.default_rng(seed)
    start, trans, tau, frames = _random_hmm(rng, 3, 4)
    probs = _path_probs(start, trans, tau, frames)
    total = sum(probs.values())
    ls, lt, le, lf = _logs(start, trans, tau, frames)
    alpha, lp = k.forward(ls, lt, le, lf[None], np.array([4]))
    beta = k.backward(lt, le, lf[None], np.array([4]))
    assert lp[0] == pytest.approx(np.log(total), abs=1e-10)
    gamma = k.posteriors(alpha, beta, lp, np.array([4]))[0]
    ref_gamma = np.zeros((4, 3))
    ref_xi = np.zeros((3, 3))
    for path, p in probs.items():
        for t, z in enumerate(path):
            ref_gamma[t, z] += p / total
        for t in range(3):
            ref_xi[path[t], path[t + 1]] += p / total
    np.testing.assert_allclose(gamma, ref_gamma, atol=1e-12)
    xi = k.xi_sum(alpha, beta, lt, lf[None], lp, np.array([4]))
    np.testing.assert_allclose(xi, ref_xi, atol=1e-12)
    best_path = max(probs, key=probs.get)
    best, path = k.viterbi(ls, lt, le, lf)
    assert tuple(path) == best_path
    assert best == pytest.approx(np.log(probs[best_path]))


def test_padded_batch_equals_separate_sequences():
    rng = np.random.default_rng(3)
    start, trans, tau, frames = _random_hmm(rng, 3, 5)
    ls, lt, le, lf = _logs(start, trans, tau, frames)
    batch, lengths = k.pad([lf, lf[:2], lf[:4]])
    alpha, lp = k.forward(ls, lt, le, batch, lengths)
    beta = k.backward(lt, le, batch, lengths)
    gamma = k.posteriors(alpha, beta, lp, lengths)
    xi = k.xi_sum(alpha, beta, lt, batch, lp, lengths)
    xi_sep = 0.0
    for i, m in enumerate(lengths):
        a1, l1 = k.forward(ls, lt, le, lf[None, :m], np.array([m]))
        b1 = k.backward(lt, le, lf[None, :m], np.array([m]))
        assert lp[i] == pytest.approx(l1[0])
        np.testing.assert_allclose(gamma[i, :m], k.posteriors(a1, b1, l1, np.array([m]))[0])
        assert np.all(gamma[i, m:] == 0)
        xi_sep = xi_sep + k.xi_sum(a1, b1, lt, lf[None, :m], l1, np.array([m]))
    np.testing.assert_allclose(xi, xi_sep)


def test_zero_probabilities_do_not_warn_or_nan():
    start = np.array([1.0, 0.0])
    trans = np.array([[0.0, 1.0], [1.0, 0.0]])
    tau = np.array([0.5, 0.5])
    frames = np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]])
    ls, lt, le, lf = k.safe_log(start), k.safe_log(trans * 0.5), np.log(tau), np.log(frames)
    alpha, lp = k.forward(ls, lt, le, lf[None], np.array([3]))
    assert lp[0] == pytest.approx(np.log(0.5**3))
    assert k.viterbi(ls, lt, le, lf)[1].tolist() == [0, 1, 0]


def test_filter_step_is_bayes_rule():
    ls = np.log([0.5, 0.5])
    lt = np.log([[0.9, 0.1], [0.1, 0.9]])
    b1 = np.exp(k.filter_step(None, ls, lt, np.log([0.8, 0.2])))
    np.testing.assert_allclose(b1, [0.8, 0.2])
    prior = np.array([0.8 * 0.9 + 0.2 * 0.1, 0.8 * 0.1 + 0.2 * 0.9])
    b2 = np.exp(k.filter_step(np.log(b1), ls, lt, np.log([0.3, 0.6])))
    np.testing.assert_allclose(b2, prior * [0.3, 0.6] / (prior @ [0.3, 0.6]))
    with pytest.raises(ValueError, match="log_startprob"):
        k.filter_step(None, None, lt, np.log([0.3, 0.6]))


@pytest.mark.parametrize("seed", [4, 5])
def test_scaled_kernel_equals_log_space(seed):
    rng = np.random.default_rng(seed)
    start, trans, tau, _ = _random_hmm(rng, 4, 1)
    ls, lt, le = np.log(start), np.log(trans) + np.log(1 - tau)[:, None], np.log(tau)
    # very peaked frame log-likelihoods, as with tight covariances
    frames = [rng.normal(0, 200, (m, 4)) for m in (5, 1, 3, 5)]
    batch, lengths = k.pad(frames)
    gamma, xi, lp = k.forward_backward_scaled(ls, lt, le, batch, lengths)
    alpha, lp_ref = k.forward(ls, lt, le, batch, lengths)
    beta = k.backward(lt, le, batch, lengths)
    np.testing.assert_allclose(lp, lp_ref, rtol=1e-10)
    np.testing.assert_allclose(gamma, k.posteriors(alpha, beta, lp_ref, lengths), atol=1e-10)
    np.testing.assert_allclose(xi, k.xi_sum(alpha, beta, lt, batch, lp_ref, lengths), atol=1e-10)


def test_scaled_kernel_reports_underflow():
    ls = np.log([1.0, 1e-300])
    lt = k.safe_log(np.array([[0.0, 0.5], [0.5, 0.0]]))
    le = np.log([0.5, 0.5])
    lf = np.array([[[0.0, -1e4], [0.0, -1e4]]])  # state 0 twice: impossible path
    assert k.forward_backward_scaled(ls, lt, le, lf, np.array([2])) is None
