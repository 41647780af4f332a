"""Record keyframe demonstrations, one MCAP log per demonstration.

A log holds (topics from ``kflog.constants.Topic``):

- ``SESSION``: SessionInfo (kind ``"demonstration"``), also the MCAP metadata record;
- ``TF``: the static world -> object FrameTransform at t = 0;
- ``KEYFRAME`` and ``KEYFRAME_CLOUD``: one Keyframe (the pose the teacher marked, in
  the object frame, with the teacher's label and no goal features yet) and one object
  PointCloud per keyframe, at the instant the robot reached it. The measured tool pose
  at that instant is on ``EE_POSE`` (it differs by a few mm where the tool presses on
  the object, e.g. a lid that is already shut);
- ``EE_POSE``, ``OBJECT_CLOUD``, ``GROUND_TRUTH``: the 10 Hz streams (object frame);
- ``JOINT_STATES``: the arm's joints at each 10 Hz sample, and on ``TF`` each URDF link
  in its parent link (movable joints at 10 Hz, fixed ones and ``world -> panda_link0``
  at t = 0; :class:`kflog.record.frames.LinkFrames`);
- ``CAMERA_RGB``, ``CAMERA_DEPTH`` (and ``CAMERA_CALIBRATION`` once): the camera's images
  at each keyframe and at ``images_hz`` between them (:mod:`kflog.record.images`;
  ``images_hz=None``, ``kflog record --images off``: none);
- ``KEYFRAME_MARKERS``: each keyframe as a ``foxglove.SceneUpdate`` entity (a small
  sphere and its label, object frame), for Foxglove's 3D panel.

Log times are nanoseconds of simulated time since the demonstration started. Demo ``d``
of a recording with seed ``s`` uses :func:`demo_seed` ``(s, d)`` for both the teacher
and the environment, so the same seed gives the same keyframes.

A demonstration is streamed to disk while it is simulated: each sample is written as
it is taken and flushed at least every ``_STREAM_FLUSH_S`` (0.25 s), keyframes as they
are reached, to ``NAME.mcap.partial``, renamed ``NAME.mcap`` when the demonstration
ends (a failed one redone with ``redo_failed`` then moves to ``rejected/``).
A crash leaves ``NAME.mcap.partial`` (``kflog recover`` turns it into ``NAME.mcap``).
An existing log is never replaced without ``overwrite``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, TypeVar

import numpy as np

from kflog import __version__
from kflog._files import PARTIAL_SUFFIX, publish
from kflog.constants import Frame, Topic
from kflog.errors import InputError
from kflog.log import LogWriter
from kflog.record.frames import LinkFrames, hand_poses, robot_links, scene_frames
from kflog.record.images import IMAGE_HZ, ImageStream
from kflog.robot import Execution, joint_states
from kflog.sim.camera import CameraConfig
from kflog.sim.env import PandaTaskEnv
from kflog.sim.tasks import TCP_OFFSET, get_task
from kflog.sim.teachers import TEACHERS
from schemas import (
    EndEffectorPose,
    FrameTransform,
    JointState,
    Keyframe,
    ObjectGroundTruth,
    PointCloud,
    Pose,
    SceneEntity,
    SceneUpdate,
    SessionInfo,
    SphereMarker,
    TextMarker,
)

if TYPE_CHECKING:
    pass


@dataclass(frozen=True)
class DemoResult:
    """One recorded demonstration.

    Attributes
    ----------
    path : Path
        The MCAP log.
    keyframes : array of shape (m, 7)
        The teacher's keyframe poses (object frame; what the log holds on ``KEYFRAME``).
    measured : array of shape (m, 7)
        The measured tool poses when each keyframe was reached.
    labels : list of str
    task_success : bool
        The task's physical success test at the end of the demonstration.
    n_samples : int
        Number of 10 Hz samples.
    """

    path: Path
    keyframes: np.ndarray
    measured: np.ndarray
    labels: list[str]
    task_success: bool
    n_samples: int


def demo_seed(seed: int, demo_index: int) -> int:
    """The seed of demonstration ``demo_index`` of a recording seeded with ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(demo_index)]).generate_state(1)[0])


def demo_filename(task: str, teacher: str, seed: int, demo_index: int) -> str:
    """File name of a demonstration log, e.g. ``close-box-1_expert_s0_d00.mcap``."""
    return f"{task}_{teacher}_s{seed}_d{demo_index:02d}.mcap"


#: Colour (r, g, b, a in [0, 1]) and diameter (m) of a keyframe marker, the viewer's orange.
_MARKER_RGBA = [205 / 255, 105 / 255, 0.0, 1.0]
_MARKER_M = 0.012


def keyframe_marker(k: int, pose: np.ndarray, label: str) -> SceneUpdate:
    """Keyframe ``k`` (pose (7,), object frame) as a Foxglove marker: a sphere and the label
    ``kf k+1 label`` 2 cm above it (entity ``keyframe k``; a later one of that id replaces it)."""
    p = Pose.from_array(pose)
    above = Pose(position=[p.position[0], p.position[1], p.position[2] + 0.02],
                 orientation=p.orientation)
    text = f"kf {k + 1}" + (f" {label}" if label else "")
    return SceneUpdate(entities=[SceneEntity(
        id=f"keyframe {k}", frame_id=Frame.OBJECT.value,
        spheres=[SphereMarker(pose=p, size=[_MARKER_M] * 3, color=_MARKER_RGBA)],
        texts=[TextMarker(pose=above, text=text, font_size=14.0, color=_MARKER_RGBA)])])


def _cloud(points: np.ndarray) -> PointCloud:
    return PointCloud(frame_id=Frame.OBJECT.value, points=points)


#: While streaming, a sample is flushed to disk (``LogWriter.flush``) when the last flush
#: is this old (s). The writer's background thread flushes every second too, but it is
#: starved while pybullet renders the next frame holding the GIL (0.5 s at 640x480, 0.9 s
#: at 1280x960 on the 2-core machine); flushing on the caller's thread bounds what a
#: crash loses at any resolution.
_STREAM_FLUSH_S = 0.25


class DemoStream:
    """Writes the messages of one demonstration log, sample by sample, as they come.

    Writes the static ``TF`` at time 0 when created; :meth:`sample` and
    :meth:`keyframe` have the signatures of ``PandaTaskEnv.execute``'s ``on_sample``
    and ``on_keyframe``. ``t0_ns`` (the session clock when the demonstration started)
    is subtracted from every sample time. ``live``: flush to disk at least every
    ``_STREAM_FLUSH_S`` of wall time (the demonstration is being recorded now).
    ``links``: the robot's URDF links, written on ``TF`` from each sample's joints.
    ``joint_names``: the robot's (:func:`kflog.robot.robot_joint_names`), for
    :meth:`chunk` to read the joints of an Execution. ``images``: writes the camera's
    images at the samples and keyframes (:class:`kflog.record.images.ImageStream`).
    """

    def __init__(self, w: LogWriter, object_pose_world: np.ndarray, labels: list[str],
                 t0_ns: int, *, live: bool = False, camera_pose_world: np.ndarray | None = None,
                 hand_offset: float | None = None, links: LinkFrames | None = None,
                 joint_names: list[str] | None = None, images: ImageStream | None = None,
                 ) -> None:
        self._w = w
        self._images = images
        self._labels = labels
        self._t0 = int(t0_ns)
        self._live = live
        self._flushed = time.monotonic()
        self._times: list[int] = []
        self._keyframes = 0  # keyframes written by chunk()
        w.write(Topic.TF, FrameTransform(
            parent_frame_id=Frame.WORLD.value, child_frame_id=Frame.OBJECT.value,
            translation=object_pose_world[:3].tolist(),
            rotation=object_pose_world[3:].tolist()), 0)
        if camera_pose_world is not None:  # world -> camera, where the robot knows it
            w.write(Topic.TF, FrameTransform(
                parent_frame_id=Frame.WORLD.value, child_frame_id=Frame.CAMERA.value,
                translation=np.asarray(camera_pose_world)[:3].tolist(),
                rotation=np.asarray(camera_pose_world)[3:].tolist()), 0)
        self._hand_offset = hand_offset
        self._links = links
        self._joint_names = joint_names
        for tf in links.static() if links is not None else ():
            w.write(Topic.TF, tf, 0)

    def sample(self, t_ns: int, ee_pose: np.ndarray, ground_truth: ObjectGroundTruth | None,
               cloud: np.ndarray | None, joints: JointState | None = None) -> None:
        """One 10 Hz sample: tool pose (7,), ground truth, object cloud (n, 3) or None,
        the robot's joints or None."""
        t = int(t_ns) - self._t0
        self._times.append(t)
        self._w.write(Topic.EE_POSE, EndEffectorPose(frame_id=Frame.OBJECT.value,
                                                     pose=Pose.from_array(ee_pose)), t)
        if joints is not None:
            self._w.write(Topic.JOINT_STATES, joints, t)
            for tf in self._links.moving(joints) if self._links is not None else ():
                self._w.write(Topic.TF, tf, t)
        if self._hand_offset is not None:  # object -> panda_hand follows the tool
            hand = hand_poses(np.asarray(ee_pose)[None], self._hand_offset)[0]
            self._w.write(Topic.TF, FrameTransform(
                parent_frame_id=Frame.OBJECT.value, child_frame_id=Frame.END_EFFECTOR.value,
                translation=hand[:3].tolist(), rotation=hand[3:].tolist()), t)
        if ground_truth is not None:
            self._w.write(Topic.GROUND_TRUTH, ground_truth, t)
        if cloud is not None:
            self._w.write(Topic.OBJECT_CLOUD, _cloud(cloud), t)
        if self._images is not None:
            self._images.sample(t)
        if self._live and time.monotonic() - self._flushed >= _STREAM_FLUSH_S:
            self._w.flush()
            self._flushed = time.monotonic()

    def keyframe(self, k: int, sample_index: int, commanded: np.ndarray,
                 cloud: np.ndarray | None) -> None:
        """Keyframe ``k`` (commanded pose (7,)) reached at sample ``sample_index``."""
        t = self._times[int(sample_index)]
        self._w.write(Topic.KEYFRAME, Keyframe(index=k, pose=Pose.from_array(commanded),
                                               frame_id=Frame.OBJECT.value,
                                               label=self._labels[k]), t)
        if cloud is not None:
            self._w.write(Topic.KEYFRAME_CLOUD, _cloud(cloud), t)
        self._w.write(Topic.KEYFRAME_MARKERS, keyframe_marker(k, commanded, self._labels[k]), t)
        if self._images is not None:
            self._images.keyframe(t)

    def chunk(self, ex: Execution, skip: int) -> None:
        """One motion chunk of a skill's execution, as :func:`kflog.execution.run_chunks`
        reports it (``on_chunk``): its samples after the first ``skip``, then its
        keyframes, numbered on from the previous chunks'."""
        base = len(self._times) - skip
        joints = joint_states(ex, self._joint_names)
        for i in range(skip, len(ex.t_ns)):
            self.sample(int(ex.t_ns[i]), ex.ee_pose[i], ex.ground_truth[i],
                        ex.clouds[i] if ex.clouds else None,
                        None if joints is None else joints[i])
        for j, i in enumerate(ex.keyframe_sample):
            self.keyframe(self._keyframes, base + int(i), ex.commanded[j],
                          ex.keyframe_clouds[j] if ex.keyframe_clouds else None)
            self._keyframes += 1


def write_demonstration(path: Path, session: SessionInfo, object_pose_world: np.ndarray,
                        ex: Execution, labels: list[str], t0_ns: int, *,
                        overwrite: bool = False, camera_pose_world: np.ndarray | None = None,
                        hand_offset: float | None = None, links: LinkFrames | None = None,
                        joint_names: list[str] | None = None) -> None:
    """Write one demonstration's execution to an MCAP log at ``path``, after the fact.

    ``t0_ns`` (the session clock when the demonstration started) is subtracted from
    every sample time. The messages are those :func:`record_demonstration` streams
    (the samples first, then the keyframes). An existing ``path`` raises InputError
    unless ``overwrite``. ``links`` and ``joint_names``: as :class:`DemoStream`'s.
    """
    with LogWriter(path, session=session, overwrite=overwrite) as w:
        stream = DemoStream(w, object_pose_world, labels, t0_ns,
                            camera_pose_world=camera_pose_world, hand_offset=hand_offset,
                            links=links, joint_names=joint_names)
        joints = joint_states(ex, joint_names)
        for i, t in enumerate(ex.t_ns):
            stream.sample(int(t), ex.ee_pose[i], ex.ground_truth[i],
                          ex.clouds[i] if ex.clouds else None,
                          None if joints is None else joints[i])
        for k, i in enumerate(ex.keyframe_sample):
            stream.keyframe(k, int(i), ex.commanded[k],
                            ex.keyframe_clouds[k] if ex.keyframe_clouds else None)


def record_demonstration(env: PandaTaskEnv, path: str | Path, *, teacher: str, seed: int,
                         demo_index: int, overwrite: bool = False,
                         images_hz: float | None = IMAGE_HZ) -> DemoResult:
    """Reset ``env``, let ``teacher`` demonstrate once, streaming the log to ``path``.

    The log is written as ``path.partial`` while the robot moves (flushed to disk at
    least every ``_STREAM_FLUSH_S``, so a crash loses the sample being taken) and renamed
    to ``path`` at the end; an exception or a signal leaves the finalised
    ``path.partial``.

    Parameters
    ----------
    env : PandaTaskEnv
    path : str or Path
    teacher : {"expert", "naive"}
    seed : int
        The recording's seed; this demonstration uses ``demo_seed(seed, demo_index)``.
    demo_index : int
    overwrite : bool
        Replace an existing ``path`` (otherwise InputError, before anything moves).
    images_hz : float or None
        Rate (Hz) of the camera's images between keyframes (every keyframe has them);
        None: no images.
    """
    if teacher not in TEACHERS:
        raise InputError(f"unknown teacher {teacher!r}; choose one of {', '.join(TEACHERS)}")
    path = Path(path)
    s = demo_seed(seed, demo_index)
    session = SessionInfo(
        kind="demonstration", task=env.task.name, object_name=env.task.object_name,
        teacher=teacher, seed=int(seed), software_version=__version__, demo_index=demo_index,
        notes=(f"simulated Panda; end effector = tool centre point {TCP_OFFSET} m along the "
               f"panda_hand z axis; camera {env.camera_config.width}x"
               f"{env.camera_config.height}; demo seed {s}"))
    with LogWriter(path, session=session, overwrite=overwrite) as w:  # refuses an old log
        poses, labels, t0 = _start_demo(env, teacher, seed, demo_index)
        _, camera, hand_offset = scene_frames(env)
        images = None if not images_hz else ImageStream(
            w, env.camera.last_images, env.camera.intrinsics(), hz=images_hz)
        stream = DemoStream(w, env.object_pose_world, labels, t0, live=True,
                            camera_pose_world=camera, hand_offset=hand_offset,
                            links=robot_links(env, hand_offset), images=images)
        ex = env.execute(poses, on_sample=stream.sample, on_keyframe=stream.keyframe)
    final = ex.final_ground_truth
    return DemoResult(path=path, keyframes=ex.commanded, measured=ex.keyframe_ee_pose,
                      labels=labels, task_success=bool(final is not None and final.success),
                      n_samples=len(ex.t_ns))


def record_demonstrations(task: str, teacher: str, n_demos: int, seed: int,
                          out_dir: str | Path, *, camera: CameraConfig | None = None,
                          gui: bool = False,
                          on_demo: Callable[[DemoResult], None] | None = None,
                          redo_failed: int = 0, overwrite: bool = False,
                          images_hz: float | None = IMAGE_HZ) -> list[DemoResult]:
    """Record ``n_demos`` demonstrations of ``task`` into ``out_dir``.

    Parameters
    ----------
    task : str
    teacher : {"expert", "naive"}
    n_demos : int
    seed : int
    out_dir : str or Path
        Created if missing; files are named by :func:`demo_filename`.
    camera : CameraConfig, optional
    gui : bool
    on_demo : callable, optional
        Called with each kept DemoResult (e.g. to advance a progress bar).
    redo_failed : int
        A demonstration that fails the task's physical test is repeated, up to this
        many times, as a teacher who sees the lid still open would (default 0: every
        demonstration is kept). A repeat is demonstration index ``n_demos + k`` (its
        own seed); the rejected attempt's log moves to ``out_dir/rejected/`` (nothing
        recorded is deleted) and is not returned. The learner never sees the test.
    overwrite : bool
        Replace the logs of an earlier recording with the same task, teacher and seed.
        Without it, any such log in ``out_dir`` or ``out_dir/rejected/`` (or a
        ``.partial`` one left by a crash) raises InputError before anything is recorded.
    images_hz : float or None
        Rate (Hz) of the camera's images between keyframes (default ``IMAGE_HZ``, 2 Hz;
        every keyframe has them); None: no images (smaller logs).
    """
    spec = get_task(task)
    _check_counts(n_demos, redo_failed, teacher)
    out = Path(out_dir)
    if not overwrite:
        _check_no_earlier_recording(out, task, teacher, seed)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output directory {out}: {exc}") from exc
    results = []
    with PandaTaskEnv(spec, camera=camera, gui=gui) as env:

        def attempt(d: int) -> DemoResult:
            return record_demonstration(env, out / demo_filename(task, teacher, seed, d),
                                        teacher=teacher, seed=seed, demo_index=d,
                                        overwrite=overwrite, images_hz=images_hz)

        def reject(r: DemoResult) -> None:
            _reject(r.path, overwrite=overwrite)

        for r in _kept_demos(n_demos, redo_failed, attempt, reject):
            results.append(r)
            if on_demo is not None:
                on_demo(r)
    return results


def _check_no_earlier_recording(out: Path, task: str, teacher: str, seed: int) -> None:
    """Raise InputError if ``out`` holds logs of this recording (task, teacher, seed)."""
    pattern = demo_filename(task, teacher, seed, 0).replace("_d00.mcap", "_d*.mcap")
    found = sorted(p for folder in (out, out / "rejected")
                   for suffix in ("", PARTIAL_SUFFIX) for p in folder.glob(pattern + suffix))
    if found:
        more = f" and {len(found) - 3} more" if len(found) > 3 else ""
        raise InputError(f"{', '.join(map(str, found[:3]))}{more}: logs of this recording "
                         f"(task {task}, teacher {teacher}, seed {seed}) exist in {out}; "
                         "not overwriting them (pass --overwrite to replace them, or choose "
                         "another --out)")


def _check_counts(n_demos: int, redo_failed: int, teacher: str) -> None:
    """Raise InputError for a bad number of demonstrations, of repeats, or teacher."""
    if n_demos < 1:
        raise InputError(f"--demos must be at least 1 (got {n_demos})")
    if redo_failed < 0:
        raise InputError(f"--redo-failed must be >= 0 (got {redo_failed})")
    if teacher not in TEACHERS:
        raise InputError(f"unknown teacher {teacher!r}; choose one of {', '.join(TEACHERS)}")


def _demonstrate(env: PandaTaskEnv, teacher: str, seed: int, demo_index: int, *,
                 capture_clouds: bool = True) -> tuple[Execution, list[str], int, int]:
    """Reset ``env`` and execute the teacher's demonstration ``demo_index``.

    The one seeding scheme of demonstrations: the reset (start jitter, depth noise) and
    the teacher's generator both use ``demo_seed(seed, demo_index)``.

    Returns
    -------
    ex : Execution
    labels : list of str
        The teacher's keyframe labels.
    demo_seed : int
    t0_ns : int
        The session clock when the demonstration started.
    """
    poses, labels, t0 = _start_demo(env, teacher, seed, demo_index)
    return (env.execute(poses, capture_clouds=capture_clouds), labels,
            demo_seed(seed, demo_index), t0)


def _start_demo(env: PandaTaskEnv, teacher: str, seed: int,
                demo_index: int) -> tuple[np.ndarray, list[str], int]:
    """Reset ``env`` for demonstration ``demo_index``; the teacher's poses (K, 7), labels
    and the session clock (ns) at the start (see :func:`_demonstrate`)."""
    s = demo_seed(seed, demo_index)
    env.reset(seed=s)
    poses, labels = TEACHERS[teacher](env.task, np.random.default_rng(s))
    return poses, labels, env.clock_ns


class _Attempt(Protocol):
    @property
    def task_success(self) -> bool: ...


_A = TypeVar("_A", bound=_Attempt)


def _kept_demos(n_demos: int, redo_failed: int, attempt: Callable[[int], _A],
                reject: Callable[[_A], None]) -> Iterator[_A]:
    """The kept demonstrations, in order, with the repeats of failed ones.

    Demonstration ``d < n_demos`` is ``attempt(d)``; while it fails (``success`` False),
    up to ``redo_failed`` times, it is passed to ``reject`` and replaced by the next
    spare index ``n_demos, n_demos + 1, ...``.
    """
    spare = n_demos  # demonstration index of the next repeat
    for d in range(n_demos):
        r = attempt(d)
        for _ in range(redo_failed):
            if r.task_success:
                break
            reject(r)
            r = attempt(spare)
            spare += 1
        yield r


def _reject(path: Path, *, overwrite: bool = False) -> None:
    """Move a failed demonstration's log to ``rejected/`` next to it (never over an
    earlier rejected log without ``overwrite``)."""
    target = path.parent / "rejected" / path.name
    target.parent.mkdir(exist_ok=True)
    publish(path, target, overwrite=overwrite, what="rejected log")
