"""Small geometry helpers: poses to arrays, covariances to ellipsoids."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

#: Ellipsoid half sizes are this many standard deviations.
N_SIGMA = 1.0


def transform_points(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Map points from a cloud's origin frame into its parent frame.

    Parameters
    ----------
    points : array of shape (n, 3)
    pose : array of shape (7,)
        x, y, z, qx, qy, qz, qw of the cloud origin.

    Returns
    -------
    array of shape (n, 3), float32
    """
    if not pose[:6].any() and pose[6] == 1.0:  # identity (cheaper than np.allclose)
        return np.asarray(points, dtype=np.float32)
    rot = Rotation.from_quat(pose[3:]).as_matrix()
    return (points @ rot.T + pose[:3]).astype(np.float32)


def covariance_ellipsoids(
    covs: np.ndarray, n_sigma: float = N_SIGMA
) -> tuple[np.ndarray, np.ndarray]:
    """Half sizes and orientations of the ellipsoids of 3x3 covariances.

    Parameters
    ----------
    covs : array of shape (n, 3, 3)
        Symmetric covariances (m^2). Negative eigenvalues (round-off) are clipped.
    n_sigma : float
        Half sizes are ``n_sigma`` standard deviations.

    Returns
    -------
    half_sizes : array of shape (n, 3)
    quaternions : array of shape (n, 4)
        x, y, z, w of the rotation whose columns are the principal axes.
    """
    covs = np.asarray(covs, dtype=float).reshape(-1, 3, 3)
    sym = 0.5 * (covs + np.swapaxes(covs, 1, 2))
    vals, vecs = np.linalg.eigh(sym)
    det = np.linalg.det(vecs)
    vecs[:, :, 2] *= np.where(det < 0, -1.0, 1.0)[:, None]
    half = n_sigma * np.sqrt(np.clip(vals, 0.0, None))
    quats = Rotation.from_matrix(vecs).as_quat()
    return half, quats
