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


__all__ = ["categorical", "first_occurrences", "no_revisit", "sample_paths"]
