"""Small pose helpers shared by the simulation: poses are arrays (x, y, z, qx, qy, qz, qw).

Quaternions are returned in the hemisphere of ``REFERENCE_QUAT`` (fingers pointing
down), i.e. with ``qx >= 0``: every tool orientation of the tasks is far from the
hemisphere boundary, so logged quaternions never flip sign along a motion (a
``w >= 0`` rule would, since those orientations have ``w`` close to 0).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

#: Fingers pointing straight down (x, y, z, w): the hemisphere reference.
REFERENCE_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


def canonical_quat(q: np.ndarray) -> np.ndarray:
    """Quaternion(s) of shape (..., 4) flipped into the hemisphere of ``REFERENCE_QUAT``."""
    q = np.array(q, dtype=float)
    sign = np.where(q @ REFERENCE_QUAT < 0, -1.0, 1.0)
    return q * sign[..., None] if q.ndim > 1 else q * sign


def pose_to_matrix(pose: np.ndarray) -> np.ndarray:
    """Return the 4x4 homogeneous matrix of a pose of shape (7,)."""
    pose = np.asarray(pose, dtype=float)
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(pose[3:7]).as_matrix()
    m[:3, 3] = pose[:3]
    return m


def matrix_to_pose(m: np.ndarray) -> np.ndarray:
    """Return the pose of shape (7,) of a 4x4 homogeneous matrix (canonical quaternion)."""
    q = canonical_quat(Rotation.from_matrix(m[:3, :3]).as_quat())
    return np.concatenate([m[:3, 3], q])


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the pose a * b (b expressed in a's frame), both of shape (7,)."""
    return matrix_to_pose(pose_to_matrix(a) @ pose_to_matrix(b))


def invert(a: np.ndarray) -> np.ndarray:
    """Return the inverse of a pose of shape (7,)."""
    return matrix_to_pose(np.linalg.inv(pose_to_matrix(a)))


def transform_points(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a 4x4 matrix to points of shape (n, 3); returns shape (n, 3)."""
    return pts @ m[:3, :3].T + m[:3, 3]


def transform_poses(m: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Apply the 4x4 rigid transform ``m`` to poses of shape (n, 7); returns shape (n, 7)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 7)
    pos = poses[:, :3] @ m[:3, :3].T + m[:3, 3]
    q = (Rotation.from_matrix(m[:3, :3]) * Rotation.from_quat(poses[:, 3:7])).as_quat()
    return np.concatenate([pos, q], axis=1)


def quat_z_axis(q: np.ndarray) -> np.ndarray:
    """Third column of the rotation matrix of quaternion ``q`` (x, y, z, w), shape (3,)."""
    x, y, z, w = q
    return np.array([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)])


def tool_quat(pitch_deg: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    """Orientation (qx, qy, qz, qw) of the Panda hand in the object frame.

    ``pitch_deg = 0`` points the fingers straight down (-z) with the fingers closing
    along y; positive pitch tilts the fingertips towards +x (90 points them along +x).
    ``yaw_deg`` then turns the hand about the vertical axis.
    """
    down = Rotation.from_quat([1.0, 0.0, 0.0, 0.0])
    r = Rotation.from_euler("z", yaw_deg, degrees=True) * Rotation.from_euler(
        "y", -pitch_deg, degrees=True
    ) * down
    q = r.as_quat()
    return canonical_quat(q)


def interpolate(a: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Straight-line interpolation between poses a and b (shape (7,)) at fractions s.

    Position is linear, orientation slerp. Returns shape (len(s), 7).
    """
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    pos = a[None, :3] + s[:, None] * (b[:3] - a[:3])[None, :]
    slerp = Slerp([0.0, 1.0], Rotation.from_quat(np.stack([a[3:7], b[3:7]])))
    return np.concatenate([pos, slerp(s).as_quat()], axis=1)


def angle_between(qa: np.ndarray, qb: np.ndarray) -> float:
    """Rotation angle (rad) between two quaternions of shape (4,)."""
    d = abs(float(np.dot(qa / np.linalg.norm(qa), qb / np.linalg.norm(qb))))
    return 2.0 * float(np.arccos(min(1.0, d)))
