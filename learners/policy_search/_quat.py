"""Sign-only quaternion helpers (x, y, z, w) of the search distribution and update.

Unlike :func:`learners.quaternion.align_hemisphere`, which also re-normalises, these
only flip signs: the update is a pure function of the logged samples, and
``kflog reupdate`` reproduces it bit for bit. Everything else comes from
:mod:`learners.quaternion`."""

from __future__ import annotations

import numpy as np

from learners.quaternion import normalize_poses


def align_hemisphere(quats: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Flip quaternions whose dot product with ``reference`` is negative.

    Parameters
    ----------
    quats : array of shape (n, 4)
    reference : array of shape (4,)

    Returns
    -------
    array of shape (n, 4)
    """
    q = np.asarray(quats, dtype=float)
    sign = np.where(q @ np.asarray(reference, dtype=float) < 0.0, -1.0, 1.0)
    return q * sign[:, None]


def weighted_mean_pose(poses: np.ndarray, weights: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Weighted mean of poses: positions linearly, quaternions aligned then re-normalised.

    Parameters
    ----------
    poses : array of shape (n, 7)
    weights : array of shape (n,), summing to 1
    reference : array of shape (4,)
        Quaternion defining the hemisphere (the old mean's orientation).

    Returns
    -------
    array of shape (7,)
    """
    p = np.asarray(poses, dtype=float)
    w = np.asarray(weights, dtype=float)
    q = align_hemisphere(p[:, 3:7], reference)
    mean = np.concatenate([w @ p[:, :3], w @ q])
    return normalize_poses(mean)
