"""Unit-quaternion helpers shared by the learners (x, y, z, w order, scalar last).

docs/algorithms.md §2.1: quaternions are put in one hemisphere before a Gaussian is fitted,
and poses built from means are re-normalised. ``q`` and ``-q`` are the same rotation;
every function here is invariant to that sign unless it says otherwise.
"""

from __future__ import annotations

import numpy as np

#: Quaternion norms below this are refused (they carry no rotation).
MIN_NORM = 1e-9


def normalize(q: np.ndarray) -> np.ndarray:
    """Scale quaternions to unit norm.

    Parameters
    ----------
    q : array of shape (4,) or (n, 4)

    Returns
    -------
    array of the same shape, each row of unit norm.

    Raises
    ------
    ValueError
        If a quaternion has (near) zero norm.
    """
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < MIN_NORM):
        bad = int(np.argmin(n.reshape(-1)))
        raise ValueError(f"quaternion {bad} has zero norm and cannot be normalised")
    return q / n


def canonical(q: np.ndarray) -> np.ndarray:
    """Pick the sign of each quaternion so that its largest-magnitude component is positive.

    Parameters
    ----------
    q : array of shape (4,) or (n, 4)

    Returns
    -------
    array of the same shape: a deterministic representative of ``{q, -q}``.
    """
    q = np.asarray(q, dtype=float)
    idx = np.argmax(np.abs(q), axis=-1)
    s = np.sign(np.take_along_axis(q, idx[..., None], axis=-1))
    s[s == 0] = 1.0
    return q * s


def average(q: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Weighted mean rotation (Markley et al. 2007): top eigenvector of sum w q q^T.

    Parameters
    ----------
    q : array of shape (n, 4)
        Quaternions; their signs do not matter.
    weights : array of shape (n,), optional
        Non-negative weights (uniform when None).

    Returns
    -------
    array of shape (4,): unit quaternion, in the hemisphere of the weighted majority
    (``canonical`` sign when the data leave it undetermined).
    """
    q = normalize(np.atleast_2d(q))
    w = np.ones(len(q)) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (len(q),) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError(f"weights must be {len(q)} non-negative values with a positive sum")
    m = (q * w[:, None]).T @ q
    _, vecs = np.linalg.eigh(m)
    mean = canonical(vecs[:, -1])
    if np.sum(w * (q @ mean)) < 0:
        mean = -mean
    return mean


def align_hemisphere(
    q: np.ndarray, reference: np.ndarray | None = None, *, normalise: bool = True
) -> np.ndarray:
    """Flip signs so every quaternion has a non-negative dot product with ``reference``.

    Parameters
    ----------
    q : array of shape (n, 4) or (4,)
    reference : array of shape (4,), optional
        Defaults to ``average(q)``, which is deterministic.
    normalise : bool
        True (the DBN): scale ``q`` and ``reference`` to unit norm first. False (the
        policy search's distribution and update): only flip signs and use ``reference``
        as given, so the update stays a pure function of the logged samples and
        ``kflog reupdate`` reproduces it bit for bit.

    Returns
    -------
    array of the same shape as ``q``; rows of unit norm when ``normalise``.
    """
    q = np.asarray(q, dtype=float)
    if normalise:
        q2 = normalize(np.atleast_2d(q))
        ref = average(q2) if reference is None else normalize(np.asarray(reference, dtype=float))
    else:
        q2 = np.atleast_2d(q)
        ref = average(q2) if reference is None else np.asarray(reference, dtype=float)
    s = np.where(q2 @ ref < 0, -1.0, 1.0)
    out = q2 * s[:, None]
    return out.reshape(q.shape)


def angle(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Rotation angle between quaternions, in radians in [0, pi].

    Parameters
    ----------
    q0, q1 : arrays of shape (..., 4), broadcastable

    Returns
    -------
    array of shape (...)
    """
    d = np.abs(np.sum(normalize(q0) * normalize(q1), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc.

    Parameters
    ----------
    q0, q1 : arrays of shape (4,)
    t : float or array of shape (k,), in [0, 1]

    Returns
    -------
    array of shape (4,) for scalar ``t``, else (k, 4); unit quaternions.
    """
    q0 = normalize(q0)
    q1 = normalize(q1)
    scalar = np.ndim(t) == 0
    t = np.atleast_1d(np.asarray(t, dtype=float))[:, None]
    d = float(q0 @ q1)
    if d < 0:
        q1, d = -q1, -d
    if d > 1.0 - 1e-9:
        out = normalize(q0 + t * (q1 - q0))
    else:
        th = np.arccos(d)
        out = (np.sin((1 - t) * th) * q0 + np.sin(t * th) * q1) / np.sin(th)
    return out[0] if scalar else out


def interpolate_poses(p0: np.ndarray, p1: np.ndarray, n_steps: int) -> np.ndarray:
    """Straight-line pose path: position linear, orientation slerp (docs/algorithms.md §3).

    Parameters
    ----------
    p0, p1 : arrays of shape (7,): x, y, z, qx, qy, qz, qw
    n_steps : int
        Number of poses returned, endpoints included (>= 2).

    Returns
    -------
    array of shape (n_steps, 7)
    """
    if n_steps < 2:
        raise ValueError(f"n_steps must be >= 2 (got {n_steps})")
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    t = np.linspace(0.0, 1.0, n_steps)
    pos = p0[:3] + t[:, None] * (p1[:3] - p0[:3])
    return np.hstack([pos, slerp(p0[3:], p1[3:], t)])


def normalize_poses(x: np.ndarray) -> np.ndarray:
    """Re-normalise the quaternion part of poses.

    Parameters
    ----------
    x : array of shape (n, 7) or (7,)

    Returns
    -------
    array of the same shape.
    """
    x = np.array(x, dtype=float)
    x[..., 3:] = normalize(x[..., 3:])
    return x


__all__ = [
    "align_hemisphere",
    "angle",
    "average",
    "canonical",
    "interpolate_poses",
    "normalize",
    "normalize_poses",
    "slerp",
]
