"""Small quaternion helpers (x, y, z, w) used by the search distribution."""

from __future__ import annotations

import numpy as np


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


def normalise_poses(poses: np.ndarray) -> np.ndarray:
    """Re-normalise the quaternion part of poses of shape (n, 7) (or (7,))."""
    p = np.array(poses, dtype=float)
    q = p[..., 3:7]
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-9):
        raise ValueError("a pose's quaternion part has norm ~0 and cannot be normalised")
    p[..., 3:7] = q / norm
    return p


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
    return normalise_poses(mean)


def angle_between(q1: np.ndarray, q2: np.ndarray) -> float:
    """Rotation angle (rad, in [0, pi]) between two unit quaternions."""
    d = abs(float(np.dot(q1, q2)) / (np.linalg.norm(q1) * np.linalg.norm(q2)))
    return float(2.0 * np.arccos(min(1.0, d)))
