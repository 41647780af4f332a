"""A kflog demonstration log -> a rosbag2 bag with the topics a real rig records.

The bag imitates a Franka FR3 under ``franka_ros2`` with a RealSense-like depth camera
and an AprilTag on the object (every name is in :class:`BagLayout`):

- ``/tf_static`` (once, at t = 0): ``fr3_hand -> fr3_hand_tcp`` (the tool centre point,
  ``kflog.sim.tasks.TCP_OFFSET`` along the hand's z), ``fr3_link0 -> camera_link`` (the
  task's camera pose) and ``camera_link -> camera_color_optical_frame`` (z forward, x
  right, y down);
- ``/tf`` at every end-effector sample: ``fr3_link0 -> fr3_hand`` and the tag detection
  ``camera_color_optical_frame -> tag36h11:0`` (the object frame), or the tag on
  ``/tf_static`` from ``fr3_link0`` (``object_parent="base"``);
- the end effector as ``geometry_msgs/msg/PoseStamped`` in ``fr3_link0``
  (``/franka_robot_state_broadcaster/current_pose``);
- ``sensor_msgs/msg/PointCloud2`` in the optical frame: the log's object cloud plus the
  table plane (z = 0 of the object frame) as a depth camera at the task's camera pose
  sees it, unorganised or organised (a depth image with NaN where no surface is hit);
- a keyframe topic at each keyframe: the keyframe pose (``geometry_msgs/msg/PoseStamped``
  in ``fr3_link0``), a ``std_msgs/msg/Header``, a ``sensor_msgs/msg/Joy`` button press
  and release, ``std_msgs/msg/Empty`` or ``std_msgs/msg/Bool``;
- ``/joint_states`` (``sensor_msgs/msg/JointState``, the log's joint names, positions,
  velocities and efforts) at every sample of the log's ``/robot/joint_states``, when it
  has them.

Header stamps are the log's times placed at an epoch (the log's ``time_origin_ns``, or
:data:`DEFAULT_EPOCH_NS` for simulated logs); receive times are ``latency_ns`` later, as
a recorder sees them. A simulated log's object clouds are already segmented, so the
export adds the table but not the arm.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from kflog._files import check_outputs, output_error
from kflog.constants import Topic
from kflog.errors import InputError, KflogError, OutputError
from kflog.ros2.bag import typestore
from kflog.ros2.pointcloud2 import CLOUD_LAYOUTS, encode, header
from kflog.ros2.scene import LINK_T_OPTICAL, camera_pose, scene_cloud
from kflog.ros2.tf_buffer import matrices

#: t = 0 of a simulated log in the bag: 2024-01-01T00:00:00Z (a simulation has no epoch).
DEFAULT_EPOCH_NS = 1_704_067_200 * 1_000_000_000
#: Joy button release after a press (ns).
JOY_RELEASE_NS = 50_000_000


@dataclass(frozen=True)
class BagLayout:
    """Topics, frames and formats of an exported bag.

    Attributes
    ----------
    base_frame, hand_frame, ee_frame : str
        Robot base (kflog's ``world``), hand flange and tool centre point frames.
    camera_frame, optical_frame : str
        The camera body frame and its optical frame (the clouds' frame).
    object_frame : str
        The object's frame (an AprilTag's name).
    object_parent : {"camera", "base"}
        The tag as a detection on ``/tf`` from the optical frame, or static from the base.
    cloud_topic, ee_topic, keyframe_topic, joint_states_topic : str
    keyframes : {"pose", "header", "joy", "empty", "bool"}
        The keyframe topic's message type (see the module docstring).
    joy_button, joy_buttons : int
        The Joy button pressed at a keyframe, and how many buttons a Joy message has.
    cloud_layout : str
        A key of ``kflog.ros2.pointcloud2.CLOUD_LAYOUTS``.
    organised : bool
        Organised clouds (height x width, NaN pixels) instead of unorganised ones.
    camera_width, camera_height : int
        The depth image's size (organised clouds and the table's rays).
    big_endian : bool
        Big-endian cloud data (only for testing readers).
    latency_ns : int
        Receive time minus header stamp.
    """

    base_frame: str = "fr3_link0"
    hand_frame: str = "fr3_hand"
    ee_frame: str = "fr3_hand_tcp"
    camera_frame: str = "camera_link"
    optical_frame: str = "camera_color_optical_frame"
    object_frame: str = "tag36h11:0"
    object_parent: Literal["camera", "base"] = "camera"
    cloud_topic: str = "/camera/camera/depth/color/points"
    ee_topic: str = "/franka_robot_state_broadcaster/current_pose"
    keyframe_topic: str = "/keyframe"
    joint_states_topic: str = "/joint_states"
    keyframes: Literal["pose", "header", "joy", "empty", "bool"] = "pose"
    joy_button: int = 0
    joy_buttons: int = 8
    cloud_layout: str = "xyzrgb"
    organised: bool = False
    camera_width: int = 160
    camera_height: int = 120
    big_endian: bool = False
    latency_ns: int = 2_000_000

    def import_args(self) -> list[str]:
        """The ``kflog import ros2`` flags that read such a bag (tf path)."""
        args = ["--cloud-topic", self.cloud_topic, "--keyframe-topic", self.keyframe_topic,
                "--ee-frame", self.ee_frame, "--object-frame", self.object_frame,
                "--base-frame", self.base_frame]
        if self.keyframes == "joy":
            args += ["--keyframe-button", str(self.joy_button)]
        return args


@dataclass(frozen=True)
class ExportResult:
    """An exported bag: its folder, storage file, message counts per topic, the log's task."""

    bag: Path
    storage_file: Path
    counts: dict[str, int]
    epoch_ns: int
    task: str


@dataclass(frozen=True)
class _Demo:
    """What the export reads from a kflog log (object frame, log times in ns)."""

    task: str
    origin_ns: int
    world_object: np.ndarray  # (4, 4)
    ee_t: np.ndarray  # (n,)
    ee: np.ndarray  # (n, 7)
    cloud_t: list[int]
    clouds: list[tuple[np.ndarray, np.ndarray | None]]  # points (k, 3), colours (k, 4)
    kf_t: np.ndarray  # (m,)
    kf: np.ndarray  # (m, 7)
    joints: tuple[tuple[int, Any], ...] = ()  # (log time, schemas.JointState)


def _read_log(path: Path) -> _Demo:
    from kflog.log import LogReader

    if not path.is_file():
        raise InputError(f"{path}: no such log")
    try:
        r = LogReader(path)
        if r.session is None:
            raise InputError(f"{path}: no session info; not a kflog log?")
        tf, ee_t, ee, clouds, kf_t, kf, kf_clouds = None, [], [], {}, [], [], {}
        joints = []
        for m in r.messages([Topic.TF, Topic.EE_POSE, Topic.OBJECT_CLOUD, Topic.KEYFRAME,
                             Topic.KEYFRAME_CLOUD, Topic.JOINT_STATES]):
            msg, t = m.message, m.log_time_ns
            if m.topic == Topic.JOINT_STATES:
                joints.append((t, msg))
            if m.topic == Topic.TF and tf is None and msg.child_frame_id == "object":
                tf = np.array([*msg.translation, *msg.rotation])
            elif m.topic == Topic.EE_POSE and msg.frame_id == "object":
                ee_t.append(t)
                ee.append(msg.pose.to_array())
            elif m.topic == Topic.OBJECT_CLOUD:
                clouds[t] = (np.asarray(msg.points, dtype=float), msg.colors)
            elif m.topic == Topic.KEYFRAME:
                kf_t.append(t)
                kf.append(msg.pose.to_array())
            elif m.topic == Topic.KEYFRAME_CLOUD:
                kf_clouds[t] = (np.asarray(msg.points, dtype=float), msg.colors)
    except KflogError as exc:
        raise InputError(f"{path}: cannot read the log: {exc}") from exc
    if not kf_t:
        raise InputError(f"{path}: no keyframes on {Topic.KEYFRAME}; export needs a "
                         "demonstration log")
    if not ee_t:
        raise InputError(f"{path}: no end-effector poses on {Topic.EE_POSE}")
    for t, c in kf_clouds.items():
        clouds.setdefault(t, c)
    times = sorted(clouds)
    tf = np.array([0.0, 0, 0, 0, 0, 0, 1]) if tf is None else tf
    return _Demo(task=r.session.task, origin_ns=r.session.time_origin_ns,
                 world_object=matrices(tf[None, :3], tf[None, 3:])[0],
                 ee_t=np.asarray(ee_t, dtype=np.int64), ee=np.asarray(ee),
                 cloud_t=times, clouds=[clouds[t] for t in times],
                 kf_t=np.asarray(kf_t, dtype=np.int64), kf=np.asarray(kf), joints=tuple(joints))


def _tf(types: Any, parent: str, child: str, m: np.ndarray, stamp: int) -> Any:
    q = Rotation.from_matrix(m[:3, :3]).as_quat()
    t = types.types
    return t["geometry_msgs/msg/TransformStamped"](
        header=header(types, stamp, parent), child_frame_id=child,
        transform=t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=m[0, 3], y=m[1, 3], z=m[2, 3]),
            rotation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))


def _pose_stamped(types: Any, frame: str, m: np.ndarray, stamp: int) -> Any:
    q = Rotation.from_matrix(m[:3, :3]).as_quat()
    t = types.types
    return t["geometry_msgs/msg/PoseStamped"](
        header=header(types, stamp, frame), pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=m[0, 3], y=m[1, 3], z=m[2, 3]),
            orientation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))


def _tf_message(types: Any, transforms: list[Any]) -> Any:
    return types.types["tf2_msgs/msg/TFMessage"](transforms=transforms)


def _keyframe_messages(types: Any, layout: BagLayout, stamp: int,
                       base_T_kf: np.ndarray) -> list[tuple[int, str, Any]]:
    """(stamp, type, message) of one keyframe mark on the keyframe topic."""
    t = types.types
    kind = layout.keyframes
    if kind == "pose":
        return [(stamp, "geometry_msgs/msg/PoseStamped",
                 _pose_stamped(types, layout.base_frame, base_T_kf, stamp))]
    if kind == "header":
        return [(stamp, "std_msgs/msg/Header", header(types, stamp, layout.base_frame))]
    if kind == "empty":
        return [(stamp, "std_msgs/msg/Empty", t["std_msgs/msg/Empty"]())]
    if kind == "bool":
        return [(stamp, "std_msgs/msg/Bool", t["std_msgs/msg/Bool"](data=True))]
    out = []
    for s, down in ((stamp, 1), (stamp + JOY_RELEASE_NS, 0)):
        buttons = np.zeros(layout.joy_buttons, dtype=np.int32)
        buttons[layout.joy_button] = down
        out.append((s, "sensor_msgs/msg/Joy", t["sensor_msgs/msg/Joy"](
            header=header(types, s, "joy"), axes=np.zeros(6, dtype=np.float32),
            buttons=buttons)))
    return out


def _check_names(lay: BagLayout) -> None:
    """Refuse frame and topic names that would not make one tf tree and separate topics."""
    frames = {"base": lay.base_frame, "hand": lay.hand_frame, "ee": lay.ee_frame,
              "camera": lay.camera_frame, "optical": lay.optical_frame,
              "object": lay.object_frame}
    topics = {"cloud": lay.cloud_topic, "ee": lay.ee_topic, "keyframe": lay.keyframe_topic,
              "joint states": lay.joint_states_topic, "tf": "/tf", "tf_static": "/tf_static"}
    for kind, names in (("frame", frames), ("topic", topics)):
        seen: dict[str, str] = {}
        for role, name in names.items():
            if not name.strip():
                raise InputError(f"the {role} {kind} name is empty")
            if name in seen:
                raise InputError(f"the {seen[name]} and {role} {kind}s are both {name!r}; "
                                 f"each needs its own name")
            seen[name] = role


def export_log(log: str | Path, out: str | Path, *, storage: str = "mcap",
               layout: BagLayout | None = None, epoch_ns: int | None = None,
               overwrite: bool = False) -> ExportResult:
    """Write a kflog demonstration log as a rosbag2 bag.

    Parameters
    ----------
    log : str or Path
        A demonstration log (``kflog record``, or one imported by ``kflog import ros2``).
    out : str or Path
        The bag folder to create. An existing one is replaced only with ``overwrite``
        and only when it is a rosbag2 bag (it holds ``metadata.yaml``), once the new bag
        is complete.
    storage : {"mcap", "sqlite3"}
    layout : BagLayout, optional
        Topics, frames and formats (default :class:`BagLayout`).
    epoch_ns : int, optional
        The instant of log time 0; default the log's ``time_origin_ns``, or
        :data:`DEFAULT_EPOCH_NS` when it has none.

    Raises
    ------
    InputError
        On a log without keyframes or poses, an existing ``out``, or a bad layout (two
        frames or topics of one name, /tf as the cloud or keyframe topic).
    """
    layout = layout or BagLayout()
    if storage not in ("mcap", "sqlite3"):
        raise InputError(f"--storage must be mcap or sqlite3 (got {storage!r})")
    if layout.cloud_layout not in CLOUD_LAYOUTS:
        raise InputError(f"unknown cloud layout {layout.cloud_layout!r}; choose one of "
                         f"{', '.join(CLOUD_LAYOUTS)}")
    if not 0 <= layout.joy_button < layout.joy_buttons:
        raise InputError(f"joy_button {layout.joy_button} is not one of the "
                         f"{layout.joy_buttons} buttons")
    _check_names(layout)
    out = Path(out)
    check_outputs([("the log", log)], [("--out", out)], temporaries=())
    if out.exists() or out.is_symlink():
        if not overwrite:
            raise InputError(f"{out} exists; rosbag2 bags are written into a new folder "
                             "(--overwrite replaces a bag)")
        if out.is_symlink() or not (out / "metadata.yaml").is_file():
            raise InputError(f"{out} exists and is not a rosbag2 bag folder (no "
                             "metadata.yaml): not replacing it, even with --overwrite")
    demo = _read_log(Path(log))
    epoch = int(epoch_ns if epoch_ns is not None else (demo.origin_ns or DEFAULT_EPOCH_NS))
    msgs = _messages(demo, layout, epoch)
    with _new_folder(out, replace=overwrite) as tmp:
        counts = _write_bag(tmp, storage, msgs, layout.latency_ns)
    suffix = ".mcap" if storage == "mcap" else ".db3"
    return ExportResult(bag=out, storage_file=out / f"{out.name}{suffix}", counts=counts,
                        epoch_ns=epoch, task=demo.task)


def _messages(demo: _Demo, lay: BagLayout, epoch: int) -> list[tuple[int, str, str, Any]]:
    """Every message of the bag: (header stamp ns, topic, type, rosbags message)."""
    from kflog.sim.tasks import TCP_OFFSET

    types = typestore()
    obj_T_opt = camera_pose(demo.task)
    opt_T_obj = np.linalg.inv(obj_T_opt)
    base_T_obj = demo.world_object
    base_T_link = base_T_obj @ obj_T_opt @ np.linalg.inv(LINK_T_OPTICAL)
    hand_T_tcp = np.eye(4)
    hand_T_tcp[2, 3] = TCP_OFFSET
    static = [_tf(types, lay.hand_frame, lay.ee_frame, hand_T_tcp, epoch),
              _tf(types, lay.base_frame, lay.camera_frame, base_T_link, epoch),
              _tf(types, lay.camera_frame, lay.optical_frame, LINK_T_OPTICAL, epoch)]
    if lay.object_parent == "base":
        static.append(_tf(types, lay.base_frame, lay.object_frame, base_T_obj, epoch))
    msgs = [(epoch, "/tf_static", "tf2_msgs/msg/TFMessage", _tf_message(types, static))]
    base_T_ee = base_T_obj @ matrices(demo.ee[:, :3], demo.ee[:, 3:])
    for t, m in zip(demo.ee_t, base_T_ee, strict=True):
        s = epoch + int(t)
        dyn = [_tf(types, lay.base_frame, lay.hand_frame, m @ np.linalg.inv(hand_T_tcp), s)]
        if lay.object_parent == "camera":  # a tag detector publishing at the camera's rate
            dyn.append(_tf(types, lay.optical_frame, lay.object_frame, opt_T_obj, s))
        msgs.append((s, "/tf", "tf2_msgs/msg/TFMessage", _tf_message(types, dyn)))
        msgs.append((s, lay.ee_topic, "geometry_msgs/msg/PoseStamped",
                     _pose_stamped(types, lay.base_frame, m, s)))
    cl = CLOUD_LAYOUTS[lay.cloud_layout]
    for t, (pts, colors) in zip(demo.cloud_t, demo.clouds, strict=True):
        s = epoch + int(t)
        p, c, w, h = scene_cloud(pts, colors, opt_T_obj, lay.camera_width, lay.camera_height,
                                 organised=lay.organised)
        msgs.append((s, lay.cloud_topic, "sensor_msgs/msg/PointCloud2", encode(
            types, p, c, layout=cl, frame_id=lay.optical_frame, stamp=s, width=w, height=h,
            big_endian=lay.big_endian)))
    base_T_kf = base_T_obj @ matrices(demo.kf[:, :3], demo.kf[:, 3:])
    for t, m in zip(demo.kf_t, base_T_kf, strict=True):
        for s, msgtype, msg in _keyframe_messages(types, lay, epoch + int(t), m):
            msgs.append((s, lay.keyframe_topic, msgtype, msg))
    joint_state = types.types["sensor_msgs/msg/JointState"]
    for t, js in demo.joints:
        s = epoch + int(t)
        msgs.append((s, lay.joint_states_topic, "sensor_msgs/msg/JointState", joint_state(
            header=header(types, s, ""), name=list(js.names),
            position=np.asarray(js.positions, dtype=np.float64),
            velocity=np.asarray(js.velocities, dtype=np.float64),
            effort=np.asarray(js.efforts, dtype=np.float64))))
    return msgs


def _write_bag(out: Path, storage: str, msgs: list[tuple[int, str, str, Any]],
               latency_ns: int) -> dict[str, int]:
    """Write the messages in receive-time order (stamp + latency); return counts per topic."""
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

    types = typestore()
    counts: dict[str, int] = {}
    try:
        with Writer(out, version=9, storage_plugin=StoragePlugin[storage.upper()]) as writer:
            conns: dict[str, Any] = {}
            for s, topic, msgtype, msg in sorted(msgs, key=lambda r: r[0]):
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msgtype, typestore=types)
                writer.write(conns[topic], s + latency_ns, types.serialize_cdr(msg, msgtype))
                counts[topic] = counts.get(topic, 0) + 1
    except OSError as exc:
        raise output_error(out, exc, what="bag") from exc
    except WriterError as exc:
        raise InputError(f"{out}: cannot write the bag: {exc}") from exc
    return counts


@contextlib.contextmanager
def _new_folder(out: Path, *, replace: bool = False) -> Iterator[Path]:
    """A folder named like ``out`` inside a temporary folder next to it, renamed to
    ``out`` when the block succeeds; on any failure removed, so no half-written bag
    is left (the bag's files are named after its folder, hence the same name). With
    ``replace``, an existing ``out`` is moved aside only once the new one is complete."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        holder = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent))
    except OSError as exc:
        raise output_error(out, exc, what="bag") from exc
    try:
        try:
            yield holder / out.name
        except OutputError as exc:  # named by its final name
            raise OutputError(out, exc.what, exc.reason) from exc
        if (out.exists() or out.is_symlink()) and not replace:  # appeared meanwhile
            raise InputError(f"{out} appeared while the bag was written; not replacing it")
        try:
            if out.exists():
                os.rename(out, holder / ".replaced")  # removed with the holder below
            os.rename(holder / out.name, out)
        except OSError as exc:
            raise output_error(out, exc, what="bag") from exc
    finally:
        shutil.rmtree(holder, ignore_errors=True)


__all__ = ["DEFAULT_EPOCH_NS", "BagLayout", "ExportResult", "export_log"]
