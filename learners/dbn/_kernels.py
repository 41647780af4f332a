"""Pure log-space HMM kernels with a terminal (end-of-sequence) probability.

The DBN of docs/algorithms.md §2.3 is an HMM over the joint state z = (a, g); these kernels
work on any S-state HMM given as log arrays:

- ``log_startprob`` (S,): log pi(z)
- ``log_transmat`` (S, S): log of the *effective* transition (1 - tau(z)) A(z, z')
  (rows need not sum to one)
- ``log_end`` (S,): log tau(z), the probability that the sequence ends after z
- ``log_frameprob`` (T, S) for one sequence, or (n, T, S) for a padded batch with
  ``lengths`` (n,); entries past a sequence's length are ignored.

So log P(O) = logsumexp(alpha_m + log_end) with beta_m = log_end (docs/algorithms.md
§2.3-§2.4). Loops run over time only; states are vectorised.
"""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp as _scipy_logsumexp


def logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    """Stable log(sum(exp(a))) along ``axis``; all -inf gives -inf without warnings.

    Parameters
    ----------
    a : array
    axis : int

    Returns
    -------
    array with ``axis`` removed.
    """
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    return np.squeeze(out, axis=axis)


def safe_log(p: np.ndarray) -> np.ndarray:
    """Elementwise log with log(0) = -inf and no warning."""
    with np.errstate(divide="ignore"):
        return np.log(p)


def forward(
    log_startprob: np.ndarray,
    log_transmat: np.ndarray,
    log_end: np.ndarray,
    log_frameprob: np.ndarray,
    lengths: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Forward pass over a padded batch.

    Parameters
    ----------
    log_startprob : array of shape (S,)
    log_transmat : array of shape (S, S)
    log_end : array of shape (S,)
    log_frameprob : array of shape (n, T, S)
    lengths : int array of shape (n,), each in [1, T]

    Returns
    -------
    log_alpha : array of shape (n, T, S); rows past a sequence's end are padding.
    log_prob : array of shape (n,): log P(O_i) including the terminal term.
    """
    n, t_max, _ = log_frameprob.shape
    log_alpha = np.empty_like(log_frameprob)
    log_alpha[:, 0] = log_startprob + log_frameprob[:, 0]
    for t in range(1, t_max):
        prev = log_alpha[:, t - 1, :, None] + log_transmat
        log_alpha[:, t] = logsumexp(prev, axis=1) + log_frameprob[:, t]
    last = log_alpha[np.arange(n), np.asarray(lengths) - 1]
    return log_alpha, logsumexp(last + log_end, axis=1)


def backward(
    log_transmat: np.ndarray,
    log_end: np.ndarray,
    log_frameprob: np.ndarray,
    lengths: np.ndarray,
) -> np.ndarray:
    """Backward pass over a padded batch, with beta at the last keyframe = log_end.

    Parameters
    ----------
    log_transmat : array of shape (S, S)
    log_end : array of shape (S,)
    log_frameprob : array of shape (n, T, S)
    lengths : int array of shape (n,)

    Returns
    -------
    log_beta : array of shape (n, T, S); rows past a sequence's end are 0.
    """
    n, t_max, s = log_frameprob.shape
    lengths = np.asarray(lengths)
    log_beta = np.zeros_like(log_frameprob)
    log_beta[lengths == t_max, t_max - 1] = log_end
    for t in range(t_max - 2, -1, -1):
        nxt = log_frameprob[:, t + 1] + log_beta[:, t + 1]
        rec = logsumexp(log_transmat[None] + nxt[:, None, :], axis=2)
        is_last = (lengths - 1 == t)[:, None]
        inside = (t < lengths - 1)[:, None]
        log_beta[:, t] = np.where(is_last, log_end, np.where(inside, rec, 0.0))
    return log_beta


def posteriors(
    log_alpha: np.ndarray, log_beta: np.ndarray, log_prob: np.ndarray, lengths: np.ndarray
) -> np.ndarray:
    """State posteriors gamma_t(z), zero past each sequence's end.

    Parameters
    ----------
    log_alpha, log_beta : arrays of shape (n, T, S)
    log_prob : array of shape (n,)
    lengths : int array of shape (n,)

    Returns
    -------
    gamma : array of shape (n, T, S)
    """
    gamma = np.exp(log_alpha + log_beta - log_prob[:, None, None])
    mask = np.arange(log_alpha.shape[1])[None, :] < np.asarray(lengths)[:, None]
    return gamma * mask[:, :, None]


def xi_sum(
    log_alpha: np.ndarray,
    log_beta: np.ndarray,
    log_transmat: np.ndarray,
    log_frameprob: np.ndarray,
    log_prob: np.ndarray,
    lengths: np.ndarray,
) -> np.ndarray:
    """Expected transition counts: sum over sequences and t < m of xi_t(z, z').

    Parameters
    ----------
    log_alpha, log_beta, log_frameprob : arrays of shape (n, T, S)
    log_transmat : array of shape (S, S)
    log_prob : array of shape (n,)
    lengths : int array of shape (n,)

    Returns
    -------
    array of shape (S, S)
    """
    n, t_max, s = log_alpha.shape
    lengths = np.asarray(lengths)
    total = np.zeros((s, s))
    for t in range(t_max - 1):
        rows = np.flatnonzero(t < lengths - 1)
        if rows.size == 0:
            break
        nxt = log_frameprob[rows, t + 1] + log_beta[rows, t + 1] - log_prob[rows, None]
        lx = log_alpha[rows, t, :, None] + log_transmat[None] + nxt[:, None, :]
        total += np.exp(lx).sum(axis=0)
    return total


def viterbi(
    log_startprob: np.ndarray,
    log_transmat: np.ndarray,
    log_end: np.ndarray,
    log_frameprob: np.ndarray,
) -> tuple[float, np.ndarray]:
    """Most probable state path of one sequence, terminal term included.

    Parameters
    ----------
    log_startprob : array of shape (S,)
    log_transmat : array of shape (S, S)
    log_end : array of shape (S,)
    log_frameprob : array of shape (T, S)

    Returns
    -------
    log_prob : float, log P(O, path)
    path : int array of shape (T,)
    """
    t_max, s = log_frameprob.shape
    back = np.zeros((t_max, s), dtype=np.intp)
    delta = log_startprob + log_frameprob[0]
    for t in range(1, t_max):
        cand = delta[:, None] + log_transmat
        back[t] = np.argmax(cand, axis=0)
        delta = cand[back[t], np.arange(s)] + log_frameprob[t]
    delta = delta + log_end
    path = np.empty(t_max, dtype=np.intp)
    path[-1] = int(np.argmax(delta))
    for t in range(t_max - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return float(delta[path[-1]]), path


def filter_step(
    log_belief: np.ndarray | None,
    log_startprob: np.ndarray | None,
    log_transmat: np.ndarray,
    log_frameprob: np.ndarray,
) -> np.ndarray:
    """One step of the online forward filter: predict with the transition, correct.

    The one filter step of the learners: :class:`~learners.dbn.goal_filter.GoalFilter`
    and :func:`~learners.dbn.goal_filter.forward_filter` (the POMRP reward's beliefs)
    both use it. It sums with :func:`scipy.special.logsumexp`, not :func:`logsumexp`,
    as the reward's filter always did, so recorded repair runs reproduce bit for bit.

    Parameters
    ----------
    log_belief : array of shape (S,), or None before the first observation
        Normalised log belief after the previous observation (or a prior to predict from).
    log_startprob : array of shape (S,), or None
        Used (and then required) when ``log_belief`` is None: the first observation
        corrects it without a prediction step.
    log_transmat : array of shape (S, S), row-stochastic (no terminal term)
    log_frameprob : array of shape (S,): log p(y_t | state)

    Returns
    -------
    array of shape (S,): normalised log belief p(state_t | y_1..t).
    """
    if log_belief is None:
        if log_startprob is None:
            raise ValueError("filter_step needs log_startprob before the first observation")
        prior = log_startprob
    else:
        prior = _scipy_logsumexp(log_belief[:, None] + log_transmat, axis=0)
    post = prior + log_frameprob
    return post - _scipy_logsumexp(post)


def forward_backward_scaled(
    log_startprob: np.ndarray,
    log_transmat: np.ndarray,
    log_end: np.ndarray,
    log_frameprob: np.ndarray,
    lengths: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Scaled (linear-space) forward-backward for EM: posteriors, xi sum and log P at once.

    Same inputs and results as ``forward`` + ``backward`` + ``posteriors`` + ``xi_sum``,
    but each step is a matrix product: frame probabilities are divided by their row
    maximum, alpha is renormalised at every step (scale c_t) and beta uses the same
    scales, so gamma_t = a_t * b_t and xi_t = a_t A (fp_{t+1} b_{t+1}) / c_{t+1}.

    Parameters
    ----------
    log_startprob : array of shape (S,)
    log_transmat : array of shape (S, S)
    log_end : array of shape (S,)
    log_frameprob : array of shape (n, T, S)
    lengths : int array of shape (n,)

    Returns
    -------
    (gamma (n, T, S), xi_sum (S, S), log_prob (n,)), or None when a scale underflows
    to zero (e.g. zero transitions): use the log-space kernels then.
    """
    n, t_max, s = log_frameprob.shape
    lengths = np.asarray(lengths)
    rows = np.arange(n)
    mx = np.max(log_frameprob, axis=2, keepdims=True)
    if not np.isfinite(mx).all():
        return None
    fp = np.exp(log_frameprob - mx)
    trans, end = np.exp(log_transmat), np.exp(log_end)
    a = np.empty_like(fp)
    c = np.empty((n, t_max))
    a[:, 0] = np.exp(log_startprob) * fp[:, 0]
    for t in range(t_max):
        if t:
            a[:, t] = (a[:, t - 1] @ trans) * fp[:, t]
        c[:, t] = a[:, t].sum(axis=1)
        if not np.all(c[:, t] > 0):
            return None
        a[:, t] /= c[:, t, None]
    e = np.einsum("ns,s->n", a[rows, lengths - 1], end)
    if not np.all(e > 0):
        return None
    valid = np.arange(t_max)[None, :] < lengths[:, None]
    log_c = np.where(valid, np.log(c) + mx[..., 0], 0.0)
    log_prob = log_c.sum(axis=1) + np.log(e)
    b = _scaled_backward(fp, trans, end / e[:, None], c, lengths, valid)
    gamma = a * b * valid[:, :, None]
    inner = valid[:, 1:]  # pairs (t, t+1) inside each sequence
    p = a[:, :-1][inner]
    q = (fp[:, 1:] * b[:, 1:] / c[:, 1:, None])[inner]
    return gamma, trans * (p.T @ q), log_prob


def _scaled_backward(
    fp: np.ndarray,
    trans: np.ndarray,
    b_last: np.ndarray,
    c: np.ndarray,
    lengths: np.ndarray,
    valid: np.ndarray,
) -> np.ndarray:
    """Scaled beta: b_{m-1} = tau / e, b_t = A (fp_{t+1} b_{t+1}) / c_{t+1}; 0 past the end.

    Parameters
    ----------
    fp : array of shape (n, T, S), frame probabilities over their row maximum
    trans : array of shape (S, S)
    b_last : array of shape (n, S), beta at each sequence's last keyframe
    c : array of shape (n, T), the forward scales
    lengths : int array of shape (n,)
    valid : bool array of shape (n, T)

    Returns
    -------
    array of shape (n, T, S)
    """
    t_max = fp.shape[1]
    b = np.zeros_like(fp)
    for t in range(t_max - 1, -1, -1):
        rec = ((fp[:, t + 1] * b[:, t + 1]) @ trans.T) / c[:, t + 1, None] if t < t_max - 1 else 0
        is_last = (lengths - 1 == t)[:, None]
        b[:, t] = np.where(is_last, b_last, np.where(valid[:, t, None], rec, 0.0))
    return b


def pad(frames: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Stack per-sequence arrays of shape (m_i, S) into (n, T, S) with zero padding.

    Returns
    -------
    batch : array of shape (n, max m_i, S)
    lengths : int array of shape (n,)
    """
    lengths = np.array([len(f) for f in frames], dtype=np.intp)
    s = frames[0].shape[1]
    batch = np.zeros((len(frames), int(lengths.max()), s))
    for i, f in enumerate(frames):
        batch[i, : len(f)] = f
    return batch, lengths


__all__ = [
    "backward",
    "filter_step",
    "forward",
    "forward_backward_scaled",
    "logsumexp",
    "pad",
    "posteriors",
    "safe_log",
    "viterbi",
    "xi_sum",
]
