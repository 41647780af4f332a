"""The PI2-ES-Cov update shared by both methods (docs/algorithms.md §7).

``update`` is a pure function of the old distribution, the rollout parameters and
their returns (plus h and the floor), so an offline re-run on logged values gives
bitwise the same result (``kflog reupdate``).
"""

from __future__ import annotations

import numpy as np

from learners.policy_search._quat import weighted_mean_pose
from learners.policy_search.defaults import COVARIANCE_FLOOR, H
from learners.policy_search.distribution import POSE_DIM, SearchDistribution
from learners.quaternion import align_hemisphere

#: Smallest return difference that counts (units of the [0, 250] scale). Min-max
#: normalisation would otherwise blow float noise between rollouts that all reached the
#: same goal state (returns 145.0 and 145.0000001) up to the full eagerness h.
RETURN_RESOLUTION = 1.0


def rollout_weights(returns: np.ndarray, h: float = H) -> np.ndarray:
    """P_k = exp(h (R_k - min R) / max(max R - min R, RETURN_RESOLUTION)) / sum.

    Uniform when all returns are equal; differences below ``RETURN_RESOLUTION`` get
    proportionally less eagerness.

    Parameters
    ----------
    returns : array of shape (K,)
    h : float
        Eagerness, > 0.

    Returns
    -------
    array of shape (K,), summing to 1.
    """
    r = np.asarray(returns, dtype=float)
    if r.ndim != 1 or r.size == 0:
        raise ValueError(f"returns must be a non-empty 1-D array (got shape {r.shape})")
    if not np.all(np.isfinite(r)):
        raise ValueError(f"returns must be finite (got {r.tolist()})")
    span = r.max() - r.min()
    if span <= 0.0:
        return np.full(r.size, 1.0 / r.size)
    e = np.exp(h * (r - r.min()) / max(span, RETURN_RESOLUTION))
    return e / e.sum()


def floor_covariance(cov: np.ndarray, floor: float) -> np.ndarray:
    """Raise every eigenvalue of a symmetric matrix to at least ``floor``.

    Parameters
    ----------
    cov : array of shape (d, d)
    floor : float
        Minimum variance along any direction, >= 0.

    Returns
    -------
    array of shape (d, d), symmetric.
    """
    sym = 0.5 * (cov + cov.T)
    vals, vecs = np.linalg.eigh(sym)
    out = (vecs * np.maximum(vals, floor)) @ vecs.T
    return 0.5 * (out + out.T)


def ceil_covariance(cov: np.ndarray, ceiling: np.ndarray) -> np.ndarray:
    """Shrink ``cov`` so that ``ceiling - cov`` is positive semi-definite.

    In the coordinates whitened by ``ceiling`` (Cholesky factor L), eigenvalues of
    ``L^-1 cov L^-T`` above 1 are set to 1.

    Parameters
    ----------
    cov, ceiling : arrays of shape (d, d); ceiling positive definite

    Returns
    -------
    array of shape (d, d), symmetric.
    """
    chol = np.linalg.cholesky(ceiling)
    inv = np.linalg.inv(chol)
    white = inv @ (0.5 * (cov + cov.T)) @ inv.T
    vals, vecs = np.linalg.eigh(0.5 * (white + white.T))
    out = chol @ ((vecs * np.minimum(vals, 1.0)) @ vecs.T) @ chol.T
    return 0.5 * (out + out.T)


def update(
    distribution: SearchDistribution,
    samples: np.ndarray,
    returns: np.ndarray,
    h: float = H,
    cov_floor: float = COVARIANCE_FLOOR,
    cov_ceiling: np.ndarray | None = None,
) -> tuple[SearchDistribution, np.ndarray]:
    """One PI2-ES-Cov update.

    mu <- sum_k P_k theta_k (quaternions hemisphere-aligned to the old mean, averaged,
    re-normalised); Sigma <- sum_k P_k (theta_k - mu_old)(theta_k - mu_old)^T,
    shrunk below ``cov_ceiling`` (if given), then floored.

    The ceiling (the loop passes the initial exploration covariance) matters for
    BO-PI2: UCB prefers candidates far from the data, i.e. in the tails of the
    Gaussian, and a covariance re-estimated from them grows every episode.

    Parameters
    ----------
    distribution : SearchDistribution
        The distribution the rollouts were drawn around.
    samples : array of shape (K, 7)
        Rollout parameters theta_k.
    returns : array of shape (K,)
        Their returns R_k.
    h : float
    cov_floor : float
    cov_ceiling : array of shape (7, 7), optional

    Returns
    -------
    new_distribution : SearchDistribution
    weights : array of shape (K,)
    """
    theta = np.asarray(samples, dtype=float)
    if theta.ndim != 2 or theta.shape[1] != POSE_DIM:
        raise ValueError(f"samples must have shape (K, 7) (got {theta.shape})")
    if theta.shape[0] != np.asarray(returns).size:
        raise ValueError(
            f"{theta.shape[0]} samples but {np.asarray(returns).size} returns; need one each"
        )
    weights = rollout_weights(returns, h)
    old = distribution.mean
    aligned = theta.copy()
    aligned[:, 3:7] = align_hemisphere(theta[:, 3:7], old[3:7], normalise=False)
    new_mean = weighted_mean_pose(aligned, weights, old[3:7])
    diff = aligned - old
    cov = (diff * weights[:, None]).T @ diff
    if cov_ceiling is not None:
        cov = ceil_covariance(cov, np.asarray(cov_ceiling, dtype=float))
    new = SearchDistribution(new_mean, floor_covariance(cov, cov_floor))
    return new, weights
