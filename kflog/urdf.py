"""A robot's joint tree read from its URDF: link-to-link transforms from joint positions.

What a log needs to place every link of an arm on ``/tf`` (as ROS'
``robot_state_publisher`` does) from the joint states the robot reports: for each URDF
joint, the pose of its child link in its parent link at a joint position. Only the
kinematic part of the URDF is read (joints: type, origin, axis, parent, child, mimic).

The built-in simulation's arm is pybullet_data's Franka Panda (:func:`panda_urdf`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

#: Joint types whose position moves the child link.
MOVABLE = ("revolute", "continuous", "prismatic")


def panda_urdf() -> Path:
    """The Franka Panda URDF of the simulation (pybullet_data's ``franka_panda/panda.urdf``)."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"


@dataclass(frozen=True)
class Joint:
    """One URDF joint.

    Attributes
    ----------
    name, type, parent, child : str
        Joint name, URDF type, parent and child link names.
    origin : array of shape (4, 4)
        Pose of the joint frame in the parent link (``<origin xyz rpy>``).
    axis : array of shape (3,)
        Unit axis in the joint frame.
    mimic : tuple (joint name, multiplier, offset) or None
    """

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    mimic: tuple[str, float, float] | None = None

    def transform(self, q: float) -> np.ndarray:
        """Pose (4, 4) of the child link in the parent link at joint position ``q``."""
        m = np.eye(4)
        if self.type in ("revolute", "continuous"):
            m[:3, :3] = Rotation.from_rotvec(self.axis * float(q)).as_matrix()
        elif self.type == "prismatic":
            m[:3, 3] = self.axis * float(q)
        return self.origin @ m


def _floats(text: str | None, default: str) -> np.ndarray:
    return np.array([float(v) for v in (text or default).split()], dtype=float)


@dataclass(frozen=True)
class RobotModel:
    """The joint tree of a URDF.

    Attributes
    ----------
    name : str
        The ``<robot name>``.
    root : str
        The link no joint has as child.
    joints : tuple of Joint
        In file order.
    """

    name: str
    root: str
    joints: tuple[Joint, ...]

    @classmethod
    def from_urdf(cls, path: str | Path) -> RobotModel:
        """Read the joints of the URDF at ``path``."""
        return _read(str(path))

    @property
    def links(self) -> tuple[str, ...]:
        """Every link name: the root, then each joint's child."""
        return (self.root, *(j.child for j in self.joints))

    @property
    def movable(self) -> tuple[str, ...]:
        """Names of the joints that move (revolute, continuous, prismatic)."""
        return tuple(j.name for j in self.joints if j.type in MOVABLE)

    def link_transforms(self, names: list[str], positions: list[float] | np.ndarray,
                        *, moving: bool = True) -> list[tuple[Joint, np.ndarray]]:
        """Child-in-parent poses of the joints, at the given joint positions.

        Parameters
        ----------
        names : list of str
            Joint names of ``positions``; a mimic joint missing from them follows its
            driver, any other missing joint is at 0.
        positions : array of shape (len(names),)
        moving : bool
            True: the movable joints; False: the fixed ones (which no position moves).

        Returns
        -------
        list of (Joint, array of shape (4, 4))
        """
        q = dict(zip(names, (float(v) for v in positions), strict=True))
        out = []
        for j in self.joints:
            if (j.type in MOVABLE) != moving:
                continue
            value = q.get(j.name)
            if value is None and j.mimic is not None:
                value = j.mimic[1] * q.get(j.mimic[0], 0.0) + j.mimic[2]
            out.append((j, j.transform(value or 0.0)))
        return out


@cache
def _read(path: str) -> RobotModel:
    root = ET.parse(path).getroot()
    joints = []
    for el in root.findall("joint"):
        origin = el.find("origin")
        xyz = _floats(None if origin is None else origin.get("xyz"), "0 0 0")
        rpy = _floats(None if origin is None else origin.get("rpy"), "0 0 0")
        m = np.eye(4)
        m[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF: fixed-axis r, p, y
        m[:3, 3] = xyz
        axis_el = el.find("axis")
        axis = _floats(None if axis_el is None else axis_el.get("xyz"), "1 0 0")
        mimic_el = el.find("mimic")
        mimic = None if mimic_el is None else (
            mimic_el.get("joint", ""), float(mimic_el.get("multiplier", 1.0)),
            float(mimic_el.get("offset", 0.0)))
        joints.append(Joint(el.get("name", ""), el.get("type", "fixed"),
                            el.find("parent").get("link", ""),  # type: ignore[union-attr]
                            el.find("child").get("link", ""),  # type: ignore[union-attr]
                            m, axis / (np.linalg.norm(axis) or 1.0), mimic))
    children = {j.child for j in joints}
    links = [el.get("name", "") for el in root.findall("link")]
    roots = [n for n in links if n not in children]
    if not roots:
        raise ValueError(f"{path}: no root link (every link is a joint's child)")
    return RobotModel(root.get("name", ""), roots[0], tuple(joints))


def matrix_to_pose(m: np.ndarray) -> np.ndarray:
    """Pose (7,) x, y, z, qx, qy, qz, qw of a 4x4 matrix."""
    return np.concatenate([m[:3, 3], Rotation.from_matrix(m[:3, :3]).as_quat()])




def write_panda_urdf(out: str | Path, *, meshes: str = "visual") -> Path:
    """Write the simulation's Panda URDF with absolute ``file://`` mesh URLs (for
    Foxglove's URDF layer, which cannot resolve pybullet_data's ``package://meshes/``).

    Parameters
    ----------
    out : path
        The URDF file to write (its folder is created).
    meshes : {"visual", "collision"}
        pybullet_data's detailed visual meshes (~9 MB, coloured) or the low-poly
        collision meshes the simulation renders with.
    """
    if meshes not in ("visual", "collision"):
        raise ValueError(f"meshes must be 'visual' or 'collision' (got {meshes!r})")
    src = panda_urdf()
    text = src.read_text(encoding="utf-8")
    if meshes == "collision":
        text = text.replace("package://meshes/visual/", "package://meshes/collision/")
    text = text.replace("package://meshes/", f"file://{src.parent.as_posix()}/meshes/")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    return out


__all__ = ["MOVABLE", "Joint", "RobotModel", "matrix_to_pose", "panda_urdf", "write_panda_urdf"]


if __name__ == "__main__":  # python -m kflog.urdf OUT.urdf [visual|collision]
    import sys

    if len(sys.argv) not in (2, 3):
        sys.exit("usage: python -m kflog.urdf OUT.urdf [visual|collision]")
    print(write_panda_urdf(sys.argv[1], meshes=sys.argv[2] if len(sys.argv) == 3 else "visual"))
