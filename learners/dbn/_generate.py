"""Sampling joint state paths from the DBN's generative story (docs/algorithms.md §3).

Joint states are indexed z = a * l_G + g. Inputs are the joint prior (S,), the
row-stochastic joint transition A (S, S) and the terminal probabilities tau (S,).
"""

from __future__ import annotations

import numpy as np

from learners.dbn._kernels import safe_log


def categorical(p: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Draw one index per row of a probability table.

    Parameters
    ----------
    p : array of shape (n, S), rows summing to one
    rng : np.random.Generator

    Returns
    -------
    int array of shape (n,)
    """
    cdf = np.cumsum(p, axis=1)
    u = rng.random(len(p))[:, None] * cdf[:, -1:]
    return np.minimum((u > cdf).sum(axis=1), p.shape[1] - 1)


def sample_paths(
    startprob: np.ndarray,
    transmat: np.ndarray,
    terminal: np.ndarray,
    n_paths: int,
    max_length: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample joint state paths until they end (terminal draw) or reach ``max_length``.

    Parameters
    ----------
    startprob : array of shape (S,)
    transmat : array of shape (S, S), row-stochastic
    terminal : array of shape (S,)
    n_paths, max_length : int
    rng : np.random.Generator

    Returns
    -------
    paths : int array of shape (n_paths, max_length), -1 after a path's end
    lengths : int array of shape (n_paths,)
    log_prob : array of shape (n_paths,): log P(path) including the terminal term
        (-inf for paths cut at ``max_length`` without ending)
    """
    paths = np.full((n_paths, max_length), -1, dtype=np.intp)
    z = categorical(np.broadcast_to(startprob, (n_paths, len(startprob))), rng)
    log_prob = safe_log(startprob)[z]
    alive = np.ones(n_paths, dtype=bool)
    lengths = np.zeros(n_paths, dtype=np.intp)
    log_a, log_tau, log_cont = safe_log(transmat), safe_log(terminal), safe_log(1.0 - terminal)
    for t in range(max_length):
        paths[alive, t] = z[alive]
        lengths[alive] = t + 1
        stop = alive & (rng.random(n_paths) < terminal[z])
        log_prob[stop] += log_tau[z[stop]]
        alive &= ~stop
        nxt = categorical(transmat[z], rng)
        log_prob[alive] += log_cont[z[alive]] + log_a[z[alive], nxt[alive]]
        z = np.where(alive, nxt, z)
        if not alive.any():
            break
    log_prob[alive] = -np.inf
    return paths, lengths, log_prob


def no_revisit(action_paths: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """True for paths whose action states are all distinct.

    Parameters
    ----------
    action_paths : int array of shape (n, L), -1 padded
    lengths : int array of shape (n,)

    Returns
    -------
    bool array of shape (n,)
    """
    s = np.sort(np.where(action_paths < 0, -np.arange(1, action_paths.shape[1] + 1),
                         action_paths), axis=1)
    dup = (np.diff(s, axis=1) == 0) & (s[:, 1:] >= 0)
    return ~dup.any(axis=1) & (lengths > 0)


def first_occurrences(states: np.ndarray) -> np.ndarray:
    """Indices of the first occurrence of each value, in order (for the fallback path)."""
    _, idx = np.unique(states, return_index=True)
    return np.sort(idx)


def ends_in(paths: np.ndarray, lengths: np.ndarray, n_goal: int,
            final_states: np.ndarray) -> np.ndarray:
    """True for paths whose last goal state is one of ``final_states``.

    Parameters
    ----------
    paths : int array of shape (n, L), joint states z = a * n_goal + g, -1 padded
    lengths : int array of shape (n,)
    n_goal : int
    final_states : int array of shape (n_final,)

    Returns
    -------
    bool array of shape (n,)
    """
    last = paths[np.arange(len(paths)), np.maximum(lengths - 1, 0)] % n_goal
    return np.isin(last, np.asarray(final_states, dtype=int)) & (lengths > 0)


def select_path(paths: np.ndarray, lengths: np.ndarray, log_prob: np.ndarray, n_goal: int,
                final_states: np.ndarray | None = None) -> tuple[int, bool, bool]:
    """The sampled path a trajectory is made of (docs/algorithms.md §3 and §11).

    The most probable path that ended (finite ``log_prob``) and never revisits an
    action state; with ``final_states`` the path must also end in a final goal state
    whenever some such path was sampled. First path on ties.

    Parameters
    ----------
    paths : int array of shape (n, L), -1 padded joint states
    lengths : int array of shape (n,)
    log_prob : array of shape (n,)
    n_goal : int
    final_states : int array of shape (n_final,), optional
        None: no constraint on the last goal state (the rule before §11).

    Returns
    -------
    best : int
        Row of ``paths``.
    valid : bool
        Some sampled path avoids revisits (otherwise dedupe ``paths[best]``).
    reaches_final : bool
        The chosen path ends in ``final_states`` (True without ``final_states``).
    """
    a_paths = np.where(paths >= 0, paths // n_goal, -1)
    ok = no_revisit(a_paths, lengths) & np.isfinite(log_prob)
    reaches = True
    if final_states is not None:
        in_f = ok & ends_in(paths, lengths, n_goal, final_states)
        reaches = bool(in_f.any())
        if reaches:
            ok = in_f
    pool = ok if ok.any() else np.isfinite(log_prob)
    if not pool.any():
        pool = np.ones(len(paths), dtype=bool)
    best = int(np.argmax(np.where(pool, log_prob, -np.inf)))
    return best, bool(ok.any()), reaches


__all__ = ["categorical", "ends_in", "first_occurrences", "no_revisit", "sample_paths",
           "select_path"]
