"""Initialisation of the DBN from Gaussian mixtures (docs/algorithms.md §2.5).

Mixtures (``n_init`` restarts, best kept) are fitted on the pooled action and the
pooled goal observations; their hard assignments give counts for the priors,
transitions and terminal probabilities, plus Dirichlet pseudo-counts. States are
relabelled by the mean relative time at which their members occur, so state 0 is
the one seen first on average (a deterministic, readable order).
"""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture


def mixture_labels(
    x: np.ndarray,
    n_components: int,
    covariance_type: str,
    reg_covar: float,
    n_init: int,
    seed: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Fit a Gaussian mixture and return its parameters, hard labels and BIC.

    Parameters
    ----------
    x : array of shape (N, d)
    n_components : int, <= N
    covariance_type : "full" or "diag"
    reg_covar : float
    n_init : int
    seed : int

    Returns
    -------
    means : array of shape (K, d)
    covars : array of shape (K, d, d) or (K, d)
    labels : int array of shape (N,)
    bic : float, the mixture's Bayesian information criterion on ``x``
    """
    gm = GaussianMixture(
        n_components=n_components,
        covariance_type=covariance_type,
        reg_covar=reg_covar,
        n_init=n_init,
        random_state=seed,
        max_iter=200,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        labels = gm.fit(x).predict(x)
    return gm.means_.copy(), gm.covariances_.copy(), labels, float(gm.bic(x))


def temporal_labels(
    x: np.ndarray,
    rel_time: np.ndarray,
    n_components: int,
    covariance_type: str,
    reg_covar: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Left-to-right initialisation: keyframe i of m goes to state round(i/(m-1) (K-1)).

    **Decision**: keyframe demonstrations are ordered, so the keyframe's relative
    position in its demonstration is a strong cue to its action state (the keyframe
    HMMs of Akgun et al. are left-to-right). With ~6 demonstrations a mixture on the
    pooled poses often merges two neighbouring keyframes and spends a component on
    one odd demonstration; this initialisation is tried beside the mixtures and the
    EM run with the higher log-likelihood is kept.

    Parameters
    ----------
    x : array of shape (N, d)
    rel_time : array of shape (N,), in [0, 1]
    n_components : int
    covariance_type : "full" or "diag"
    reg_covar : float

    Returns
    -------
    Same as :func:`mixture_labels` (the BIC entry is NaN).
    """
    labels = np.rint(rel_time * (n_components - 1)).astype(int)
    d = x.shape[1]
    pooled = np.var(x, axis=0) + reg_covar
    means = np.empty((n_components, d))
    covars = np.empty((n_components, d, d)) if covariance_type == "full" else np.empty(
        (n_components, d))
    for k in range(n_components):
        members = x[labels == k]
        means[k] = members.mean(axis=0) if len(members) else x.mean(axis=0)
        var = members.var(axis=0) + reg_covar if len(members) > 1 else pooled
        if covariance_type == "full":
            covars[k] = (np.cov(members.T) + reg_covar * np.eye(d) if len(members) > 1
                         else np.diag(pooled))
        else:
            covars[k] = var
    return means, covars, labels, float("nan")


def select_goal_states(
    y: np.ndarray,
    candidates: list[int],
    covariance_type: str,
    reg_covar: float,
    n_init: int,
    seed: int,
) -> tuple[int, dict[int, float], tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """Number of goal states by the BIC of a Gaussian mixture on the goal observations.

    **Decision** (docs/algorithms.md §2.5; the paper picks l_G by hand): the BIC of the whole
    DBN is dominated by its l_A l_G (l_A + l_G - 1) transition parameters, most of
    them set by pseudo-counts, and with ~36 keyframes it always picks the smallest
    l_G. Goal states are clusters of object observations, so the mixture's BIC on the
    pooled goal observations chooses l_G; the DBN is then fitted once.

    Parameters
    ----------
    y : array of shape (N, d)
    candidates : list of int, each <= N

    Returns
    -------
    best : int
    bic : dict candidate -> BIC
    mixture : ``mixture_labels`` output for ``best``
    """
    fits = {g: mixture_labels(y, g, covariance_type, reg_covar, n_init, seed) for g in candidates}
    bic = {g: f[3] for g, f in fits.items()}
    best = min(bic, key=lambda g: (bic[g], g))
    return best, bic, fits[best]


def time_order(labels: np.ndarray, rel_time: np.ndarray, n_states: int) -> np.ndarray:
    """Permutation that sorts states by the mean relative time of their members.

    Parameters
    ----------
    labels : int array of shape (N,)
    rel_time : array of shape (N,), in [0, 1]
    n_states : int

    Returns
    -------
    order : int array of shape (n_states,): ``order[new] = old``; empty states go last.
    """
    counts = np.bincount(labels, minlength=n_states)
    sums = np.bincount(labels, weights=rel_time, minlength=n_states)
    mean_t = np.where(counts > 0, sums / np.maximum(counts, 1), 2.0)
    return np.argsort(mean_t, kind="stable")


def count_params(
    a_labels: list[np.ndarray],
    g_labels: list[np.ndarray],
    n_action: int,
    n_goal: int,
    pseudo_count: float,
) -> dict[str, np.ndarray]:
    """Priors, transitions and terminal probabilities from hard state sequences.

    Parameters
    ----------
    a_labels, g_labels : lists of int arrays of shape (m_i,)
    n_action, n_goal : int
    pseudo_count : float, > 0

    Returns
    -------
    dict with startprob_action (l_A,), startprob_goal (l_G,), transmat_action
    (l_A, l_G, l_A), transmat_goal (l_A, l_G, l_G), terminal (l_A, l_G).
    """
    pa = np.full(n_action, pseudo_count)
    pg = np.full(n_goal, pseudo_count)
    ta = np.full((n_action, n_goal, n_action), pseudo_count)
    tg = np.full((n_action, n_goal, n_goal), pseudo_count)
    n_seq = len(a_labels)
    rate = n_seq / max(1, sum(len(a) for a in a_labels))  # mean end rate (see _mstep)
    ends = np.full((n_action, n_goal), 2.0 * pseudo_count * rate)
    occ = np.full((n_action, n_goal), 2.0 * pseudo_count)
    for a, g in zip(a_labels, g_labels, strict=True):
        pa[a[0]] += 1
        pg[g[0]] += 1
        np.add.at(ta, (a[:-1], g[:-1], a[1:]), 1.0)
        np.add.at(tg, (a[:-1], g[:-1], g[1:]), 1.0)
        np.add.at(occ, (a, g), 1.0)
        ends[a[-1], g[-1]] += 1
    return {
        "startprob_action": pa / pa.sum(),
        "startprob_goal": pg / pg.sum(),
        "transmat_action": ta / ta.sum(axis=2, keepdims=True),
        "transmat_goal": tg / tg.sum(axis=2, keepdims=True),
        "terminal": ends / occ,
    }


__all__ = [
    "count_params",
    "mixture_labels",
    "select_goal_states",
    "temporal_labels",
    "time_order",
]
