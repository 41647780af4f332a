"""The search's pose mean (x, y, z, qx, qy, qz, qw) for the update.

Quaternions are only sign-flipped into the old mean's hemisphere
(:func:`learners.quaternion.align_hemisphere` with ``normalise=False``), never
re-normalised one by one: the update is a pure function of the logged samples, and
``kflog reupdate`` reproduces it bit for bit. Everything else comes from
:mod:`learners.quaternion`."""

from __future__ import annotations

import numpy as np

from learners.quaternion import align_hemisphere, normalize_poses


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
    q = align_hemisphere(p[:, 3:7], reference, normalise=False)
    mean = np.concatenate([w @ p[:, :3], w @ q])
    return normalize_poses(mean)
