"""Messages of a recording session: who, what, and what the robot saw.

Units: positions in metres, orientations as unit quaternions (x, y, z, w), joint
positions in radians (revolute) or metres (prismatic), times in integer nanoseconds
of simulated (or robot) time since the session started. A session whose clock has an
epoch (a log imported from a rosbag2 recording) says which instant its time 0 is in
``SessionInfo.time_origin_ns``.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from schemas._types import (
    Finite,
    KflogMessage,
    NonNegInt,
    Pose,
    Quat,
    Vec3,
    check_in_workspace,
)

SessionKind = Literal["demonstration", "learn", "execute", "improve", "replay", "other"]


class FrameNames(BaseModel):
    """Names of the coordinate frames used in a session."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    world: str = "world"
    object: str = "object"
    end_effector: str = "panda_hand"
    camera: str = "camera"


class SourceInfo(BaseModel):
    """Where an imported session came from: the recording and how it was read.

    Written by ``kflog import ros2``; the names are the recording's own (topics, tf
    frames), while the log's messages use kflog's frame names (``FrameNames``).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    format: Literal["rosbag2"] = "rosbag2"
    path: str = Field(description="the bag as given: a rosbag2 folder, .mcap or .db3 file")
    storage: str = Field(description="storage plugin: 'mcap' or 'sqlite3'")
    cloud_topic: str
    keyframe_topic: str
    keyframe_type: str = Field("", description="message type on keyframe_topic")
    keyframe_button: NonNegInt | None = Field(None, description="Joy button index, if any")
    keyframe_time: Literal["header", "receive"] = Field(
        "header", description="keyframe instants from header stamps or receive times")
    keyframe_pose: Literal["ee", "message"] = Field(
        "ee", description="keyframe poses: the end effector's at that instant, or the "
        "PoseStamped keyframe message's own pose")
    ee_topic: str = Field("", description="PoseStamped topic of the end effector; '' = tf")
    base_frame: str = Field(description="the tf frame written as kflog's 'world'")
    object_frame: str = Field(description="the tf frame written as kflog's 'object'")
    ee_frame: str = Field("", description="the tf frame written as kflog's end effector")
    cloud_frame: str = Field("", description="frame_id of the point clouds (the camera)")
    object_pose: Literal["tf", "config"] = Field(
        "tf", description="object frame from /tf, or a fixed pose in the config")
    config: str = Field("", description="the import config file, '' if none")


class SessionInfo(KflogMessage):
    """Who and what a log is about. Also stored in the MCAP metadata record ``kflog.session``.

    Version 2 appended ``time_origin_ns`` (Unix-epoch ns of log time 0; 0 = a clock
    without an epoch, e.g. simulated time) and ``source`` (provenance of an imported
    session, None otherwise).
    """

    schema_name = "kflog.SessionInfo"
    schema_version = 2

    kind: SessionKind = "demonstration"
    task: str
    object_name: str
    teacher: str = ""
    robot: str = "franka_panda_sim"
    seed: NonNegInt = 0
    software_version: str
    frames: FrameNames = FrameNames()
    demo_index: NonNegInt | None = None
    notes: str = ""
    time_origin_ns: NonNegInt = 0
    source: SourceInfo | None = None


class Keyframe(KflogMessage):
    """One keyframe: the action pose (object frame) and, when known, the goal features."""

    schema_name = "kflog.Keyframe"

    index: NonNegInt
    pose: Pose
    frame_id: str = "object"
    goal_features: list[Finite] = Field(
        default_factory=list, description="empty when not yet computed"
    )
    label: str = Field("", description="teacher's name for the keyframe, e.g. 'approach'")

    @model_validator(mode="after")
    def _in_workspace(self) -> Keyframe:
        check_in_workspace(self.pose.position,
                           f"keyframe {self.index} pose in frame {self.frame_id!r}")
        return self


class EndEffectorPose(KflogMessage):
    """End-effector pose in ``frame_id`` (10 Hz stream). Encoded as ``foxglove.PoseInFrame``."""

    schema_name = "foxglove.PoseInFrame"
    encoding = "foxglove.PoseInFrame"

    frame_id: str = "object"
    pose: Pose

    @model_validator(mode="after")
    def _in_workspace(self) -> EndEffectorPose:
        check_in_workspace(self.pose.position,
                           f"end-effector pose in frame {self.frame_id!r}")
        return self


class FrameTransform(KflogMessage):
    """Pose of ``child_frame_id`` in ``parent_frame_id``. Encoded as ``foxglove.FrameTransform``."""

    schema_name = "foxglove.FrameTransform"
    encoding = "foxglove.FrameTransform"

    parent_frame_id: str
    child_frame_id: str
    translation: Vec3
    rotation: Quat

    @model_validator(mode="after")
    def _in_workspace(self) -> FrameTransform:
        check_in_workspace(self.translation, f"translation of {self.child_frame_id!r} in "
                                             f"{self.parent_frame_id!r}")
        return self


def _rows_contiguous(v: object, dtype: type[np.generic]) -> np.ndarray:
    """``v`` as an array of ``dtype`` whose rows are contiguous; no copy if it already is.

    Rows may be further apart than their size (views of interleaved point data).
    """
    a = np.asarray(v, dtype=dtype)
    if a.ndim == 2 and a.strides[1] == a.itemsize and a.strides[0] >= a.shape[1] * a.itemsize:
        return a
    return np.ascontiguousarray(a)


class PointCloud(KflogMessage):
    """A point cloud in ``frame_id`` with origin ``pose``. Encoded as ``foxglove.PointCloud``.

    ``points`` is a float32 array of shape (n_points, 3) in metres; ``colors`` is None
    or a uint8 array of shape (n_points, 4) (r, g, b, a). Each row is contiguous; rows
    may be further apart (clouds read from a log are views of their interleaved data).
    An organised cloud (a depth image) keeps ``width``/``height``; points of invalid
    pixels are NaN only in organised clouds, where ``height * width == n_points``.
    """

    schema_name = "foxglove.PointCloud"
    encoding = "foxglove.PointCloud"

    frame_id: str = "world"
    pose: Pose = Pose(position=[0.0, 0.0, 0.0], orientation=[0.0, 0.0, 0.0, 1.0])
    points: np.ndarray
    colors: np.ndarray | None = None
    width: NonNegInt = 0
    height: NonNegInt = 0

    @field_validator("points")
    @classmethod
    def _points_shape(cls, v: np.ndarray) -> np.ndarray:
        v = _rows_contiguous(v, np.float32)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"points must have shape (n_points, 3) (got {v.shape})")
        return v

    @field_validator("colors")
    @classmethod
    def _colors_shape(cls, v: np.ndarray | None) -> np.ndarray | None:
        if v is None:
            return None
        v = _rows_contiguous(v, np.uint8)
        if v.ndim != 2 or v.shape[1] != 4:
            raise ValueError(f"colors must have shape (n_points, 4) uint8 rgba (got {v.shape})")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> PointCloud:
        n = self.points.shape[0]
        if self.colors is not None and self.colors.shape[0] != n:
            raise ValueError(f"colors has {self.colors.shape[0]} rows but points has {n}")
        organised = self.width * self.height > 0
        if organised and self.width * self.height != n:
            raise ValueError(f"width*height = {self.width * self.height} but points has {n} rows")
        if not organised and not np.isfinite(self.points).all():
            bad = int(np.argwhere(~np.isfinite(self.points))[0, 0])
            raise ValueError(f"points must be finite in an unorganised cloud (row {bad})")
        check_in_workspace(self.pose.position, f"cloud origin in frame {self.frame_id!r}")
        check_in_workspace(self.points, f"cloud in frame {self.frame_id!r}", points=True)
        return self


class GoalFeatures(KflogMessage):
    """Goal features of the object (the DBN's goal observation y)."""

    schema_name = "kflog.GoalFeatures"

    values: list[Finite]
    encoder: str = ""
    keyframe_index: NonNegInt | None = None


class ObjectGroundTruth(KflogMessage):
    """Simulator ground truth of the object (never fed to the learners)."""

    schema_name = "kflog.ObjectGroundTruth"

    joint_names: list[str]
    joint_positions: list[Finite]
    progress: Finite = Field(description="task progress in [0, 1] (0 start, 1 goal)")
    success: bool

    @model_validator(mode="after")
    def _lengths(self) -> ObjectGroundTruth:
        if len(self.joint_names) != len(self.joint_positions):
            raise ValueError(
                f"joint_names has {len(self.joint_names)} entries but joint_positions has "
                f"{len(self.joint_positions)}"
            )
        return self


class JointState(KflogMessage):
    """The robot's joints at one instant, as ROS ``sensor_msgs/JointState`` has them.

    ``names`` are the URDF joint names; ``positions`` rad (revolute) or m (prismatic);
    ``velocities`` rad/s or m/s and ``efforts`` N m or N, each empty when the robot does
    not report it, else one value per name (10 Hz stream, ``/robot/joint_states``).
    """

    schema_name = "kflog.JointState"

    names: list[str]
    positions: list[Finite]
    velocities: list[Finite] = Field(default_factory=list, description="empty: unknown")
    efforts: list[Finite] = Field(default_factory=list, description="empty: unknown")

    @model_validator(mode="after")
    def _lengths(self) -> JointState:
        n = len(self.names)
        for name in ("positions", "velocities", "efforts"):
            k = len(getattr(self, name))
            if k != n and not (k == 0 and name != "positions"):
                raise ValueError(f"{name} has {k} entries but names has {n}"
                                 + ("" if name == "positions" else " (give none or one each)"))
        return self


#: An unsigned 32-bit integer (image sizes and row strides of the Foxglove schemas).
U32 = Annotated[int, Field(ge=0, le=2**32 - 1)]


class CompressedImage(KflogMessage):
    """An encoded camera image (``format`` ``png`` or ``jpeg``). Encoded as
    ``foxglove.CompressedImage``; ``data`` is the file's bytes."""

    schema_name = "foxglove.CompressedImage"
    encoding = "foxglove.CompressedImage"

    frame_id: str = "camera_optical"
    format: str = "png"
    data: bytes


class RawImage(KflogMessage):
    """An uncompressed image. Encoded as ``foxglove.RawImage``.

    ``encoding`` as ROS names it: ``16UC1`` is a depth image in millimetres (0 where
    invalid), ``rgb8`` 3 bytes per pixel; rows are ``step`` bytes apart, top row first.
    """

    schema_name = "foxglove.RawImage"
    encoding = "foxglove.RawImage"

    frame_id: str = "camera_optical"
    width: U32
    height: U32
    image_encoding: str = Field("16UC1", description="ROS image encoding, e.g. 16UC1, rgb8")
    step: U32
    data: bytes

    @model_validator(mode="after")
    def _size(self) -> RawImage:
        if len(self.data) != self.step * self.height:
            raise ValueError(f"data has {len(self.data)} bytes but step * height = "
                             f"{self.step * self.height}")
        return self

    def to_array(self) -> np.ndarray:
        """The pixels: (height, width) for ``16UC1`` / ``32FC1``, (height, width, 3) for
        ``rgb8``."""
        dtype = {"16UC1": "<u2", "32FC1": "<f4", "rgb8": np.uint8, "mono8": np.uint8}.get(
            self.image_encoding)
        if dtype is None:
            raise ValueError(f"unsupported image encoding {self.image_encoding!r}")
        rows = np.frombuffer(self.data, dtype=np.uint8).reshape(self.height, self.step)
        a = rows.view(dtype) if np.dtype(dtype).itemsize > 1 else rows
        channels = 3 if self.image_encoding == "rgb8" else 1
        a = a[:, : self.width * channels]
        return a.reshape(self.height, self.width, 3) if channels == 3 else a


class CameraCalibration(KflogMessage):
    """A pinhole camera's intrinsics, as ROS ``sensor_msgs/CameraInfo`` has them. Encoded
    as ``foxglove.CameraCalibration``.

    ``K`` (3x3, row-major) maps points of ``frame_id`` (an optical frame: x right, y
    down, z forward) to pixels whose centres are at integer coordinates; ``P`` is 3x4,
    ``R`` 3x3 (identity for a monocular camera), ``D`` empty without distortion.
    """

    schema_name = "foxglove.CameraCalibration"
    encoding = "foxglove.CameraCalibration"

    frame_id: str = "camera_optical"
    width: U32
    height: U32
    distortion_model: str = ""
    D: list[Finite] = Field(default_factory=list)
    K: Annotated[list[Finite], Field(min_length=9, max_length=9)]
    R: Annotated[list[Finite], Field(min_length=9, max_length=9)] = [
        1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    P: Annotated[list[Finite], Field(min_length=12, max_length=12)]


Rgba = Annotated[list[Annotated[float, Field(ge=0.0, le=1.0)]], Field(min_length=4, max_length=4)]


class SphereMarker(BaseModel):
    """A sphere (``size`` its x, y, z diameters, m) in a scene entity's frame."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    pose: Pose
    size: Vec3
    color: Rgba


class TextMarker(BaseModel):
    """A label at ``pose``, facing the viewer, ``font_size`` in pixels."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    pose: Pose
    text: str
    font_size: Finite = 14.0
    color: Rgba


class SceneEntity(BaseModel):
    """One marker entity: spheres and labels in ``frame_id``, replaced by a later entity of
    the same ``id``, shown until deleted."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: str
    frame_id: str = "object"
    spheres: list[SphereMarker] = Field(default_factory=list)
    texts: list[TextMarker] = Field(default_factory=list)


class SceneUpdate(KflogMessage):
    """Markers for Foxglove's 3D panel (the keyframes). Encoded as ``foxglove.SceneUpdate``
    with the subset of its fields kflog writes (spheres and texts, frame locked, no
    lifetime); other primitives of a foreign SceneUpdate are dropped when read."""

    schema_name = "foxglove.SceneUpdate"
    encoding = "foxglove.SceneUpdate"

    entities: list[SceneEntity]


__all__ = [
    "CameraCalibration",
    "CompressedImage",
    "EndEffectorPose",
    "FrameNames",
    "FrameTransform",
    "GoalFeatures",
    "JointState",
    "Keyframe",
    "ObjectGroundTruth",
    "PointCloud",
    "RawImage",
    "SceneEntity",
    "SceneUpdate",
    "SessionInfo",
    "SessionKind",
    "SourceInfo",
    "SphereMarker",
    "TextMarker",
    "Vec3",
]
