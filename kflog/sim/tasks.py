"""The four tasks of the paper: objects, start states, success tests, expert keyframes.

Every pose here is in the OBJECT frame: origin at the centre of the object's bottom on
the table, x pointing away from the robot, z up. The end-effector pose is the tool
centre point (TCP): the Panda hand frame moved ``TCP_OFFSET`` along its z axis, i.e.
the end of the closed fingertips. Orientations come from :func:`tool_quat` (pitch 0 =
fingers pointing down).

Keyframe indices are 0-based in code. The paper's action states are 1-based, so the
paper's "state 3" is keyframe index 2 here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib.resources import files

import numpy as np

from kflog.constants import TASK_NAMES
from kflog.sim._geometry import pose_to_matrix, tool_quat

#: Distance (m) from the Panda hand frame to the tool centre point along the hand z axis.
TCP_OFFSET = 0.11


def _kf(x: float, y: float, z: float, pitch: float = 0.0) -> list[float]:
    return [x, y, z, *tool_quat(pitch).tolist()]


@dataclass(frozen=True)
class TaskSpec:
    """Everything that defines one task.

    Attributes
    ----------
    name : str
        Task name, e.g. ``"close-box-1"``.
    object_name : str
        Name of the object (URDF file stem in ``kflog/sim/assets``).
    object_position : tuple of float
        World position (m) of the object frame origin; the object frame is rotated by
        ``object_yaw`` (rad) about world z.
    joint_name : str
        The object's articulated joint (lid hinge in rad, drawer slide in m).
    start_q, start_jitter : float
        Start joint position and the half-width of its seeded uniform jitter.
    goal_q : float
        Joint position at full progress (progress = (q - start) / (goal - start), clipped).
    success_q : float
        Physical success test: ``q >= success_q`` if ``goal_q > start_q`` else ``q <= success_q``.
    joint_friction : float
        Holding friction of the joint (N m or N), so the object stays where it is pushed.
    keyframes : array of shape (m, 7)
        The expert's nominal keyframe poses (object frame).
    labels : tuple of str
        A name per keyframe, as a person would mark them.
    perturbations : tuple of (int, tuple of float)
        The paper's failure-inducing perturbations (docs/algorithms.md §10.4): 0-based keyframe
        index and offset (m, object frame).
    camera_eye, camera_target : tuple of float
        Camera position and look-at point (object frame).
    crop_min, crop_max : tuple of float
        Segmentation crop box (object frame).
    home_tcp : tuple of float
        TCP pose (object frame) of the robot's start configuration.
    """

    name: str
    object_name: str
    object_position: tuple[float, float, float]
    object_yaw: float
    joint_name: str
    start_q: float
    start_jitter: float
    goal_q: float
    success_q: float
    joint_friction: float
    keyframes: np.ndarray
    labels: tuple[str, ...]
    perturbations: tuple[tuple[int, tuple[float, float, float]], ...]
    camera_eye: tuple[float, float, float]
    camera_target: tuple[float, float, float]
    crop_min: tuple[float, float, float]
    crop_max: tuple[float, float, float]
    home_tcp: tuple[float, ...] = field(default=tuple(_kf(-0.2, 0.0, 0.32)))

    @property
    def urdf_path(self) -> str:
        """Path of the object's URDF file shipped with the package."""
        return str(files("kflog.sim") / "assets" / f"{self.object_name}.urdf")

    @property
    def world_T_object(self) -> np.ndarray:
        """4x4 pose of the object frame in the world frame."""
        half = self.object_yaw / 2.0
        return pose_to_matrix(
            np.array([*self.object_position, 0.0, 0.0, np.sin(half), np.cos(half)])
        )

    def progress(self, q: float) -> float:
        """Task progress in [0, 1] of joint position ``q``."""
        return float(np.clip((q - self.start_q) / (self.goal_q - self.start_q), 0.0, 1.0))

    def success(self, q: float) -> bool:
        """The physical success test on joint position ``q``."""
        if self.goal_q > self.start_q:
            return bool(q >= self.success_q)
        return bool(q <= self.success_q)


_UP = (0.0, 0.0, 1.0)


def _up(d: float) -> tuple[float, float, float]:
    return (0.0, 0.0, d)


TASKS: dict[str, TaskSpec] = {
    # Box 1 (0.14 x 0.18 x 0.08 m). Lid starts open at 100 deg, leaning back past
    # vertical; the robot reaches behind it, pulls it over and presses it shut.
    "close-box-1": TaskSpec(
        name="close-box-1",
        object_name="box1",
        object_position=(0.55, 0.0, 0.0),
        object_yaw=0.0,
        joint_name="lid_hinge",
        start_q=np.deg2rad(100.0),
        start_jitter=np.deg2rad(2.0),
        goal_q=0.0,
        success_q=np.deg2rad(10.0),
        joint_friction=0.25,
        keyframes=np.array(
            [
                _kf(0.15, 0.0, 0.28),  # approach, above and behind the lid
                _kf(0.145, 0.0, 0.21),  # behind the lid, fingertips 2 cm below its edge
                _kf(0.0, 0.0, 0.17, -25.0),  # pull: lid over the top to ~45 deg
                _kf(-0.025, 0.0, 0.090, -25.0),  # press the lid shut
                _kf(-0.06, 0.0, 0.24),  # retreat
            ]
        ),
        labels=("approach", "behind-lid", "pull-over", "press-shut", "retreat"),
        perturbations=((2, _up(0.09)), (3, _up(0.06))),
        camera_eye=(0.4, -0.65, 0.45),
        camera_target=(0.0, 0.0, 0.08),
        crop_min=(-0.14, -0.16, -0.02),
        crop_max=(0.26, 0.16, 0.32),
    ),
    # Box 2 (0.20 x 0.26 x 0.12 m), same motion on a bigger lid. Behind the lid the
    # fingertips go 8 cm below its edge (z = 0.351 at 100 deg), not 2 cm as on Box 1:
    # the hand body starts ~4.5 cm above the fingertips, and with the fingertips above
    # z = 0.31 it catches on the edge as the pull starts. The arm then stops ~18 cm short
    # of the pull-over and ~26 cm short of the press pose (lid still at ~80 deg), and only
    # a retreat that starts from the commanded press pose (one motion) swept the lid shut.
    "close-box-2": TaskSpec(
        name="close-box-2",
        object_name="box2",
        object_position=(0.55, 0.0, 0.0),
        object_yaw=0.0,
        joint_name="lid_hinge",
        start_q=np.deg2rad(100.0),
        start_jitter=np.deg2rad(2.0),
        goal_q=0.0,
        success_q=np.deg2rad(10.0),
        joint_friction=0.45,
        keyframes=np.array(
            [
                _kf(0.20, 0.0, 0.42),
                _kf(0.195, 0.0, 0.27),  # behind the lid, fingertips 8 cm below its edge
                _kf(-0.005, 0.0, 0.25, -25.0),
                _kf(-0.04, 0.0, 0.136, -25.0),
                _kf(-0.08, 0.0, 0.30),
            ]
        ),
        labels=("approach", "behind-lid", "pull-over", "press-shut", "retreat"),
        perturbations=((2, _up(0.102)), (3, _up(0.14))),
        camera_eye=(0.45, -0.75, 0.55),
        camera_target=(0.0, 0.0, 0.12),
        crop_min=(-0.2, -0.2, -0.02),
        crop_max=(0.34, 0.2, 0.42),
        home_tcp=tuple(_kf(-0.2, 0.0, 0.36)),
    ),
    # Box 2 with the lid closed: the fingertips, tilted 30 deg forward, slide under the
    # front lip and lift it while the hand turns with the lid; the hand then turns to
    # point forward and pushes the lid over past vertical.
    "open-box-2": TaskSpec(
        name="open-box-2",
        object_name="box2",
        object_position=(0.72, 0.0, 0.0),
        object_yaw=0.0,
        joint_name="lid_hinge",
        start_q=0.0,
        start_jitter=0.0,
        goal_q=np.deg2rad(100.0),
        success_q=np.deg2rad(75.0),
        joint_friction=0.45,
        keyframes=np.array(
            [
                _kf(-0.20, 0.0, 0.075, 30.0),  # approach, in front of and below the lip
                _kf(-0.125, 0.0, 0.075, 30.0),  # fingertips under the lip
                _kf(-0.127, 0.0, 0.155, 10.0),  # lift to ~20 deg, the hand turning with the lid
                _kf(-0.091, 0.0, 0.247, -15.0),  # lift to ~45 deg
                _kf(-0.075, 0.0, 0.245, 60.0),  # turn the hand under the lid to push forward
                _kf(0.101, 0.0, 0.30, 60.0),  # push over past vertical
                _kf(-0.06, 0.0, 0.33, 60.0),  # retreat
            ]
        ),
        labels=("approach", "under-lip", "lift", "lift-high", "turn-hand", "push-over",
                "retreat"),
        perturbations=((1, (-0.05, 0.0, 0.0)), (3, _up(0.104))),
        camera_eye=(0.45, -0.75, 0.55),
        camera_target=(0.0, 0.0, 0.12),
        crop_min=(-0.2, -0.2, -0.02),
        crop_max=(0.34, 0.2, 0.42),
        home_tcp=tuple(_kf(-0.25, 0.0, 0.25, 30.0)),
    ),
    # Cabinet with a drawer: hook the fingertips behind the bar handle and pull.
    "open-drawer": TaskSpec(
        name="open-drawer",
        object_name="cabinet",
        object_position=(0.70, 0.0, 0.0),
        object_yaw=0.0,
        joint_name="drawer_slide",
        start_q=0.0,
        start_jitter=0.0,
        goal_q=0.15,
        success_q=0.10,
        joint_friction=3.0,
        keyframes=np.array(
            [
                _kf(-0.185, 0.0, 0.26, 10.0),  # approach, above the handle
                _kf(-0.172, 0.0, 0.152, 10.0),  # fingertips behind the bar
                _kf(-0.322, 0.0, 0.152, 10.0),  # pull the drawer out 15 cm
                _kf(-0.335, 0.0, 0.26, 10.0),  # lift out of the handle
                _kf(-0.40, 0.0, 0.30, 10.0),  # retreat
            ]
        ),
        labels=("approach", "hook-handle", "pull", "release", "retreat"),
        perturbations=((2, _up(0.098)),),
        camera_eye=(-0.45, -0.65, 0.5),
        camera_target=(-0.1, 0.0, 0.1),
        crop_min=(-0.47, -0.24, -0.02),
        crop_max=(0.2, 0.24, 0.3),
        home_tcp=tuple(_kf(-0.35, 0.0, 0.35)),
    ),
}

if tuple(TASKS) != TASK_NAMES:  # kflog.constants names them for the command line
    raise RuntimeError(f"kflog.constants.TASK_NAMES {TASK_NAMES} != the tasks {tuple(TASKS)}")


def get_task(name: str) -> TaskSpec:
    """Return the task called ``name`` or raise ``InputError`` listing the valid names."""
    from kflog.errors import InputError

    if name not in TASKS:
        raise InputError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}")
    return TASKS[name]
