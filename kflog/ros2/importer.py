"""A rosbag2 recording of one keyframe demonstration -> one kflog demonstration log.

What the importer reads (topic names and frames come from the caller, see
:class:`ImportOptions`):

- ``/tf`` and ``/tf_static`` (``tf2_msgs/msg/TFMessage``) into a :class:`TfBuffer`;
- the end effector's pose: from tf (``ee_frame``) or a ``geometry_msgs/msg/PoseStamped``
  topic (``ee_topic``, added to the buffer as one more edge), always in the object frame;
- keyframe instants from the keyframe topic (:mod:`kflog.ros2.keyframes`);
- ``sensor_msgs/msg/PointCloud2`` clouds (:mod:`kflog.ros2.pointcloud2`), moved into the
  object frame at their stamp and segmented by the simulation's open3d pipeline
  (``kflog.sim.segmentation``: crop box, table plane, clustering).

What the log holds, on kflog's topics (``kflog.constants.Topic``) and with kflog's frame
names (``world`` = the base frame, ``object``, ``camera`` = the clouds' frame):

- ``SESSION``: SessionInfo with ``time_origin_ns`` and ``source`` (bag, storage, topics,
  frames, config), and a one-line summary in ``notes``;
- ``TF`` at t = 0: world -> object (the object's pose at the first keyframe) and
  world -> camera, so Foxglove and Rerun place everything in 3D; and the bag's own
  ``/tf`` and ``/tf_static`` with the bag's frame names (:func:`bag_transforms`: static
  ones once at t = 0, dynamic ones at their stamps, at most about 10 Hz a frame), hung
  below ``world`` at the base frame;
- ``KEYFRAME`` and ``KEYFRAME_CLOUD`` at each keyframe instant: the pose (object frame)
  and the segmented object cloud nearest in time (what ``kflog learn`` reads);
- ``EE_POSE`` at 10 Hz and at every keyframe instant, and ``OBJECT_CLOUD`` at
  ``object_cloud_hz``;
- ``JOINT_STATES`` from a ``sensor_msgs/msg/JointState`` topic (``joint_states_topic``),
  at most about 10 Hz (:func:`subsample`), at header stamps.

**Times.** kflog's log times count from the start of the session. An imported log's time
0 is the bag's first message (or an earlier stamp, if a sender's clock ran a little
ahead), and ``SessionInfo.time_origin_ns`` is that instant in ns since the Unix epoch,
so ``time_origin_ns + log_time_ns`` is the source's own time. Instants are header stamps
wherever a message has one; receive times only for messages without (or with a zero
stamp).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError
from scipy.spatial.transform import Rotation

from kflog import __version__
from kflog._files import PARTIAL_SUFFIX, STAGED_SUFFIX, check_outputs, publish, staged_path
from kflog.constants import STREAM_PERIOD_NS, Frame, Topic
from kflog.errors import DataWarning, InputError, KflogError, OutputError
from kflog.ros2.bag import Bag
from kflog.ros2.clouds import CloudSegmenter, read_clouds
from kflog.ros2.config import ImportConfig
from kflog.ros2.keyframes import POSE_STAMPED, Marks, find_marks
from kflog.ros2.pointcloud2 import stamp_ns
from kflog.ros2.tf_buffer import TfBuffer, add_tf_message, matrices, strip_frame
from schemas import (
    WORKSPACE_BOUND_M,
    EndEffectorPose,
    FrameNames,
    FrameTransform,
    JointState,
    Keyframe,
    Pose,
    SessionInfo,
    SourceInfo,
    beyond_workspace,
)

TF_TYPE = "tf2_msgs/msg/TFMessage"
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
TF_TOPICS = ("/tf", "/tf_static")
#: kflog's frames in an imported log; a bag frame of the same name gets the prefix.
KFLOG_FRAMES = frozenset({Frame.WORLD.value, Frame.OBJECT.value, Frame.CAMERA.value})
BAG_FRAME_PREFIX = "ros2/"
#: The longest demonstration one bag may hold (s). The end-effector stream is sampled at
#: 10 Hz over its tf, so keyframes or end-effector transforms stamped further apart (a
#: stamp on another clock, decades away) are refused, not allocated; joint states and
#: stream clouds further than this from the keyframes are left out, with a warning.
MAX_DEMONSTRATION_S = 24 * 3600
_MAX_DEMONSTRATION_NS = MAX_DEMONSTRATION_S * 1_000_000_000


@dataclass(frozen=True)
class ImportOptions:
    """How to read a lab's bags: the flags of ``kflog import ros2``.

    Attributes
    ----------
    task : str
        The task name written to the log (``kflog learn`` groups demonstrations by it); a
        kflog task (``kflog.sim.tasks``) also gives the crop box and object name.
    cloud_topic, keyframe_topic : str
    object_frame : str
        The tf frame of the object; poses and clouds are written in it.
    ee_frame : str, optional
        The end effector's tf frame (e.g. ``fr3_hand_tcp``); needed unless ``ee_topic``.
    ee_topic : str, optional
        A ``geometry_msgs/msg/PoseStamped`` topic of the end effector, used instead of tf.
    base_frame : str, optional
        The frame written as kflog's ``world``; default the root of the object's tf tree.
    keyframe_button : int, optional
        Joy button marking keyframes.
    joint_states_topic : str, optional
        A ``sensor_msgs/msg/JointState`` topic of the arm, written as ``JOINT_STATES``.
    config : ImportConfig
    config_path : str
        Recorded in the log's provenance.
    """

    task: str
    cloud_topic: str
    keyframe_topic: str
    object_frame: str
    ee_frame: str | None = None
    ee_topic: str | None = None
    base_frame: str | None = None
    keyframe_button: int | None = None
    joint_states_topic: str | None = None
    config: ImportConfig = field(default_factory=ImportConfig)
    config_path: str = ""


@dataclass(frozen=True)
class ImportResult:
    """One imported bag.

    Attributes
    ----------
    bag, log : Path
    poses : array of shape (m, 7)
        Keyframe poses in the object frame (x, y, z, qx, qy, qz, qw), as written.
    times_ns : array of shape (m,)
        Keyframe instants (ns since the epoch, the bag's clock).
    cloud_points : list of int
        Object points in each keyframe cloud after segmentation.
    time_origin_ns : int
        The epoch instant of log time 0.
    n_ee_samples, n_stream_clouds : int
    duplicate_keyframes : int
        Keyframe marks merged into another of the same stamp.
    duplicate_transforms : int
        ``/tf`` (and ``--ee-topic``) samples that repeat a stamp of their edge (the last
        of each stamp is used); a warning names the edges where they differ.
    warnings : tuple of str
        What the import doubted (also issued as :class:`kflog.errors.DataWarning`).
    """

    bag: Path
    log: Path
    poses: np.ndarray
    times_ns: np.ndarray
    cloud_points: list[int]
    time_origin_ns: int
    n_ee_samples: int
    n_stream_clouds: int
    duplicate_keyframes: int = 0
    duplicate_transforms: int = 0
    warnings: tuple[str, ...] = ()


def log_name(bag: str | Path) -> str:
    """File name of a bag's imported log: ``<bag folder or file stem>.mcap``."""
    p = Path(bag)
    return f"{p.name if p.is_dir() else p.stem}.mcap"


def _pose7(m: np.ndarray) -> np.ndarray:
    """Poses (n, 7) from matrices (n, 4, 4), quaternions continuous along the sequence."""
    q = Rotation.from_matrix(m[:, :3, :3]).as_quat()
    if len(q):
        if q[0, np.argmax(np.abs(q[0]))] < 0:
            q[0] = -q[0]
        for i in range(1, len(q)):
            if q[i] @ q[i - 1] < 0:
                q[i] = -q[i]
    return np.concatenate([m[:, :3, 3], q], axis=1)


class _Importer:
    """One bag's import; :meth:`run` does it all."""

    def __init__(self, bag: Bag, opts: ImportOptions) -> None:
        self.bag, self.opts, self.cfg = bag, opts, opts.config
        self.where = str(bag.path)
        self.tf = TfBuffer(self.where, int(self.cfg.tf_tolerance_s * 1e9))
        self.ee_source = strip_frame(opts.ee_frame or "")
        self.object = strip_frame(opts.object_frame)
        self.crop_min, self.crop_max, self.object_name = check_options(opts)

    def at(self, t: int) -> str:
        """``t = ... ns (x.xxx s into the bag)`` for errors."""
        return f"t = {t} ns ({(t - self.bag.start_ns) / 1e9:.3f} s into the bag)"

    def check_positions(self, positions: np.ndarray, times: np.ndarray, what: str) -> None:
        """Refuse positions (n, 3) beyond the workspace bound, naming ``what`` and the time.

        Each transform of the bag was checked as it was read; a chain of them can still
        add up to more (e.g. two 90 m edges), so what the log is given is checked too.
        """
        far = beyond_workspace(np.asarray(positions, dtype=float).reshape(-1, 3))
        if far is not None:
            i, v = far
            raise InputError(
                f"{self.where}: {what} at {self.at(int(times[i // 3]))}: {'xyz'[i % 3]} = "
                f"{v:.6g} m is beyond the workspace bound of +-{WORKSPACE_BOUND_M:g} m "
                "(schemas.WORKSPACE_BOUND_M)")

    def doubts(self, marks: Marks) -> tuple[list[str], int]:
        """Warnings about the keyframe marks and the transforms; and the tf duplicates."""
        out = []
        kf = marks.duplicate_warning(f"{self.where}: {self.opts.keyframe_topic}", self.at)
        if kf:
            out.append(kf)
        dups = self.tf.duplicate_stamps()
        conflicting = [d for d in dups if d[3]]  # an exact repeat changes nothing: counted
        for parent, child, n, differ, first in conflicting[:5]:
            out.append(f"{self.where}: {n} transform(s) {parent!r} -> {child!r} repeat the "
                       f"stamp of an earlier one (first at {self.at(first)}), {differ} with "
                       "another value; the last of each stamp is used")
        if len(conflicting) > 5:
            out.append(f"{self.where}: ... and {len(conflicting) - 5} more edge(s) with "
                       "conflicting transforms on one stamp")
        return out, sum(d[2] for d in dups)

    # ------------------------------------------------------------------ pass 1
    def read_small_topics(self) -> Marks:
        """Fill the tf buffer (tf, tf_static, ee topic) and find the keyframe marks."""
        o = self.opts
        bag = self.bag
        bag.require(o.cloud_topic, "--cloud-topic", (CLOUD_TYPE,))
        kf_type = bag.require(o.keyframe_topic, "--keyframe-topic")
        topics = [t for t in ("/tf", "/tf_static") if bag.topics.get(t) == TF_TYPE]
        if o.ee_topic:
            bag.require(o.ee_topic, "--ee-topic", (POSE_STAMPED,))
            self.ee_source = f"{o.ee_topic} (PoseStamped)"
            topics.append(o.ee_topic)
        kf_msgs: list[tuple[int, Any]] = []
        for topic, received, msg in bag.messages([*topics, o.keyframe_topic]):
            if topic == o.keyframe_topic:
                kf_msgs.append((received, msg))
            elif topic in ("/tf", "/tf_static"):
                add_tf_message(self.tf, msg, topic, received)
            elif topic == o.ee_topic:
                p, q = msg.pose.position, msg.pose.orientation
                self.tf.add(msg.header.frame_id, self.ee_source,
                            stamp_ns(msg.header.stamp) or received, np.array([p.x, p.y, p.z]),
                            np.array([q.x, q.y, q.z, q.w]), static=False, topic=o.ee_topic)
        self._add_config_object_pose()
        marks = find_marks(kf_msgs, kf_type, button=o.keyframe_button,
                           where=f"{self.where}: {o.keyframe_topic}")
        if not len(marks.times_ns):
            what = (f"button {o.keyframe_button} never goes from 0 to 1"
                    if o.keyframe_button is not None else "none marks a keyframe")
            raise InputError(f"{self.where}: no keyframes on {o.keyframe_topic} ({kf_type}): "
                             f"{marks.n_messages} message(s), {what}")
        first, last = int(marks.times_ns[0]), int(marks.times_ns[-1])
        if last - first > _MAX_DEMONSTRATION_NS:
            raise InputError(
                f"{self.where}: {o.keyframe_topic}: the keyframes are stamped from "
                f"{self.at(first)} to {self.at(last)}, {(last - first) / 1e9:.6g} s apart; one "
                f"demonstration lasts at most {MAX_DEMONSTRATION_S // 3600} h (is a "
                "publisher's clock unset, or another clock than the bag's?)")
        return marks

    def window(self, marks: Marks) -> tuple[int, int]:
        """The instants (ns) the log may hold: from :data:`MAX_DEMONSTRATION_S` before the
        first keyframe (but not before 1970) to as long after the last."""
        return (max(0, int(marks.times_ns[0]) - _MAX_DEMONSTRATION_NS),
                int(marks.times_ns[-1]) + _MAX_DEMONSTRATION_NS)

    def within(self, samples: list[tuple[int, Any]], window: tuple[int, int], topic: str,
               what: str, doubts: list[str]) -> list[tuple[int, Any]]:
        """The ``(stamp, message)`` samples inside ``window``; a warning in ``doubts``
        counts the others."""
        keep = [r for r in samples if window[0] <= r[0] <= window[1]]
        if len(keep) < len(samples):
            far = next(r[0] for r in samples if not window[0] <= r[0] <= window[1])
            doubts.append(
                f"{self.where}: {topic}: {len(samples) - len(keep)} {what} stamped more than "
                f"{MAX_DEMONSTRATION_S // 3600} h from the keyframes or before 1970 (the first "
                f"at {self.at(far)}) left out of the log (is a publisher's clock unset, or "
                "another clock than the keyframes'?)")
        return keep

    def _add_config_object_pose(self) -> None:
        op = self.cfg.object_pose
        if op is None:
            return
        if self.tf.has_frame(self.object) and self.tf.parent(self.object) is not None:
            raise InputError(f"{self.where}: the config gives {self.object!r} a fixed pose but "
                             f"/tf also has it (parent {self.tf.parent(self.object)!r}); drop one")
        parent = op.frame or self.opts.base_frame
        if parent is None:
            raise InputError(f"{self.where}: config object_pose needs a frame (object_pose.frame "
                             "or --base-frame)")
        self.tf.add(parent, self.object, 0, np.asarray(op.position),
                    np.asarray(op.orientation), static=True, topic="config object_pose")

    def check_frames(self) -> str:
        """Check the object and end-effector frames; return the base frame."""
        if not self.tf.has_frame(self.object):
            self.tf.ancestors(self.object)  # raises listing the known frames
        if not self.opts.ee_topic:
            self.tf.ancestors(self.ee_source)
        self.tf.chain(self.object, self.ee_source)
        base = strip_frame(self.opts.base_frame) if self.opts.base_frame else self.tf.root(
            self.object)
        self.tf.chain(base, self.object)
        return base

    def joint_states(self, window: tuple[int, int], doubts: list[str]
                     ) -> list[tuple[int, JointState]]:
        """The joint-state topic's messages in ``window``, at most about 10 Hz: (stamp ns,
        JointState); a warning in ``doubts`` counts those outside it."""
        topic = self.opts.joint_states_topic
        if not topic:
            return []
        self.bag.require(topic, "--joint-states-topic", (JOINT_STATE_TYPE,))
        rows = []
        for _, received, msg in self.bag.messages([topic]):
            t = stamp_ns(msg.header.stamp) or received
            names = list(msg.name)
            n = len(names)
            try:
                rows.append((t, JointState(
                    names=names, positions=[float(v) for v in msg.position],
                    velocities=[float(v) for v in msg.velocity] if len(msg.velocity) == n else [],
                    efforts=[float(v) for v in msg.effort] if len(msg.effort) == n else [])))
            except ValidationError as exc:  # NaN, or positions not one per name
                from kflog.log.reader import validation_reasons

                raise InputError(f"{self.where}: {topic} at {self.at(t)}: not a usable joint "
                                 f"state ({validation_reasons(exc)})") from None
        rows = self.within(sorted(rows, key=lambda r: r[0]), window, topic, "joint state(s)",
                           doubts)
        keep = subsample(np.array([t for t, _ in rows], dtype=np.int64))
        return [rows[int(i)] for i in keep]

    # ------------------------------------------------------------------ poses
    def ee(self, times: np.ndarray) -> np.ndarray:
        """End-effector poses (n, 4, 4) in the object frame."""
        return self.tf.lookup(self.object, self.ee_source, times)

    def keyframe_poses(self, marks: Marks) -> tuple[np.ndarray, str]:
        """Keyframe poses (m, 7) in the object frame and which source they came from."""
        mode = self.cfg.keyframe_pose
        if mode == "auto":
            mode = "message" if marks.poses is not None else "ee"
        if mode == "message" and marks.poses is None:
            raise InputError(f"{self.where}: config keyframe_pose 'message' needs a "
                             f"{POSE_STAMPED} keyframe topic ({self.opts.keyframe_topic} is "
                             f"{self.bag.topics[self.opts.keyframe_topic]})")
        out = []
        for k, t in enumerate(marks.times_ns):
            try:
                if mode == "message":
                    frame, p = marks.poses[k]
                    m = self.tf.lookup(self.object, frame, int(t)) @ matrices(p[None, :3],
                                                                              p[None, 3:])[0]
                else:
                    m = self.ee(np.array([t]))[0]
            except InputError as exc:
                raise InputError(f"{exc} (keyframe {k + 1} at {self.at(int(t))})") from None
            out.append(m)
        poses = _pose7(np.asarray(out))
        self.check_positions(poses[:, :3], marks.times_ns,
                             f"keyframe pose in {self.object!r} (from {mode})")
        return poses, mode

    def ee_stream(self, marks: Marks, window: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Stream times (n,) and EE poses (n, 7): 10 Hz over the EE's span within
        ``window``, plus keyframes.

        Raises
        ------
        InputError
            When the EE's transforms (or, for an all-static chain, the bag's receive
            times) span more than :data:`MAX_DEMONSTRATION_S`.
        """
        span = self.tf.span(self.object, self.ee_source)
        if span is not None and span[1] - span[0] > _MAX_DEMONSTRATION_NS:
            parent, child, topic, first, last = max(
                self.tf.dynamic_edges(self.object, self.ee_source), key=lambda e: e[4] - e[3])
            raise InputError(
                f"{self.where}: {topic}: the transforms {parent!r} -> {child!r} are stamped from "
                f"{self.at(first)} to {self.at(last)}, {(last - first) / 1e9:.6g} s apart; "
                f"one demonstration lasts at most {MAX_DEMONSTRATION_S // 3600} h (is a "
                "publisher's clock unset, or another clock than the bag's?)")
        if span is None:
            span = (self.bag.start_ns, self.bag.end_ns)
            if span[1] - span[0] > _MAX_DEMONSTRATION_NS:
                raise InputError(
                    f"{self.where}: the bag's messages were received over "
                    f"{(span[1] - span[0]) / 1e9:.6g} s; one demonstration lasts at most "
                    f"{MAX_DEMONSTRATION_S // 3600} h")
        span = (max(span[0], window[0]), min(span[1], window[1]))
        grid = np.arange(span[0], span[1] + 1, STREAM_PERIOD_NS, dtype=np.int64)
        kf = marks.times_ns[(marks.times_ns >= span[0]) & (marks.times_ns <= span[1])]
        times = np.union1d(grid, kf)
        if not len(times):
            return times, np.zeros((0, 7))
        poses = _pose7(self.ee(times))
        self.check_positions(poses[:, :3], times,
                             f"end-effector pose ({self.ee_source!r} in {self.object!r})")
        return times, poses

def check_options(opts: ImportOptions) -> tuple[np.ndarray, np.ndarray, str]:
    """Check what does not depend on a bag; return the crop box and the object's name.

    Returns
    -------
    crop_min, crop_max : arrays of shape (3,)
        The segmentation crop box (object frame), from the config or the task.
    object_name : str

    Raises
    ------
    InputError
        Neither --ee-frame nor --ee-topic, /tf or /tf_static as the keyframe topic, a
        negative button, or no crop box.
    """
    from kflog.sim.tasks import TASKS

    if not opts.ee_frame and not opts.ee_topic:
        raise InputError("give --ee-frame (the end effector's tf frame) or --ee-topic")
    if opts.keyframe_topic in TF_TOPICS:
        raise InputError(f"--keyframe-topic {opts.keyframe_topic!r}: {opts.keyframe_topic} "
                         "carries transforms, it marks no keyframes; give the topic your "
                         "keyframe button or tool publishes on (e.g. /keyframe or /joy)")
    if opts.keyframe_button is not None and opts.keyframe_button < 0:
        raise InputError(f"--keyframe-button must be >= 0 (got {opts.keyframe_button})")
    cfg, spec = opts.config, TASKS.get(opts.task)
    lo = cfg.crop_min or (spec.crop_min if spec else None)
    hi = cfg.crop_max or (spec.crop_max if spec else None)
    if lo is None or hi is None:
        raise InputError(
            f"task {opts.task!r} is not one of kflog's ({', '.join(TASKS)}), so the config must "
            "give the crop box: crop_min and crop_max (object frame, m)")
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if np.any(lo >= hi):
        raise InputError(f"crop box: crop_min {lo.tolist()} must be below crop_max "
                         f"{hi.tolist()} on every axis")
    name = cfg.object_name or (spec.object_name if spec else strip_frame(opts.object_frame))
    return lo, hi, name


def _transform(parent: str, child: str, m: np.ndarray) -> FrameTransform:
    p = _pose7(m[None])[0]
    return FrameTransform(parent_frame_id=parent, child_frame_id=child,
                          translation=p[:3].tolist(), rotation=p[3:].tolist())


def subsample(times: np.ndarray, period_ns: int = STREAM_PERIOD_NS) -> np.ndarray:
    """Indices of sorted ``times`` kept at about one per ``period_ns``: of the samples
    nearest each multiple of the period after the first stamp, the nearest one; and the
    last sample.

    A stream at or below the rate keeps every sample (jitter included); a faster one
    keeps one sample a period.
    """
    if len(times) < 2:
        return np.arange(len(times))
    rel = np.asarray(times, dtype=np.int64) - int(times[0])
    slot = (rel + period_ns // 2) // period_ns
    order = np.lexsort((np.abs(rel - slot * period_ns), slot))
    first = np.append(True, slot[order][1:] != slot[order][:-1])
    return np.union1d(order[first], [len(times) - 1])


def bag_frame_name(frame: str, merge_world: bool = False) -> str:
    """The name a bag's tf frame gets in the imported log: its own, unless it is one of
    kflog's frames (``world``, ``object``, ``camera``), which get :data:`BAG_FRAME_PREFIX`
    (``merge_world``: the bag's ``world`` is kflog's, when it is the base frame and a root).
    """
    if frame in KFLOG_FRAMES and not (merge_world and frame == Frame.WORLD.value):
        return BAG_FRAME_PREFIX + frame
    return frame


def bag_transforms(tf: TfBuffer, base: str, origin_ns: int, link_ns: int, *,
                   end_ns: int | None = None) -> list[tuple[int, FrameTransform]]:
    """The bag's own ``/tf`` and ``/tf_static`` as ``(log time ns, FrameTransform)``.

    Every frame keeps its bag name (see :func:`bag_frame_name`). A ``/tf_static`` edge is
    written once at t = 0 (its latest value); a ``/tf`` edge at its stamps minus
    ``origin_ns``, subsampled to about :data:`kflog.constants.STREAM_HZ` (10 Hz) when it is
    published faster (:func:`subsample`); stamps before the log's time 0 (or after
    ``end_ns``, the end of the demonstration's window) are dropped. One
    static ``world -> <root of the base frame's tree>`` at t = 0 hangs the bag's tree
    below kflog's world (= the base frame, as at the first keyframe, ``link_ns``), so the
    viewers show it with the keyframes and clouds. Edges from ``--ee-topic`` or the
    config's object pose are not the bag's /tf and are left out.
    """
    edges = tf.edges()
    if not edges:
        return []
    end = np.iinfo(np.int64).max if end_ns is None else end_ns
    root = tf.root(base) if tf.has_frame(base) else base
    merge = base == Frame.WORLD.value and root == base
    out: list[tuple[int, FrameTransform]] = []
    for e in edges:
        parent, child = bag_frame_name(e.parent, merge), bag_frame_name(e.child, merge)
        if e.static:
            idx, times = np.array([len(e.times) - 1]), np.zeros(1, dtype=np.int64)
        else:
            late = (e.times >= origin_ns) & (e.times <= end)
            idx = np.flatnonzero(late)[subsample(e.times[late])]
            times = e.times[idx] - origin_ns
        out += [(int(t), FrameTransform(
            parent_frame_id=parent, child_frame_id=child, translation=e.translations[i].tolist(),
            rotation=e.quats[i].tolist())) for t, i in zip(times, idx, strict=True)]
    if not merge and any(root in (e.parent, e.child) for e in edges):
        try:
            out.append((0, _transform(Frame.WORLD.value, bag_frame_name(root),
                                      tf.lookup(base, root, link_ns))))
        except InputError:
            pass  # the base is not placed in its tree then: the bag's tree stands alone
    return out


def import_bag(bag: str | Path, out: str | Path, opts: ImportOptions, *,
               demo_index: int = 0) -> ImportResult:
    """Import one bag (one demonstration) into the kflog log ``out``.

    Parameters
    ----------
    bag : str or Path
        A rosbag2 folder, or a ``.mcap`` or ``.db3`` file.
    out : str or Path
        The log to write (``.mcap``). Nothing is written when the import fails.
    opts : ImportOptions
    demo_index : int
        Written to the SessionInfo.

    Raises
    ------
    InputError
        Naming the bag, the topic or frame, and the value or time that is wrong.
    """
    check_options(opts)
    with Bag(bag) as b:
        imp = _Importer(b, opts)
        marks = imp.read_small_topics()
        doubts, tf_dups = imp.doubts(marks)
        for d in doubts:
            warnings.warn(d, DataWarning, stacklevel=2)
        base = imp.check_frames()
        window = imp.window(marks)
        poses, pose_mode = imp.keyframe_poses(marks)
        ee_t, ee_poses = imp.ee_stream(marks, window)
        later: list[str] = []
        joints = imp.joint_states(window, later)
        clouds = read_clouds(CloudSegmenter(imp.tf, imp.object, imp.crop_min, imp.crop_max,
                                            opts.config, b, opts.cloud_topic, imp.at),
                             marks.times_ns)
        clouds = replace(clouds, stream=imp.within(clouds.stream, window, opts.cloud_topic,
                                                   "stream cloud(s)", later))
        for d in later:
            warnings.warn(d, DataWarning, stacklevel=2)
        doubts += later
        world_object = imp.tf.lookup(base, imp.object, int(marks.times_ns[0]))
        world_camera = imp.tf.lookup(base, clouds.frame, clouds.keyframes[0][0])
        imp.check_positions(world_object[None, :3, 3], marks.times_ns[:1],
                            f"object pose ({imp.object!r} in {base!r})")
        imp.check_positions(world_camera[None, :3, 3], [clouds.keyframes[0][0]],
                            f"camera pose ({clouds.frame!r} in {base!r})")
    received = [b.start_ns] if window[0] <= b.start_ns <= window[1] else []
    origin = int(min([*received, int(marks.times_ns.min()), *ee_t[:1].tolist(),
                      *[t for t, _ in clouds.stream[:1]], *[t for t, _ in joints[:1]]]))
    source = SourceInfo(
        path=str(Path(bag).resolve()), storage=b.storage, cloud_topic=opts.cloud_topic,
        keyframe_topic=opts.keyframe_topic, keyframe_type=b.topics[opts.keyframe_topic],
        keyframe_button=opts.keyframe_button, keyframe_time=marks.clock,
        keyframe_pose=pose_mode, ee_topic=opts.ee_topic or "", base_frame=base,
        object_frame=imp.object, ee_frame=strip_frame(opts.ee_frame or ""),
        cloud_frame=clouds.frame, object_pose="config" if opts.config.object_pose else "tf",
        config=opts.config_path)
    session = _session(opts, source, imp.object_name, demo_index, origin,
                       (b.end_ns - b.start_ns) / 1e9)
    try:
        bag_tf = bag_transforms(imp.tf, base, origin, int(marks.times_ns[0]),
                                end_ns=window[1])
        rows = _rows(marks, poses, ee_t, ee_poses, clouds, world_object, world_camera,
                     bag_tf, origin, joints)
    except ValidationError as exc:  # a check above missed something: still name it
        from kflog.log.reader import validation_reasons

        raise InputError(f"{b.path}: cannot write the log: {validation_reasons(exc)}"
                         ) from None
    _write(Path(out), session, rows)
    return ImportResult(bag=Path(bag), log=Path(out), poses=poses, times_ns=marks.times_ns,
                        cloud_points=[len(c.points) for _, c in clouds.keyframes],
                        time_origin_ns=origin, n_ee_samples=len(ee_t),
                        n_stream_clouds=len(clouds.stream),
                        duplicate_keyframes=marks.duplicates, duplicate_transforms=tf_dups,
                        warnings=tuple(doubts))


def _rows(marks: Marks, poses: np.ndarray, ee_t: np.ndarray, ee_poses: np.ndarray,
          clouds: Any, world_object: np.ndarray, world_camera: np.ndarray,
          bag_tf: list[tuple[int, FrameTransform]], origin: int,
          joints: list[tuple[int, Any]] = ()) -> list[tuple[int, int, str, Any]]:
    """The log's messages as ``(log time, order, topic, message)``."""
    rows: list[tuple[int, int, str, Any]] = [
        (0, 0, Topic.TF, _transform(Frame.WORLD.value, Frame.OBJECT.value, world_object)),
        (0, 1, Topic.TF, _transform(Frame.WORLD.value, Frame.CAMERA.value, world_camera))]
    rows += [(int(t) - origin, 2, Topic.EE_POSE, EndEffectorPose(
        frame_id=Frame.OBJECT.value, pose=Pose.from_array(p)))
        for t, p in zip(ee_t, ee_poses, strict=True)]
    rows += [(t - origin, 3, Topic.OBJECT_CLOUD, c) for t, c in clouds.stream]
    for k, (t, pose) in enumerate(zip(marks.times_ns, poses, strict=True)):
        rows.append((int(t) - origin, 4, Topic.KEYFRAME, Keyframe(
            index=k, pose=Pose.from_array(pose), frame_id=Frame.OBJECT.value)))
        rows.append((int(t) - origin, 5, Topic.KEYFRAME_CLOUD, clouds.keyframes[k][1]))
    rows += [(t, 6, Topic.TF, m) for t, m in bag_tf]
    rows += [(t - origin, 7, Topic.JOINT_STATES, js) for t, js in joints]
    return rows


def _session(opts: ImportOptions, source: SourceInfo, object_name: str, demo_index: int,
             origin: int, duration_s: float) -> SessionInfo:
    """The imported log's SessionInfo, with a one-line summary in ``notes``."""
    when = datetime.fromtimestamp(origin / 1e9, tz=UTC).isoformat(timespec="milliseconds")
    ee = opts.ee_topic or source.ee_frame
    return SessionInfo(
        kind="demonstration", task=opts.task, object_name=object_name,
        teacher=opts.config.teacher, robot=opts.config.robot, software_version=__version__,
        frames=FrameNames(end_effector=ee), demo_index=demo_index, time_origin_ns=origin,
        source=source,
        notes=(f"imported from rosbag2 {source.path} ({source.storage}, {duration_s:.1f} s): "
               f"keyframes {opts.keyframe_topic}, clouds {opts.cloud_topic} in "
               f"{source.cloud_frame}, end effector {ee} in {source.object_frame}; log time 0 "
               f"= {when}"))


def _write(path: Path, session: SessionInfo, rows: list[tuple[int, int, str, Any]]) -> None:
    """Write the log as ``NAME.part``, then rename it to ``path``; a failure (a full disk)
    leaves neither ``NAME.part`` nor its ``.partial`` (the bag can be imported again)."""
    from kflog.log import LogWriter

    rows.sort(key=lambda r: (r[0], r[1]))
    tmp = staged_path(path)
    try:
        w = LogWriter(tmp, session=session)  # refuses an existing NAME.part(.partial)
    except OutputError as exc:  # named by its final name, not NAME.part
        raise OutputError(path, exc.what, exc.reason) from exc
    try:
        with w:
            for t, _, topic, msg in rows:
                w.write(topic, msg, t)
        publish(tmp, path, overwrite=True, what="log")  # existing logs: import_bags
    except OutputError as exc:
        raise OutputError(path, exc.what, exc.reason) from exc
    finally:
        tmp.unlink(missing_ok=True)
        w.partial_path.unlink(missing_ok=True)


def import_bags(bags: Sequence[str | Path], out_dir: str | Path, opts: ImportOptions, *,
                on_result: Callable[[Path, ImportResult | KflogError], None] | None = None,
                overwrite: bool = False) -> list[ImportResult | KflogError]:
    """Import several bags (one demonstration each) into ``out_dir``; one bad bag stops none.

    Parameters
    ----------
    bags : sequence of str or Path
    out_dir : str or Path
        Created if missing; each log is named by :func:`log_name`.
    opts : ImportOptions
    on_result : callable, optional
        Called with each bag and its ImportResult or error, as it finishes.
    overwrite : bool
        Replace logs that exist in ``out_dir`` (otherwise InputError before any import,
        naming them).

    Returns
    -------
    list of ImportResult or KflogError, in the order of ``bags``.

    Raises
    ------
    InputError
        Before any import: no bags, two bags with the same log name, an existing log
        (without ``overwrite``), or an output folder that cannot be created.
    """
    if not bags:
        raise InputError("no bags given")
    check_options(opts)
    names: dict[str, str] = {}
    for bag in bags:
        n = log_name(bag)
        if n in names:
            raise InputError(f"bags {names[n]} and {bag} would both be imported as {n}; rename "
                             "one")
        names[n] = str(bag)
    out = Path(out_dir)
    check_outputs([*(("the bag", b) for b in bags), ("--config", opts.config_path or None)],
                  [(f"imported log of {bag}", out / log_name(bag)) for bag in bags],
                  temporaries=(PARTIAL_SUFFIX, STAGED_SUFFIX, STAGED_SUFFIX + PARTIAL_SUFFIX))
    existing = [str(out / n) for n in names if (out / n).exists()]
    if existing and not overwrite:
        raise InputError(f"{', '.join(existing)}: log exists; not overwriting it (pass "
                         "--overwrite to replace it, or choose another --out)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output directory {out}: {exc}") from exc
    results: list[ImportResult | KflogError] = []
    for i, bag in enumerate(bags):
        try:
            r: ImportResult | KflogError = import_bag(bag, out / log_name(bag), opts,
                                                      demo_index=i)
        except KflogError as exc:
            r = exc
        except Exception as exc:  # rosbags on a malformed file: this bag only
            r = InputError(f"{bag}: cannot import the bag ({type(exc).__name__}: {exc})")
        results.append(r)
        if on_result is not None:
            on_result(Path(bag), r)
    return results


__all__ = ["BAG_FRAME_PREFIX", "MAX_DEMONSTRATION_S", "ImportOptions", "ImportResult",
           "bag_frame_name", "bag_transforms", "check_options", "import_bag", "import_bags",
           "log_name", "subsample"]
