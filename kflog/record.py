"""Record keyframe demonstrations, one MCAP log per demonstration.

A log holds (topics from ``kflog.constants.Topic``):

- ``SESSION``: SessionInfo (kind ``"demonstration"``), also the MCAP metadata record;
- ``TF``: the static world -> object FrameTransform at t = 0;
- ``KEYFRAME`` and ``KEYFRAME_CLOUD``: one Keyframe (the pose the teacher marked, in
  the object frame, with the teacher's label and no goal features yet) and one object
  PointCloud per keyframe, at the instant the robot reached it. The measured tool pose
  at that instant is on ``EE_POSE`` (it differs by a few mm where the tool presses on
  the object, e.g. a lid that is already shut);
- ``EE_POSE``, ``OBJECT_CLOUD``, ``GROUND_TRUTH``: the 10 Hz streams (object frame).

Log times are nanoseconds of simulated time since the demonstration started. Demo ``d``
of a recording with seed ``s`` uses :func:`demo_seed` ``(s, d)`` for both the teacher
and the environment, so the same seed gives the same keyframes.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, TypeVar

import numpy as np

from kflog import __version__
from kflog.constants import N_DEMOS, Frame, Topic
from kflog.errors import InputError
from kflog.log import LogWriter
from kflog.robot import Execution
from kflog.sim.camera import CameraConfig, learning_camera
from kflog.sim.env import PandaTaskEnv
from kflog.sim.tasks import TCP_OFFSET, get_task
from kflog.sim.teachers import TEACHERS
from schemas import (
    EndEffectorPose,
    FrameTransform,
    Keyframe,
    PointCloud,
    Pose,
    SessionInfo,
)

if TYPE_CHECKING:
    from kflog.skill import Skill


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
    success : bool
        The task's physical success test at the end of the demonstration.
    n_samples : int
        Number of 10 Hz samples.
    """

    path: Path
    keyframes: np.ndarray
    measured: np.ndarray
    labels: list[str]
    success: bool
    n_samples: int


def demo_seed(seed: int, demo_index: int) -> int:
    """The seed of demonstration ``demo_index`` of a recording seeded with ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(demo_index)]).generate_state(1)[0])


def demo_filename(task: str, teacher: str, seed: int, demo_index: int) -> str:
    """File name of a demonstration log, e.g. ``close-box-1_expert_s0_d00.mcap``."""
    return f"{task}_{teacher}_s{seed}_d{demo_index:02d}.mcap"


def _cloud(points: np.ndarray) -> PointCloud:
    return PointCloud(frame_id=Frame.OBJECT.value, points=points)


def write_demonstration(path: Path, session: SessionInfo, object_pose_world: np.ndarray,
                        ex: Execution, labels: list[str], t0_ns: int) -> None:
    """Write one demonstration's execution to an MCAP log at ``path``.

    ``t0_ns`` (the session clock when the demonstration started) is subtracted from
    every sample time.
    """
    with LogWriter(path, session=session) as w:
        w.write(Topic.TF, FrameTransform(
            parent_frame_id=Frame.WORLD.value, child_frame_id=Frame.OBJECT.value,
            translation=object_pose_world[:3].tolist(),
            rotation=object_pose_world[3:].tolist()), 0)
        times = [int(t) - t0_ns for t in ex.t_ns]
        for i, t in enumerate(times):
            w.write(Topic.EE_POSE, EndEffectorPose(frame_id=Frame.OBJECT.value,
                                                   pose=Pose.from_array(ex.ee_pose[i])), t)
            w.write(Topic.GROUND_TRUTH, ex.ground_truth[i], t)
            if ex.clouds:
                w.write(Topic.OBJECT_CLOUD, _cloud(ex.clouds[i]), t)
        for k, i in enumerate(ex.keyframe_sample):
            t = times[int(i)]
            w.write(Topic.KEYFRAME, Keyframe(index=k, pose=Pose.from_array(ex.commanded[k]),
                                             frame_id=Frame.OBJECT.value, label=labels[k]), t)
            if ex.keyframe_clouds:
                w.write(Topic.KEYFRAME_CLOUD, _cloud(ex.keyframe_clouds[k]), t)


def record_demonstration(env: PandaTaskEnv, path: str | Path, *, teacher: str, seed: int,
                         demo_index: int) -> DemoResult:
    """Reset ``env``, let ``teacher`` demonstrate once and write the log to ``path``.

    Parameters
    ----------
    env : PandaTaskEnv
    path : str or Path
    teacher : {"expert", "naive"}
    seed : int
        The recording's seed; this demonstration uses ``demo_seed(seed, demo_index)``.
    demo_index : int
    """
    if teacher not in TEACHERS:
        raise InputError(f"unknown teacher {teacher!r}; choose one of {', '.join(TEACHERS)}")
    ex, labels, s, t0 = _demonstrate(env, teacher, seed, demo_index)
    session = SessionInfo(
        kind="demonstration", task=env.task.name, object_name=env.task.object_name,
        teacher=teacher, seed=int(seed), software_version=__version__, demo_index=demo_index,
        notes=(f"simulated Panda; end effector = tool centre point {TCP_OFFSET} m along the "
               f"panda_hand z axis; camera {env.camera_config.width}x"
               f"{env.camera_config.height}; demo seed {s}"))
    path = Path(path)
    write_demonstration(path, session, env.object_pose_world, ex, labels, t0)
    final = ex.final_ground_truth
    return DemoResult(path=path, keyframes=ex.commanded, measured=ex.keyframe_ee_pose,
                      labels=labels, success=bool(final is not None and final.success),
                      n_samples=len(ex.t_ns))


def record_demonstrations(task: str, teacher: str, n_demos: int, seed: int,
                          out_dir: str | Path, *, camera: CameraConfig | None = None,
                          gui: bool = False,
                          on_demo: Callable[[DemoResult], None] | None = None,
                          redo_failed: int = 0,
                          ) -> list[DemoResult]:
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
    """
    spec = get_task(task)
    _check_counts(n_demos, redo_failed, teacher)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output directory {out}: {exc}") from exc
    results = []
    with PandaTaskEnv(spec, camera=camera, gui=gui) as env:

        def attempt(d: int) -> DemoResult:
            return record_demonstration(env, out / demo_filename(task, teacher, seed, d),
                                        teacher=teacher, seed=seed, demo_index=d)

        for r in _kept_demos(n_demos, redo_failed, attempt, lambda r: _reject(r.path)):
            results.append(r)
            if on_demo is not None:
                on_demo(r)
    return results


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
    s = demo_seed(seed, demo_index)
    env.reset(seed=s)
    poses, labels = TEACHERS[teacher](env.task, np.random.default_rng(s))
    t0 = env.clock_ns
    return env.execute(poses, capture_clouds=capture_clouds), labels, s, t0


class _Attempt(Protocol):
    @property
    def success(self) -> bool: ...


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
            if r.success:
                break
            reject(r)
            r = attempt(spare)
            spare += 1
        yield r


def _reject(path: Path) -> None:
    """Move a failed demonstration's log to ``rejected/`` next to it."""
    target = path.parent / "rejected" / path.name
    target.parent.mkdir(exist_ok=True)
    path.replace(target)


@dataclass(frozen=True)
class _SimDemo:
    """One demonstration of :func:`learn_sim_skill` (nothing written)."""

    demo_index: int
    poses: np.ndarray
    clouds: list[np.ndarray]
    success: bool


def learn_sim_skill(task: str, *, seed: int, n_demos: int = N_DEMOS,
                    camera: CameraConfig | None = None, teacher: str = "expert",
                    redo_failed: int = 0) -> Skill:
    """Record demonstrations in simulation (no log files) and learn a skill from them.

    For tests and benchmarks; ``kflog record`` + ``kflog learn`` are the logged route.
    The demonstrations are those :func:`record_demonstrations` records with the same
    ``task``, ``teacher``, ``n_demos``, ``seed`` and ``redo_failed``: demonstration ``d``
    resets the environment and seeds the teacher with ``demo_seed(seed, d)``, and a
    failed one is repeated as there (its spare indices, ``n_demos + k``, included).

    Parameters
    ----------
    task : str
    seed : int
        The recording's seed, also the ``random_state`` of the fit.
    n_demos : int
        Default ``kflog.constants.N_DEMOS``.
    camera : CameraConfig, optional
        Default :func:`kflog.sim.camera.learning_camera` (80 x 60). The keyframes do not
        depend on it; the keyframe clouds, and so the goal features, do.
    teacher : {"expert", "naive"}
    redo_failed : int
        As in :func:`record_demonstrations` (default 0: every demonstration is kept).

    Returns
    -------
    Skill
        Its ``demos`` reference each demonstration by the sha256 of its keyframe poses.
    """
    from kflog.learn import fit_skill
    from schemas.skill import DemoRef

    _check_counts(n_demos, redo_failed, teacher)
    cam = camera or learning_camera()
    # with depth noise every capture draws from the environment's generator: capture the
    # whole stream, as a recording does, so that the keyframe clouds are the recorded ones
    stream = cam.noise_std > 0
    with PandaTaskEnv(task, camera=cam) as env:

        def attempt(d: int) -> _SimDemo:
            ex, _, _, _ = _demonstrate(env, teacher, seed, d, capture_clouds=stream)
            final = ex.final_ground_truth
            return _SimDemo(d, ex.commanded, ex.keyframe_clouds,
                            bool(final is not None and final.success))

        demos = list(_kept_demos(n_demos, redo_failed, attempt, lambda _r: None))
    # no log files: each demo is referenced by the sha256 of its keyframe poses
    refs = [DemoRef(file=f"sim:{task}/seed{seed}/demo{r.demo_index}", n_keyframes=len(r.poses),
                    sha256=hashlib.sha256(np.ascontiguousarray(r.poses).tobytes()).hexdigest())
            for r in demos]
    skill, _ = fit_skill(task, [r.poses for r in demos], [r.clouds for r in demos], refs,
                         random_state=seed,
                         notes=f"learned in simulation by learn_sim_skill, {teacher}")
    return skill
