"""The pybullet world: table, Franka Panda (pybullet_data) and one articulated object.

Physics runs at ``PHYSICS_HZ``; the arm is position-controlled and every physics step
solves inverse kinematics for the commanded tool pose. The gripper is kept closed.
"""

from __future__ import annotations

import functools
import os
import tempfile
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from kflog.sim._geometry import matrix_to_pose, pose_to_matrix, quat_z_axis
from kflog.sim._pybullet import pybullet, pybullet_data
from kflog.sim.tasks import TCP_OFFSET, TaskSpec

#: Physics rate (Hz). Contacts of the closed fingers on lids and handles are stable here.
PHYSICS_HZ = 240
DT = 1.0 / PHYSICS_HZ

_ARM_JOINTS = list(range(7))
_FINGER_JOINTS = [9, 10]
#: URDF names of the joints ``PandaWorld.joint_states`` reads: the arm's, then the fingers'.
JOINT_NAMES = (*(f"panda_joint{i + 1}" for i in range(7)), "panda_finger_joint1",
               "panda_finger_joint2")
_HAND_LINK = 8
_ARM_FORCES = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
_LOWER = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
_UPPER = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
_RANGES = [u - lo for u, lo in zip(_UPPER, _LOWER, strict=True)]
#: Rest configuration: elbow up, hand above the table in front of the robot.
REST_Q = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
#: Links used by the camera's robot self-filter (link index, collision mesh name).
SELF_FILTER_LINKS = ((4, "link5"), (5, "link6"), (6, "link7"), (8, "hand"), (9, "finger"),
                     (10, "finger"))


class BulletClient:
    """pybullet's functions bound to one physics client (like ``pybullet_utils``' client).

    Connects without an options string, so pybullet prints nothing on stdout.
    """

    def __init__(self, gui: bool = False) -> None:
        self.id = pybullet.connect(pybullet.GUI if gui else pybullet.DIRECT)
        self._bound: dict[str, Any] = {}

    def __getattr__(self, name: str) -> Any:
        fn = self.__dict__.get("_bound", {}).get(name)
        if fn is None:
            attr = getattr(pybullet, name)
            if not callable(attr):
                return attr
            fn = functools.partial(attr, physicsClientId=self.id)
            self._bound[name] = fn
        return fn


@dataclass(frozen=True)
class WorldState:
    """A saved simulator state (pybullet in-memory state plus the arm's motor targets)."""

    state_id: int
    joint_targets: tuple[float, ...]


class PandaWorld:
    """Table, Panda and the object of one task in its own physics client.

    Parameters
    ----------
    task : TaskSpec
        The task whose object is loaded.
    gui : bool
        Open the pybullet GUI instead of the headless DIRECT mode.
    """

    def __init__(self, task: TaskSpec, *, gui: bool = False) -> None:
        self.task = task
        self.client = BulletClient(gui)
        c = self.client
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        c.setGravity(0.0, 0.0, -9.81)
        c.setPhysicsEngineParameter(fixedTimeStep=DT, numSolverIterations=50)
        assets = files("kflog.sim") / "assets"
        self.table = c.loadURDF(str(assets / "table.urdf"), useFixedBase=True)
        self.robot = _load_lowpoly_panda(c)
        self.world_T_object = task.world_T_object
        wp = matrix_to_pose(self.world_T_object)
        self.object = c.loadURDF(task.urdf_path, wp[:3].tolist(), wp[3:].tolist(),
                                 useFixedBase=True)
        self.object_joint = self._find_joint(task.joint_name)
        self._setup_dynamics()
        self.joint_targets = list(REST_Q)

    def _find_joint(self, name: str) -> int:
        for j in range(self.client.getNumJoints(self.object)):
            if self.client.getJointInfo(self.object, j)[1].decode() == name:
                return j
        raise ValueError(f"joint {name!r} not found in {self.task.urdf_path}")

    def _setup_dynamics(self) -> None:
        c = self.client
        for link in range(-1, c.getNumJoints(self.robot)):
            c.changeDynamics(self.robot, link, lateralFriction=1.0)
        for link in (-1, self.object_joint):
            c.changeDynamics(self.object, link, lateralFriction=0.8)
        # Holding friction: a velocity motor with target 0 and a small force limit.
        c.setJointMotorControl2(self.object, self.object_joint, pybullet.VELOCITY_CONTROL,
                                targetVelocity=0.0, force=self.task.joint_friction)

    # ------------------------------------------------------------------ robot
    def set_arm(self, q: list[float]) -> None:
        """Teleport the arm to joint positions ``q`` (7,) with the gripper closed."""
        for j, v in zip(_ARM_JOINTS, q, strict=True):
            self.client.resetJointState(self.robot, j, v, 0.0)
        for j in _FINGER_JOINTS:
            self.client.resetJointState(self.robot, j, 0.0, 0.0)
        self.joint_targets = list(q)
        self._apply_targets()

    def _apply_targets(self) -> None:
        c = self.client
        c.setJointMotorControlArray(self.robot, _ARM_JOINTS, pybullet.POSITION_CONTROL,
                                    targetPositions=self.joint_targets, forces=_ARM_FORCES,
                                    positionGains=[0.3] * 7, velocityGains=[1.0] * 7)
        c.setJointMotorControlArray(self.robot, _FINGER_JOINTS, pybullet.POSITION_CONTROL,
                                    targetPositions=[0.0, 0.0], forces=[40.0, 40.0])

    def solve_ik(self, tcp_world: np.ndarray, iterations: int = 10) -> list[float]:
        """Joint positions (7,) putting the TCP at the world pose ``tcp_world`` (7,)."""
        quat = np.asarray(tcp_world[3:7], dtype=float)
        quat = quat / np.linalg.norm(quat)
        hand_pos = np.asarray(tcp_world[:3], dtype=float) - quat_z_axis(quat) * TCP_OFFSET
        q = self.client.calculateInverseKinematics(
            self.robot, _HAND_LINK, hand_pos.tolist(), quat.tolist(),
            lowerLimits=_LOWER, upperLimits=_UPPER, jointRanges=_RANGES, restPoses=REST_Q,
            maxNumIterations=iterations, residualThreshold=1e-5)
        return list(np.clip(q[:7], _LOWER, _UPPER))

    def command_tcp(self, tcp_world: np.ndarray) -> None:
        """Set the arm's motor targets so that the TCP goes to ``tcp_world`` (7,)."""
        self.joint_targets = self.solve_ik(tcp_world)
        self._apply_targets()

    def tcp_world(self) -> np.ndarray:
        """Measured TCP pose in the world frame, shape (7,)."""
        s = self.client.getLinkState(self.robot, _HAND_LINK, computeForwardKinematics=True)
        m = pose_to_matrix(np.array([*s[4], *s[5]]))
        m[:3, 3] += m[:3, 2] * TCP_OFFSET
        return matrix_to_pose(m)

    def joint_states(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and applied motor torques/forces of ``JOINT_NAMES``.

        Read-only: queries pybullet's joint states, steps and changes nothing.

        Returns
        -------
        positions, velocities, efforts : arrays of shape (9,)
            rad, rad/s, N m for the arm's 7 joints; m, m/s, N for the 2 fingers.
        """
        states = self.client.getJointStates(self.robot, _ARM_JOINTS + _FINGER_JOINTS)
        a = np.array([(s[0], s[1], s[3]) for s in states], dtype=float)
        return a[:, 0], a[:, 1], a[:, 2]

    def link_frames(self, links: list[int]) -> list[np.ndarray]:
        """World 4x4 frames of the robot links ``links`` (URDF link frames)."""
        out = []
        for link in links:
            s = self.client.getLinkState(self.robot, link, computeForwardKinematics=True)
            out.append(pose_to_matrix(np.array([*s[4], *s[5]])))
        return out

    # ------------------------------------------------------------------ object
    def object_q(self) -> float:
        """Position of the object's joint (rad or m)."""
        return float(self.client.getJointState(self.object, self.object_joint)[0])

    def set_object_q(self, q: float) -> None:
        """Teleport the object's joint to ``q`` at rest."""
        self.client.resetJointState(self.object, self.object_joint, float(q), 0.0)

    # ------------------------------------------------------------------ stepping/state
    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps."""
        for _ in range(n):
            self.client.stepSimulation()

    def save(self) -> WorldState:
        """Save the full state in memory."""
        return WorldState(self.client.saveState(), tuple(self.joint_targets))

    def restore(self, state: WorldState) -> None:
        """Restore a state from :meth:`save` (motor targets included)."""
        self.client.restoreState(stateId=state.state_id)
        self.joint_targets = list(state.joint_targets)
        self._apply_targets()

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self.client is not None:
            try:
                self.client.disconnect()
            except pybullet.error:  # pragma: no cover - already gone
                pass
            self.client = None  # type: ignore[assignment]


def _load_lowpoly_panda(client: BulletClient) -> int:
    """Load pybullet_data's Panda with its collision meshes also used as visual meshes.

    The visual meshes have ~100k triangles, which makes the CPU renderer ~15x slower;
    the convex collision meshes look coarser but give the same depth silhouette.
    """
    root = Path(pybullet_data.getDataPath()) / "franka_panda"
    text = (root / "panda.urdf").read_text(encoding="utf-8")
    text = text.replace("package://meshes/visual/", "package://meshes/collision/")
    text = text.replace("package://meshes/", f"{root.as_posix()}/meshes/")
    fd, name = tempfile.mkstemp(suffix=".urdf", prefix="kflog_panda_")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        return client.loadURDF(name, [0, 0, 0], useFixedBase=True)
    finally:
        os.unlink(name)


def mesh_local_boxes() -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Local bounding boxes of the self-filter links' collision meshes.

    Returns a list of (link index, lower corner (3,), upper corner (3,)) in link frames.
    """
    root = pybullet_data.getDataPath() + "/franka_panda/meshes/collision/"
    out = []
    for link, name in SELF_FILTER_LINKS:
        with open(root + f"{name}.obj", encoding="utf-8") as fh:
            v = np.array([[float(t) for t in line.split()[1:4]] for line in fh
                          if line.startswith("v ")])
        lo, hi = v.min(axis=0), v.max(axis=0)
        if name == "finger" and link == 10:  # the right finger mesh is turned by pi about z
            lo, hi = np.array([-hi[0], -hi[1], lo[2]]), np.array([-lo[0], -lo[1], hi[2]])
        out.append((link, lo, hi))
    return out
