"""Gaussian emission densities and their weighted M-step, vectorised over states."""

from __future__ import annotations

import numpy as np

COVARIANCE_TYPES = frozenset({"full", "diag"})

_LOG_2PI = float(np.log(2.0 * np.pi))


def full_covars(covars: np.ndarray, covariance_type: str) -> np.ndarray:
    """Expand covariances to full matrices.

    Parameters
    ----------
    covars : array of shape (K, d, d) ("full") or (K, d) ("diag")
    covariance_type : "full" or "diag"

    Returns
    -------
    array of shape (K, d, d)
    """
    if covariance_type == "diag":
        return np.stack([np.diag(c) for c in covars])
    return np.asarray(covars, dtype=float)


def log_density(
    x: np.ndarray, means: np.ndarray, covars: np.ndarray, covariance_type: str
) -> np.ndarray:
    """Log N(x_n; mu_k, S_k) for every observation and state.

    The one Gaussian log density of the learners: the DBN's emissions and the POMRP
    reward's goal likelihoods (:func:`learners.reward.gaussian_loglik`) both use it.
    The full case solves L z = x - mu with the Cholesky factor L of each S_k (batched
    over states) and adds ``maha + logdet + d log 2 pi`` in that order, so the rewards
    of recorded repair runs reproduce bit for bit.

    Parameters
    ----------
    x : array of shape (N, d)
    means : array of shape (K, d)
    covars : array of shape (K, d, d) ("full") or (K, d) ("diag")
    covariance_type : "full" or "diag"

    Returns
    -------
    array of shape (N, K)
    """
    d = x.shape[1]
    diff = x[None, :, :] - means[:, None, :]  # (K, N, d)
    if covariance_type == "diag":
        maha = np.einsum("knd,kd->nk", diff * diff, 1.0 / covars)
        logdet = np.sum(np.log(covars), axis=1)
        return -0.5 * (d * _LOG_2PI + logdet[None, :] + maha)
    chol = np.linalg.cholesky(covars)  # (K, d, d)
    z = np.linalg.solve(chol, np.swapaxes(diff, 1, 2))  # (K, d, N)
    maha = np.sum(z * z, axis=1)  # (K, N)
    logdet = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)  # (K,)
    return np.ascontiguousarray((-0.5 * (maha + logdet[:, None] + d * _LOG_2PI)).T)


def weighted_fit(
    x: np.ndarray,
    weights: np.ndarray,
    covariance_type: str,
    reg_covar: float,
    old_means: np.ndarray,
    old_covars: np.ndarray,
    min_weight: float = 1e-8,
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted Gaussian M-step, reg_covar added to each covariance's diagonal.

    A state whose total weight is below ``min_weight`` keeps its old parameters.

    Parameters
    ----------
    x : array of shape (N, d)
    weights : array of shape (N, K): responsibilities
    covariance_type : "full" or "diag"
    reg_covar : float
    old_means : array of shape (K, d)
    old_covars : array of shape (K, d, d) or (K, d)
    min_weight : float

    Returns
    -------
    means : array of shape (K, d)
    covars : array of shape (K, d, d) or (K, d)
    """
    nk = weights.sum(axis=0)  # (K,)
    ok = nk > min_weight
    safe = np.where(ok, nk, 1.0)
    means = (weights.T @ x) / safe[:, None]
    diff = x[None, :, :] - means[:, None, :]  # (K, N, d)
    if covariance_type == "diag":
        covars = np.einsum("nk,knd->kd", weights, diff * diff) / safe[:, None] + reg_covar
    else:
        covars = np.einsum("nk,kni,knj->kij", weights, diff, diff) / safe[:, None, None]
        covars = covars + reg_covar * np.eye(x.shape[1])[None]
    means = np.where(ok[:, None], means, old_means)
    keep = ok.reshape((-1,) + (1,) * (covars.ndim - 1))
    return means, np.where(keep, covars, old_covars)


def n_covariance_params(d: int, covariance_type: str) -> int:
    """Free parameters of one covariance matrix of dimension d."""
    return d if covariance_type == "diag" else d * (d + 1) // 2


__all__ = [
    "COVARIANCE_TYPES",
    "full_covars",
    "log_density",
    "n_covariance_params",
    "weighted_fit",
]
