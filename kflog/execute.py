"""Execute a learned skill in simulation (``kflog execute``), log it, and assess it.

The skill's generated keyframe trajectory (ALGORITHMS.md §2) is run in
:class:`kflog.sim.PandaTaskEnv`; the goal features at the executed keyframes are
decoded with the DBN and compared with the expected goal states (paper Alg. 1). The
physical success test comes from the simulator's ground truth, which is reported but
never fed to a learner.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kflog import __version__
from kflog.errors import InputError
from kflog.skill import Skill
from learners.progress import assess_with_progress
from learners.subgoals import Assessment
from schemas import SessionInfo


@dataclass(frozen=True)
class ExecuteResult:
    """Outcome of one execution of a skill.

    Attributes
    ----------
    success : bool, the task's physical success test at the end (ground truth)
    progress : float, task progress in [0, 1] at the end (ground truth)
    poses : array of shape (m, 7), commanded keyframe poses (object frame)
    expected_goal, observed_goal, observed_action : int arrays of shape (m,)
    assessment : Assessment, the sub-goal assessment (paper Alg. 1)
    log : Path or None
    goal_progress, progress_floor : arrays of shape (m,) or None
        Learned progress of each keyframe's goal features and the floor its expected
        goal state needs (:mod:`learners.progress`); None without a progress axis.
    """

    success: bool
    progress: float
    poses: np.ndarray
    expected_goal: np.ndarray
    observed_goal: np.ndarray
    observed_action: np.ndarray
    assessment: Assessment
    log: Path | None
    goal_progress: np.ndarray | None = None
    progress_floor: np.ndarray | None = None


def perturbed_poses(skill: Skill, perturbations: dict[int, np.ndarray] | None) -> np.ndarray:
    """The skill's keyframe poses with position offsets added, array of shape (m, 7).

    ``perturbations`` maps a 0-based keyframe index to an offset (3,) in metres.
    """
    poses = skill.trajectory().poses.copy()
    for k, off in (perturbations or {}).items():
        if not 0 <= k < len(poses):
            raise InputError(f"perturbation of keyframe {k}: the skill has {len(poses)} keyframes")
        poses[k, :3] += np.asarray(off, dtype=float)
    return poses


def execute_skill(
    skill: Skill,
    *,
    task: str | None = None,
    seed: int = 0,
    width: int = 80,
    height: int = 60,
    perturbations: dict[int, np.ndarray] | None = None,
    log_path: str | Path | None = None,
) -> ExecuteResult:
    """Run the skill's trajectory once in simulation.

    Parameters
    ----------
    skill : Skill
    task : str, optional
        Defaults to the skill's task; another task raises (a skill is task-specific).
    seed : int
        Seed of the environment reset.
    width, height : int
        Camera resolution.
    perturbations : dict of int to array of shape (3,), optional
    log_path : path, optional
        Where to write the execution log (same topics as a demonstration log).
    """
    from kflog.record import write_demonstration
    from kflog.sim import CameraConfig, PandaTaskEnv

    task = task or skill.task
    if task != skill.task:
        raise InputError(f"the skill was learned for {skill.task!r}, not {task!r}")
    traj = skill.trajectory()
    poses = perturbed_poses(skill, perturbations)
    with PandaTaskEnv(task, camera=CameraConfig(width=width, height=height)) as env:
        env.reset(seed=seed)
        t0 = env.clock_ns
        ex = env.execute(poses, capture_clouds=log_path is not None)
        if log_path is not None:
            session = SessionInfo(kind="execute", task=task, object_name=env.task.object_name,
                                  teacher="skill", seed=seed, software_version=__version__,
                                  notes=f"execution of a learned {task} skill")
            labels = [f"action state {a}" for a in traj.action_states]
            write_demonstration(Path(log_path), session, env.object_pose_world, ex, labels, t0)
    y = np.stack([skill.goal_features(c) for c in ex.keyframe_clouds])
    _, obs_a, obs_g = skill.dbn.decode(ex.keyframe_ee_pose, y)
    axis = skill.progress_axis()
    final = ex.final_ground_truth
    return ExecuteResult(
        success=bool(final and final.success), progress=float(final.progress if final else 0.0),
        poses=poses, expected_goal=np.asarray(traj.goal_states), observed_goal=obs_g,
        observed_action=obs_a,
        assessment=assess_with_progress(axis, traj.goal_states, obs_g, obs_a, y),
        log=Path(log_path) if log_path is not None else None,
        goal_progress=None if axis is None else axis.progress(y),
        progress_floor=None if axis is None else axis.keyframe_floors(traj.goal_states),
    )


def format_result(r: ExecuteResult) -> str:
    """Human-readable report."""
    lines = [f"success: {r.success} (task progress {r.progress:.2f}, simulator ground truth)",
             f"assessment: {'no failed sub-goal' if r.assessment.success else 'failed'}",
             "keyframe  expected goal  observed goal  observed action  learned progress"
             " (floor)"]
    failed = set(r.assessment.failed_keyframes)
    for k, (e, g, a) in enumerate(zip(r.expected_goal, r.observed_goal, r.observed_action,
                                      strict=True)):
        prog = ("" if r.goal_progress is None else
                f"{r.goal_progress[k]:16.2f} ({r.progress_floor[k]:.2f})")
        mark = "   <- sub-goal not reached" if k in failed else ""
        lines.append(f"{k:8d}  {e:13d}  {g:13d}  {a:15d}  {prog}{mark}")
    if r.assessment.pairs:
        lines.append("sub-goals to repair (action state pairs): "
                     + ", ".join(f"{s}->{e}" for s, e in r.assessment.pairs))
    if r.log:
        lines.append(f"log: {r.log}")
    return "\n".join(lines)
