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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kflog import __version__
from kflog.constants import Frame, Topic
from kflog.errors import InputError
from kflog.log import LogWriter
from kflog.robot import Execution
from kflog.sim.camera import CameraConfig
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
    s = demo_seed(seed, demo_index)
    env.reset(seed=s)
    poses, labels = TEACHERS[teacher](env.task, np.random.default_rng(s))
    t0 = env.clock_ns
    ex = env.execute(poses)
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
    if n_demos < 1:
        raise InputError(f"--demos must be at least 1 (got {n_demos})")
    if redo_failed < 0:
        raise InputError(f"--redo-failed must be >= 0 (got {redo_failed})")
    if teacher not in TEACHERS:
        raise InputError(f"unknown teacher {teacher!r}; choose one of {', '.join(TEACHERS)}")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output directory {out}: {exc}") from exc
    results = []
    spare = n_demos  # demonstration index of the next repeat
    with PandaTaskEnv(spec, camera=camera, gui=gui) as env:
        for d in range(n_demos):
            r = record_demonstration(env, out / demo_filename(task, teacher, seed, d),
                                     teacher=teacher, seed=seed, demo_index=d)
            for _ in range(redo_failed):
                if r.success:
                    break
                _reject(r.path)
                r = record_demonstration(env, out / demo_filename(task, teacher, seed, spare),
                                         teacher=teacher, seed=seed, demo_index=spare)
                spare += 1
            results.append(r)
            if on_demo is not None:
                on_demo(r)
    return results


def _reject(path: Path) -> None:
    """Move a failed demonstration's log to ``rejected/`` next to it."""
    target = path.parent / "rejected" / path.name
    target.parent.mkdir(exist_ok=True)
    path.replace(target)


def learn_sim_skill(task: str, *, seed: int, n_demos: int = 6, camera=None,
                    teacher: str = "expert"):
    """Record demonstrations in simulation (no log files) and learn a skill from them.

    For tests and benchmarks; ``kflog record`` + ``kflog learn`` are the logged route.
    Demonstration d is executed after ``reset(seed=seed * 1000 + d)``.
    """
    from kflog.learn import fit_skill
    from schemas.skill import DemoRef

    rng = np.random.default_rng(seed)
    xs, clouds = [], []
    with PandaTaskEnv(task, camera=camera or CameraConfig(width=80, height=60)) as env:
        for d in range(n_demos):
            env.reset(seed=seed * 1000 + d)
            poses, _ = TEACHERS[teacher](task, rng)
            ex = env.execute(poses, capture_clouds=False)
            xs.append(poses)
            clouds.append(ex.keyframe_clouds)
    # no log files: each demo is referenced by the sha256 of its keyframe poses
    refs = [DemoRef(file=f"sim:{task}/seed{seed}/demo{d}", n_keyframes=len(x),
                    sha256=hashlib.sha256(np.ascontiguousarray(x).tobytes()).hexdigest())
            for d, x in enumerate(xs)]
    skill, _ = fit_skill(task, xs, clouds, refs, random_state=seed,
                         notes=f"learned in simulation by learn_sim_skill, {teacher}")
    return skill
