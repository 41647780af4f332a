"""The Panda, the table and the task's object drawn from their URDFs, moving with the log.

Rerun 0.41 loads a URDF (:class:`rerun.urdf.UrdfTree`) as static geometry, one entity per
visual, each in the named transform frame of its link (``CoordinateFrame``), plus the
fixed joints as static ``Transform3D`` between those frames. A joint moves when a
``Transform3D`` from its parent link's frame to its child's is logged
(``UrdfJoint.compute_transform_columns``): here one entity per joint, one row per
``/robot/joint_states`` sample (and per ground-truth sample for the object's joint).

Entities of run ``r`` (the loader takes a one-part prefix, so they sit beside
``/r/world``, placed by their frames, not by the entity tree)::

    /r/panda/visual_geometries/<link>/...  the arm (low-poly meshes, as the simulation)
    /r/table/..., /r/<object>/...           the table and the task's object (simulation)
    /r/urdf/<model>/joints/<joint>          the joints' transforms over time
    /r/urdf/<model>/static                  the fixed joints (the loader's /tf_static)
    /r/urdf/<model>/base                    the model's root frame in the scene

Frames are prefixed ``r/<model>/`` so the runs of a comparison never share one. The
arm's root hangs below ``tf#/r/world`` (where the log's ``/tf`` puts ``panda_link0``,
else at the origin), the object's below ``tf#/r/world/object``.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from collections.abc import Sequence
from functools import cache
from pathlib import Path

import numpy as np
import rerun as rr

from replay._clock import TimelineLookup
from schemas import FrameTransform, JointState, ObjectGroundTruth, SessionInfo

#: The simulated robot's name in ``SessionInfo.robot``.
SIM_ROBOT = "franka_panda_sim"
#: Height (m) of the arm above its base for placing the 3D view's camera.
ARM_HEIGHT = 0.8
#: The arm's visual geometry (what the 3D views show).
PANDA_VISUALS = "panda/visual_geometries"


@cache
def _panda_links() -> frozenset[str]:
    from kflog.urdf import RobotModel, panda_urdf

    return frozenset(RobotModel.from_urdf(panda_urdf()).links)


def is_link_transform(tf: FrameTransform) -> bool:
    """Whether ``tf`` places a Panda link in its parent link (or the root in the world):
    the arm's own chain, drawn here from the joint states instead of as frames."""
    links = _panda_links()
    if tf.child_frame_id not in links:
        return False
    return tf.parent_frame_id in links or tf.child_frame_id == "panda_link0"


def _lowpoly_panda_text() -> str:
    """pybullet_data's Panda URDF with the collision meshes as visuals and absolute paths
    (the simulation's own low-poly arm, ~0.3 MB of meshes instead of ~9 MB)."""
    from kflog.urdf import panda_urdf

    path = panda_urdf()
    root = path.parent.as_posix()
    text = path.read_text(encoding="utf-8")
    text = text.replace("package://meshes/visual/", "package://meshes/collision/")
    return text.replace("package://meshes/", f"{root}/meshes/")


def _without_collisions(text: str) -> str:
    """The URDF without its ``<collision>`` elements (the views show the visuals only)."""
    import re

    return re.sub(r"<collision>.*?</collision>", "", text, flags=re.S)


class UrdfModel:
    """One URDF logged into a run: static geometry once, then its joints over time.

    Parameters
    ----------
    rec : rr.RecordingStream
    run : str
        The run's (sanitised) entity-path label.
    key : str
        Short name of the model in the run (``panda``, ``table``, ``object``).
    urdf_text : str
        The URDF, with mesh paths that resolve on this machine.
    parent_frame : str
        The frame its root link hangs below (``tf#/<entity>`` for an entity's frame).
    base_pose : array of shape (7,), optional
        Pose of the root link in ``parent_frame`` (default identity).
    """

    def __init__(self, rec: rr.RecordingStream, run: str, key: str, urdf_text: str,
                 parent_frame: str, base_pose: np.ndarray | None = None) -> None:
        self.rec, self.run, self.key = rec, run, key
        self.frame_prefix = f"{run}/{key}/"
        fd, name = tempfile.mkstemp(suffix=".urdf", prefix=f"kflog_view_{key}_")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(_without_collisions(urdf_text))
            self.tree = rr.urdf.UrdfTree.from_file_path(
                name, run, frame_prefix=self.frame_prefix,
                static_transform_entity_path=f"/{run}/urdf/{key}/static")
            self.tree.log_urdf_to_recording(rec)
        finally:
            os.unlink(name)
        pose = np.array([0.0, 0, 0, 0, 0, 0, 1]) if base_pose is None else base_pose
        rec.log(f"/{run}/urdf/{key}/base", rr.Transform3D(
            translation=pose[:3], quaternion=pose[3:7], parent_frame=parent_frame,
            child_frame=self.frame_prefix + self.tree.root_link().name), static=True)
        self.joints = {j.name: j for j in self.tree.joints()
                       if j.joint_type in ("revolute", "continuous", "prismatic")}

    def joint_entity(self, joint: str) -> str:
        """Entity of one joint's transforms."""
        return f"/{self.run}/urdf/{self.key}/joints/{joint}"

    def log_joints(self, clock: TimelineLookup, times: Sequence[int],
                   names: Sequence[str], positions: np.ndarray) -> int:
        """Log joint positions (n, len(names)) at ``times`` (ns); a mimic joint missing
        from ``names`` follows its driver. Returns the number of joints logged."""
        q = np.asarray(positions, dtype=float).reshape(len(times), len(names))
        col = {n: q[:, i] for i, n in enumerate(names)}
        done = 0
        for name, joint in self.joints.items():
            values = col.get(name)
            mimic = joint.mimic
            if values is None and mimic is not None and mimic.joint in col:
                values = mimic.multiplier * col[mimic.joint] + mimic.offset
            if values is None:
                continue
            with warnings.catch_warnings():  # a value past a limit is drawn at the limit
                warnings.simplefilter("ignore", UserWarning)
                columns = joint.compute_transform_columns(values.tolist())
            self.rec.send_columns(self.joint_entity(name), indexes=clock.columns(list(times)),
                                  columns=columns)
            done += 1
        return done


class SceneModels:
    """The URDF models of one run: the arm from the joint states, the table and the
    task's object (simulated sessions), the object's joint from the ground truth."""

    def __init__(self, rec: rr.RecordingStream, run: str, world_entity: str,
                 object_entity: str) -> None:
        self.rec, self.run = rec, run
        self.world, self.object = world_entity, object_entity
        self.panda: UrdfModel | None = None
        self.object_model: UrdfModel | None = None
        self._task: str | None = None
        self._base: np.ndarray | None = None
        self.entities: list[str] = []

    def session(self, info: SessionInfo) -> None:
        """A simulated session: draw the table, remember the task (its object's URDF)."""
        if info.robot != SIM_ROBOT or self._task is not None:
            return
        from kflog.sim.tasks import TASK_NAMES

        if info.task not in TASK_NAMES:
            return
        self._task = info.task
        from importlib.resources import files

        table = (files("kflog.sim") / "assets" / "table.urdf").read_text(encoding="utf-8")
        UrdfModel(self.rec, self.run, "table", table, f"tf#{self.world}")
        self.entities.append(f"/{self.run}/table/**")

    def base(self, tf: FrameTransform) -> None:
        """The log's ``world -> panda_link0``: where the arm stands."""
        if tf.child_frame_id == "panda_link0" and tf.parent_frame_id == "world":
            self._base = np.array([*tf.translation, *tf.rotation], dtype=float)

    def base_in_object(self, world_object: np.ndarray | None) -> np.ndarray | None:
        """The arm's base and a point ``ARM_HEIGHT`` above it, (2, 3) in the object frame
        (None when the arm is not drawn or the object frame is unknown)."""
        if self.panda is None or world_object is None:
            return None
        from replay._geometry import transform_points

        base = np.zeros(3) if self._base is None else self._base[:3]
        pts = np.array([base, base + [0.0, 0.0, ARM_HEIGHT]])
        inv = _inverse(world_object)
        return np.asarray(transform_points(pts.astype(np.float32), inv), dtype=float)

    def joints(self, clock: TimelineLookup, rows: Sequence[tuple[int, JointState]]) -> None:
        """Move the arm with joint-state samples (the arm is drawn with the first)."""
        groups: dict[tuple[str, ...], list[tuple[int, JointState]]] = {}
        for t, js in rows:
            groups.setdefault(tuple(js.names), []).append((t, js))
        for names, group in groups.items():
            if not set(names) & _panda_links_joints():
                continue
            if self.panda is None:
                self.panda = UrdfModel(self.rec, self.run, "panda", _lowpoly_panda_text(),
                                       f"tf#{self.world}", self._base)
                self.entities.append(f"/{self.run}/{PANDA_VISUALS}/**")
            self.panda.log_joints(clock, [t for t, _ in group], list(names),
                                  np.array([js.positions for _, js in group]))

    def ground_truth(self, clock: TimelineLookup,
                     rows: Sequence[tuple[int, ObjectGroundTruth]]) -> None:
        """Move the task's object with the simulator's ground truth (drawn with the first)."""
        if self._task is None or not rows:
            return
        if self.object_model is None:
            from kflog.sim.tasks import get_task

            text = Path(get_task(self._task).urdf_path).read_text(encoding="utf-8")
            self.object_model = UrdfModel(self.rec, self.run, "object", text,
                                          f"tf#{self.object}")
            self.entities.append(f"/{self.run}/{self.object_model.tree.name}/**")
        names = list(rows[0][1].joint_names)
        same = [(t, g) for t, g in rows if list(g.joint_names) == names]
        self.object_model.log_joints(clock, [t for t, _ in same], names,
                                     np.array([g.joint_positions for _, g in same]))


def _inverse(pose: np.ndarray) -> np.ndarray:
    """The inverse of a pose (7,) x, y, z, qx, qy, qz, qw."""
    from scipy.spatial.transform import Rotation

    r = Rotation.from_quat(pose[3:7]).inv()
    return np.concatenate([-r.apply(pose[:3]), r.as_quat()])


@cache
def _panda_links_joints() -> frozenset[str]:
    from kflog.urdf import RobotModel, panda_urdf

    return frozenset(RobotModel.from_urdf(panda_urdf()).movable)


__all__ = ["PANDA_VISUALS", "SceneModels", "UrdfModel", "is_link_transform"]
