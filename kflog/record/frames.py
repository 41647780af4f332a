"""How a recording places the scene's frames: the robot's own account, the hand frame,
the links of its URDF.

Used by every writer of a session log (demonstrations, ``kflog execute``, repairs).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from scipy.spatial.transform import Rotation

from kflog.urdf import RobotModel, matrix_to_pose
from schemas import FrameTransform, JointState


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


class LinkFrames:
    """The ``/tf`` of a robot's URDF links, from its joint states.

    Every URDF joint gives ``parent link -> child link``; the root link hangs below
    ``base_frame`` at ``base_pose``. Fixed joints and the base are written once
    (:meth:`static`, t = 0), movable ones at every joint-state sample (:meth:`moving`).

    Parameters
    ----------
    model : RobotModel
    base_frame : str
        The frame the root link is placed in (kflog's ``world``).
    base_pose : array of shape (7,), optional
        Pose of the root link in ``base_frame`` (default identity).
    skip_children : iterable of str
        Links whose frame the log already places another way (the hand frame that
        follows the end-effector stream, ``object -> panda_hand``), so no frame gets
        two parents.
    """

    def __init__(self, model: RobotModel, *, base_frame: str = "world",
                 base_pose: np.ndarray | None = None, skip_children: Iterable[str] = ()) -> None:
        self.model = model
        self.base_frame = base_frame
        self.base_pose = (np.array([0.0, 0, 0, 0, 0, 0, 1]) if base_pose is None
                          else np.asarray(base_pose, dtype=float))
        self.skip = frozenset(skip_children)

    def _msgs(self, pairs: list) -> list[FrameTransform]:
        out = []
        for joint, m in pairs:
            if joint.child in self.skip:
                continue
            p = matrix_to_pose(m)
            out.append(FrameTransform(parent_frame_id=joint.parent, child_frame_id=joint.child,
                                      translation=p[:3].tolist(), rotation=p[3:].tolist()))
        return out

    def static(self) -> list[FrameTransform]:
        """``base_frame -> root`` and every fixed joint's transform."""
        base = FrameTransform(parent_frame_id=self.base_frame, child_frame_id=self.model.root,
                              translation=self.base_pose[:3].tolist(),
                              rotation=self.base_pose[3:].tolist())
        return [base, *self._msgs(self.model.link_transforms([], [], moving=False))]

    def moving(self, joints: JointState) -> list[FrameTransform]:
        """The movable joints' transforms at ``joints``."""
        return self._msgs(self.model.link_transforms(list(joints.names), joints.positions))


def robot_links(env: object, hand_offset: float | None = None) -> LinkFrames | None:
    """The :class:`LinkFrames` of a robot that names its URDF (``urdf_path``), or None.

    ``base_pose_world`` (7,), when the robot has it, places the root link in the world.
    With a ``hand_offset`` (:func:`scene_frames`) the hand frame is left to the
    end-effector stream's ``object -> panda_hand``.
    """
    path = getattr(env, "urdf_path", None)
    if not path:
        return None
    from kflog.constants import Frame

    base = getattr(env, "base_pose_world", None)
    return LinkFrames(RobotModel.from_urdf(path), base_frame=Frame.WORLD.value,
                      base_pose=None if base is None else np.asarray(base, dtype=float),
                      skip_children=() if hand_offset is None else (Frame.END_EFFECTOR.value,))
