"""Gymnasium-style environment of one task: reset, execute keyframe poses, snapshot/restore.

Observations are in the OBJECT frame: ``{"ee_pose": (7,), "cloud": (n, 3) float32}``;
``info["ground_truth"]`` is the simulator's ground truth (never for the learners).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from kflog.errors import InputError
from kflog.robot import (
    JOINT_EFFORTS,
    JOINT_POSITIONS,
    JOINT_VELOCITIES,
    Execution,
    Timing,
    Workspace,
)
from kflog.sim._geometry import (
    angle_between,
    interpolate,
    matrix_to_pose,
    pose_to_matrix,
    transform_points,
    transform_poses,
)
from kflog.sim.camera import CameraConfig, DepthCamera
from kflog.sim.segmentation import LinkBox, SegmentationConfig, segment_object
from kflog.sim.tasks import TaskSpec, get_task
from kflog.sim.world import (
    JOINT_NAMES,
    PHYSICS_HZ,
    REST_Q,
    PandaWorld,
    WorldState,
    mesh_local_boxes,
)
from kflog.urdf import panda_urdf
from schemas import JointState, ObjectGroundTruth

#: Mean tool speed along a segment (m/s) and the angular speed limit (rad/s).
LINEAR_SPEED = 0.15
ANGULAR_SPEED = 1.0
#: Hold time (s) at each keyframe before it counts as reached.
DWELL_S = 0.1
#: Shortest time (s) a segment takes, however short it is.
MIN_SEGMENT_S = 0.2
#: Sampling rate of the execution streams (Hz).
SAMPLE_HZ = 10
_STEPS_PER_SAMPLE = PHYSICS_HZ // SAMPLE_HZ
#: The simulated Panda's workspace, an axis-aligned box in the WORLD frame (m; robot base
#: at the origin, table top z = 0): within the arm's 0.855 m reach around its shoulder,
#: not behind the base, at most 5 cm below the table top. Every commanded tool position
#: must lie in it (``PandaTaskEnv.workspace`` gives it in the object frame).
WORKSPACE_WORLD_LOWER = (-0.3, -0.8, -0.05)
WORKSPACE_WORLD_UPPER = (1.0, 0.8, 1.2)
#: Longest motion one ``execute`` call may take (simulated s), and most poses per call.
MAX_CALL_S = 120.0
MAX_POSES_PER_CALL = 1000


@dataclass(frozen=True)
class EnvState:
    """A snapshot of the environment (robot, object, motor targets, the depth noise's
    generator), so that what follows a restore does not depend on what ran before it."""

    world: WorldState
    rng_state: dict | None = None


def task_workspace(task: TaskSpec) -> Workspace:
    """The world workspace box in the object frame of ``task`` (the box around its corners).

    ``WORKSPACE_WORLD_LOWER`` / ``_UPPER`` moved into the object frame; for an object
    turned about z it is the axis-aligned box around the turned corners.
    """
    lo, hi = np.asarray(WORKSPACE_WORLD_LOWER), np.asarray(WORKSPACE_WORLD_UPPER)
    corners = np.array([[(lo, hi)[b >> i & 1][i] for i in range(3)] for b in range(8)])
    c = transform_points(np.linalg.inv(task.world_T_object), corners)
    return Workspace(tuple(c.min(axis=0).tolist()), tuple(c.max(axis=0).tolist()),
                     max_poses=MAX_POSES_PER_CALL, max_call_s=MAX_CALL_S)


def _smooth(s: np.ndarray) -> np.ndarray:
    """Cosine velocity profile: 0 -> 1 with zero speed at both ends."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(s, 0.0, 1.0))


class PandaTaskEnv:
    """The simulated Panda and one task's object.

    Parameters
    ----------
    task : str or TaskSpec
        Task name (see ``TASKS``) or spec.
    camera : CameraConfig, optional
        Depth camera settings (default 160 x 120, no noise).
    gui : bool
        Open the pybullet GUI (default headless DIRECT mode).
    segmentation : SegmentationConfig, optional
        Object segmentation parameters.
    """

    metadata = {"render_modes": []}
    #: ``SessionInfo.robot`` of logs made on this robot (:func:`kflog.robot.robot_name`).
    name = "franka_panda_sim"
    #: How the simulated arm moves and samples (the learned reward's timing law needs it).
    timing = Timing(linear_speed=LINEAR_SPEED, min_segment_s=MIN_SEGMENT_S, dwell_s=DWELL_S,
                    sample_hz=float(SAMPLE_HZ))
    #: The joints ``joint_state`` reports and ``Execution.extra`` holds (URDF names).
    joint_names = JOINT_NAMES
    #: The arm's URDF; its root link ``panda_link0`` sits at the world origin.
    urdf_path = str(panda_urdf())

    def __init__(self, task: str | TaskSpec, *, camera: CameraConfig | None = None,
                 gui: bool = False, segmentation: SegmentationConfig | None = None) -> None:
        self.task = get_task(task) if isinstance(task, str) else task
        self.camera_config = camera or CameraConfig()
        self.segmentation = segmentation or self._default_segmentation()
        self.world = PandaWorld(self.task, gui=gui)
        self.world_T_object = self.world.world_T_object
        self.object_T_world = np.linalg.inv(self.world_T_object)
        self._object_pose_world = matrix_to_pose(self.world_T_object)
        eye = transform_points(self.world_T_object, np.array([self.task.camera_eye]))[0]
        target = transform_points(self.world_T_object, np.array([self.task.camera_target]))[0]
        self.camera = DepthCamera(self.world.client, self.camera_config, eye, target)
        self._link_boxes = mesh_local_boxes()
        self.np_random = np.random.default_rng(0)
        self._steps = 0
        self._home_q = self._solve_home()
        self.world.set_arm(self._home_q)
        self.world.set_object_q(self.task.start_q)
        self._initial = self.world.save()
        self._closed = False

    def _default_segmentation(self) -> SegmentationConfig:
        """Segmentation defaults with the clustering radius scaled to the pixel footprint.

        At low resolution, neighbouring image rows land several cm apart on surfaces seen
        at a grazing angle (a lid top), so DBSCAN's radius grows with the footprint.
        """
        cfg = self.camera_config
        dist = float(np.linalg.norm(np.subtract(self.task.camera_eye, self.task.camera_target)))
        footprint = dist * 2.0 * np.tan(np.deg2rad(cfg.fov_v_deg) / 2.0) / cfg.height
        base = SegmentationConfig()
        return SegmentationConfig(cluster_eps=max(base.cluster_eps, 3.5 * footprint))

    # ------------------------------------------------------------------ frames
    def to_world(self, pose: np.ndarray) -> np.ndarray:
        """Object-frame pose (7,) -> world-frame pose (7,)."""
        return matrix_to_pose(self.world_T_object @ pose_to_matrix(pose))

    def to_object(self, pose: np.ndarray) -> np.ndarray:
        """World-frame pose (7,) -> object-frame pose (7,)."""
        return matrix_to_pose(self.object_T_world @ pose_to_matrix(pose))

    @property
    def workspace(self) -> Workspace:
        """The simulated Panda's workspace in this task's object frame (:func:`task_workspace`)."""
        return task_workspace(self.task)

    @property
    def object_pose_world(self) -> np.ndarray:
        """Pose (7,) of the object frame in the world (the static world -> object transform)."""
        return self._object_pose_world.copy()

    def _solve_home(self) -> list[float]:
        target = self.to_world(np.asarray(self.task.home_tcp, dtype=float))
        q = list(REST_Q)
        for _ in range(30):
            self.world.set_arm(q)
            q = self.world.solve_ik(target, iterations=50)
        return q

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        """Put robot and object in the task's start state.

        What a person resetting the scene does, and no more: the arm goes back to its
        home configuration and the object to its start joint position (plus the task's
        start jitter), at rest; the world is the one built at construction, so no state
        of an earlier execution (contacts, controller targets) carries over. Restoring a
        mid-run state is :meth:`restore`'s job, which only a simulator can do.

        Parameters
        ----------
        seed : int, optional
            Re-seeds the environment's generator (start jitter, depth noise).
        options : dict, optional
            ``{"start_q": float}`` overrides the object's start joint position.

        Returns
        -------
        obs : dict
            ``"ee_pose"`` (7,) and ``"cloud"`` (n, 3) float32, object frame.
        info : dict
            ``"ground_truth"``: ObjectGroundTruth.
        """
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        options = options or {}
        self.world.restore(self._initial)
        q0 = options.get("start_q")
        if q0 is None:
            jit = self.task.start_jitter
            q0 = self.task.start_q + (self.np_random.uniform(-jit, jit) if jit > 0 else 0.0)
        self.world.set_object_q(float(q0))
        self._advance(int(0.05 * PHYSICS_HZ))
        return self._observe(), {"ground_truth": self.ground_truth()}

    def _observe(self) -> dict[str, np.ndarray]:
        return {"ee_pose": self.ee_pose(), "cloud": self.object_cloud()}

    @property
    def clock_ns(self) -> int:
        """Simulated time (ns) since the environment was created; never goes back."""
        return self._steps * 1_000_000_000 // PHYSICS_HZ

    def _advance(self, n: int) -> None:
        self.world.step(n)
        self._steps += n

    # ------------------------------------------------------------------ sensing
    def ee_pose(self) -> np.ndarray:
        """Measured tool pose (7,) in the object frame."""
        return self.to_object(self.world.tcp_world())

    def joint_state(self) -> JointState:
        """The arm's and fingers' joints now (read from pybullet; moves nothing)."""
        q, dq, tau = self.world.joint_states()
        return JointState(names=list(JOINT_NAMES), positions=q.tolist(),
                          velocities=dq.tolist(), efforts=tau.tolist())

    def ground_truth(self) -> ObjectGroundTruth:
        """The object's joint, task progress and the physical success test."""
        q = self.world.object_q()
        return ObjectGroundTruth(joint_names=[self.task.joint_name], joint_positions=[q],
                                 progress=self.task.progress(q), success=self.task.success(q))

    def _robot_boxes(self) -> list[LinkBox]:
        frames = self.world.link_frames([link for link, _, _ in self._link_boxes])
        return [LinkBox(self.object_T_world @ f, lo, hi)
                for f, (_, lo, hi) in zip(frames, self._link_boxes, strict=True)]

    def _plane_threshold(self) -> float:
        d = float(np.linalg.norm(np.asarray(self.task.camera_eye)))
        noise = 3.0 * self.camera_config.noise_std * d**2
        return max(self.segmentation.plane_threshold, noise)

    def segment(self, *, with_mask: bool = False) -> tuple[np.ndarray, np.ndarray, Any]:
        """Capture and segment one frame.

        Returns
        -------
        points : array of shape (H*W, 3)
            Organised cloud in the object frame (NaN where invalid).
        mask : array of shape (H*W,), bool
            The pipeline's object mask.
        sim_mask : array of shape (H*W,), bool, or None
            pybullet's segmentation mask of the object (only with ``with_mask``).
        """
        frame = self.camera.capture(self.np_random, with_mask=with_mask)
        pts = transform_points(self.object_T_world, frame.points)
        mask = segment_object(pts, np.asarray(self.task.crop_min), np.asarray(self.task.crop_max),
                              self._robot_boxes(), self.segmentation, self._plane_threshold())
        sim = None if frame.mask is None else (frame.mask.ravel() == self.world.object)
        return pts, mask, sim

    def object_cloud(self) -> np.ndarray:
        """Segmented object cloud (n, 3) float32 in the object frame."""
        pts, mask, _ = self.segment()
        return pts[mask].astype(np.float32)

    def set_object_joint(self, q: float) -> None:
        """Teleport the object's joint (lid angle in rad, drawer travel in m)."""
        self.world.set_object_q(q)

    # ------------------------------------------------------------------ acting
    def execute(self, poses: np.ndarray, *, capture_clouds: bool = True,
                capture_keyframe_clouds: bool = True,
                on_sample: Callable[[int, np.ndarray, ObjectGroundTruth, np.ndarray | None,
                                     JointState], None] | None = None,
                on_keyframe: Callable[[int, int, np.ndarray, np.ndarray | None], None]
                | None = None,
                ) -> Execution:
        """Move the tool through keyframe ``poses`` (K, 7) in the object frame.

        From the current pose, each segment is a straight line (position linear,
        orientation slerp) with a cosine speed profile, mean speed ``LINEAR_SPEED``
        (angular speed at most ``ANGULAR_SPEED``), followed through inverse kinematics
        every physics step. Each keyframe is held ``DWELL_S``; segment durations are
        whole multiples of the 10 Hz sample period, so every keyframe instant is a sample.

        Parameters
        ----------
        poses : array of shape (K, 7)
        capture_clouds : bool
            Capture the object cloud at every 10 Hz sample (the slow part).
        capture_keyframe_clouds : bool
            Capture the object cloud at each keyframe instant.
        on_sample : callable, optional
            Called with each 10 Hz sample as it is taken: ``(t_ns, ee_pose (7,),
            ground_truth, cloud (n, 3) or None, joints)`` with the JointState of
            :meth:`joint_state` (streaming a recording to disk).
        on_keyframe : callable, optional
            Called as each keyframe is reached: ``(k, sample_index, commanded pose (7,),
            cloud (n, 3) or None)``, after the ``on_sample`` of that sample.
        """
        poses = np.array(poses, dtype=float).reshape(-1, 7)
        self.check_motion(poses)
        poses[:, 3:] /= np.linalg.norm(poses[:, 3:], axis=1, keepdims=True)
        rec = _Recorder(self, capture_clouds, on_sample)
        rec.sample()
        start = self.ee_pose()
        kf_idx, kf_clouds, kf_pose = [], [], []
        for goal in poses:
            self._follow(start, goal, rec)
            kf_idx.append(len(rec.t) - 1)
            kf_pose.append(rec.ee[-1])
            if capture_keyframe_clouds:
                kf_clouds.append(rec.clouds[-1] if capture_clouds else self.object_cloud())
            if on_keyframe is not None:
                on_keyframe(len(kf_idx) - 1, kf_idx[-1], goal,
                            kf_clouds[-1] if capture_keyframe_clouds else None)
            start = goal
        return Execution(
            t_ns=np.asarray(rec.t, dtype=np.int64), ee_pose=np.asarray(rec.ee),
            clouds=rec.clouds, ground_truth=rec.gt,
            keyframe_sample=np.asarray(kf_idx, dtype=np.int64), keyframe_clouds=kf_clouds,
            keyframe_ee_pose=np.asarray(kf_pose).reshape(-1, 7), commanded=poses,
            extra=rec.joint_arrays())

    def check_motion(self, poses: np.ndarray) -> None:
        """Refuse, before any motion, poses (K, 7) this robot must not be given.

        Raises
        ------
        InputError
            A non-finite value or zero quaternion, a position outside :attr:`workspace`,
            more than ``MAX_POSES_PER_CALL`` poses, or a motion longer than ``MAX_CALL_S``.
        """
        poses = np.asarray(poses, dtype=float).reshape(-1, 7)
        ws = self.workspace
        if len(poses) > ws.max_poses:
            raise InputError(f"{self.name}: one motion may have at most {ws.max_poses} poses "
                             f"(got {len(poses)})")
        for k, pose in enumerate(poses):
            if not np.all(np.isfinite(pose)) or np.linalg.norm(pose[3:]) < 1e-6:
                raise InputError(f"{self.name}: commanded pose {k + 1} {pose.tolist()} needs "
                                 "finite values and a non-zero quaternion")
            if not ws.contains(pose[:3])[0]:
                raise InputError(f"{self.name}: commanded pose {k + 1} at position "
                                 f"{np.round(pose[:3], 4).tolist()} m is outside the "
                                 f"workspace ({ws.describe()}); nothing was moved")
        start, steps = self.ee_pose(), 0
        for goal in poses:
            steps += _segment_steps(start, goal)[1]
            start = goal
        if steps / PHYSICS_HZ > ws.max_call_s:
            raise InputError(f"{self.name}: the motion would take {steps / PHYSICS_HZ:.1f} s, "
                             f"more than the {ws.max_call_s:g} s one call may take; nothing "
                             "was moved")

    def _follow(self, start: np.ndarray, goal: np.ndarray, rec: _Recorder) -> None:
        n_move, n_total = _segment_steps(start, goal)
        s = _smooth(np.arange(1, n_total + 1) / n_move)
        path = transform_poses(self.world_T_object, interpolate(start, goal, s))
        for i in range(n_total):
            self.world.command_tcp(path[i])
            self._advance(1)
            if (i + 1) % _STEPS_PER_SAMPLE == 0:
                rec.sample()

    # ------------------------------------------------------------------ state
    def snapshot(self) -> EnvState:
        """Save the full simulator state (robot, object, motor targets)."""
        return EnvState(self.world.save(), copy.deepcopy(self.np_random.bit_generator.state))

    def restore(self, state: EnvState) -> None:
        """Restore a snapshot. The session clock keeps running (it never goes back)."""
        self.world.restore(state.world)
        if state.rng_state is not None:
            self.np_random.bit_generator.state = copy.deepcopy(state.rng_state)

    def close(self) -> None:
        """Release the physics client (idempotent)."""
        if not self._closed:
            self.world.close()
            self._closed = True

    def __enter__(self) -> PandaTaskEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _segment_steps(start: np.ndarray, goal: np.ndarray) -> tuple[int, int]:
    """Physics steps of one segment (7,) -> (7,): moving, and moving plus the dwell."""
    dist = float(np.linalg.norm(goal[:3] - start[:3]))
    ang = angle_between(start[3:], goal[3:])
    move_s = max(dist / LINEAR_SPEED, ang / ANGULAR_SPEED, MIN_SEGMENT_S)
    n_move = int(np.ceil(move_s * SAMPLE_HZ)) * _STEPS_PER_SAMPLE
    return n_move, n_move + int(round(DWELL_S * SAMPLE_HZ)) * _STEPS_PER_SAMPLE


class _Recorder:
    """Collects the 10 Hz samples of one execution."""

    def __init__(self, env: PandaTaskEnv, capture_clouds: bool,
                 on_sample: Callable[[int, np.ndarray, ObjectGroundTruth, np.ndarray | None,
                                      JointState], None] | None = None) -> None:
        self.env = env
        self.capture = capture_clouds
        self.on_sample = on_sample
        self.t: list[int] = []
        self.ee: list[np.ndarray] = []
        self.gt: list[ObjectGroundTruth] = []
        self.clouds: list[np.ndarray] = []
        self.joints: list[JointState] = []

    def sample(self) -> None:
        self.t.append(self.env.clock_ns)
        self.ee.append(self.env.ee_pose())
        self.gt.append(self.env.ground_truth())
        self.joints.append(self.env.joint_state())  # a read: steps nothing
        if self.capture:
            self.clouds.append(self.env.object_cloud())
        if self.on_sample is not None:
            self.on_sample(self.t[-1], self.ee[-1], self.gt[-1],
                           self.clouds[-1] if self.capture else None, self.joints[-1])

    def joint_arrays(self) -> dict[str, np.ndarray]:
        """``Execution.extra``'s joint arrays (n, 9) of the samples taken."""
        def col(name: str) -> np.ndarray:
            return np.array([getattr(j, name) for j in self.joints], dtype=float).reshape(
                len(self.joints), len(JOINT_NAMES))

        return {JOINT_POSITIONS: col("positions"), JOINT_VELOCITIES: col("velocities"),
                JOINT_EFFORTS: col("efforts")}


__all__ = ["EnvState", "PandaTaskEnv", "task_workspace"]
