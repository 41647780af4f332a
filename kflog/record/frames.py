"""How a recording places the scene's frames: the robot's own account, the hand frame.

Used by every writer of a session log (demonstrations, ``kflog execute``, repairs).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def hand_poses(tcp_poses: np.ndarray, offset: float) -> np.ndarray:
    """Poses of the hand frame from tool-centre-point poses ``offset`` m along its z axis.

    Parameters
    ----------
    tcp_poses : array of shape (n, 7)
        Tool poses (x, y, z, qx, qy, qz, qw); the hand has the same orientation.
    offset : float
        Distance (m) from the hand origin to the tool centre point along the hand's z.

    Returns
    -------
    array of shape (n, 7)
    """
    p = np.asarray(tcp_poses, dtype=float).reshape(-1, 7)
    x, y, z, w = p[:, 3], p[:, 4], p[:, 5], p[:, 6]
    z_axis = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)
    out = p.copy()
    out[:, :3] -= offset * z_axis
    return out


def scene_frames(env: object) -> tuple[np.ndarray | None, np.ndarray | None, float | None]:
    """What a robot says about its frames: the arguments of :meth:`RepairLog.frames`.

    The simulation (:class:`kflog.sim.PandaTaskEnv`) knows the object's pose in the world,
    its camera's (``camera.world_T_camera``) and its tool offset; another robot gives its
    ``object_pose_world`` when it has one, else nothing (None).
    """
    obj = getattr(env, "object_pose_world", None)
    obj = None if obj is None else np.asarray(obj, dtype=float)
    world_T_camera = getattr(getattr(env, "camera", None), "world_T_camera", None)
    camera = None
    if world_T_camera is not None:
        m = np.asarray(world_T_camera, dtype=float)
        camera = np.concatenate([m[:3, 3], Rotation.from_matrix(m[:3, :3]).as_quat()])
    from kflog.sim import TCP_OFFSET, PandaTaskEnv

    return obj, camera, float(TCP_OFFSET) if isinstance(env, PandaTaskEnv) else None
