"""Execute a learned skill in simulation (``kflog execute``), log it, and assess it.

A thin client of :mod:`kflog.execution`, the same path the repair takes for its first
execution (docs/algorithms.md §10): the skill is copied, its reward fitted, the
perturbations added to its action-state means, and the trajectory run in
:class:`kflog.sim.PandaTaskEnv` one keyframe per chunk. The goal features of every
sample give beliefs and rewards; the keyframes' features are decoded with the DBN and
compared with the expected goal states (paper Alg. 1). So ``kflog execute`` and
``kflog improve --max-episodes 0`` report the same success, progress, sub-goals and
return for the same skill, perturbation and seed. The physical success test comes from
the simulator's ground truth, which is reported but never fed to a learner.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kflog import __version__
from kflog.constants import CAMERA_HEIGHT, CAMERA_NOISE_STD, CAMERA_WIDTH
from kflog.errors import InputError
from kflog.execution import prepare
from kflog.skill import Skill
from learners.subgoals import Assessment
from schemas import SessionInfo


@dataclass(frozen=True)
class ExecuteResult:
    """Outcome of one execution of a skill.

    Attributes
    ----------
    task_success : bool, the task's physical success test at the end (ground truth)
    progress : float, task progress in [0, 1] at the end (ground truth)
    poses : array of shape (m, 7), commanded keyframe poses (object frame)
    expected_goal, observed_goal, observed_action : int arrays of shape (m,)
        The trajectory's goal states, and the Viterbi goal and action states.
    assessment : Assessment, the sub-goal assessment (paper Alg. 1)
    skill_return : float, the normalised [0, 250] return of the execution
    log : Path or None
    goal_progress, progress_floor : arrays of shape (m,) or None
        Learned progress of each keyframe's goal features and the floor its expected
        goal state needs (:mod:`learners.progress`); None without a progress axis.
    task, seed : the task executed and the reset seed
    """

    task_success: bool
    progress: float
    poses: np.ndarray
    expected_goal: np.ndarray
    observed_goal: np.ndarray
    observed_action: np.ndarray
    assessment: Assessment
    skill_return: float
    log: Path | None
    goal_progress: np.ndarray | None = None
    progress_floor: np.ndarray | None = None
    task: str = ""
    seed: int = 0

    def to_json(self) -> dict:
        """The result as a JSON-able dict, named as ``kflog improve --json``'s initial
        fields (``task_success``, ``progress``, ``pairs`` = ``initial_pairs``, ``return``
        = ``initial_return``); ``assessed_success``: Alg. 1 finds no failure (improve's
        ``assessed_success`` also counts the goal-return stop); keyframes are numbered from 1."""
        failed = set(self.assessment.failed_keyframes)
        rows = []
        for k in range(len(self.expected_goal)):
            row = {"keyframe": k + 1, "expected_goal": int(self.expected_goal[k]),
                   "observed_goal": int(self.observed_goal[k]),
                   "observed_action": int(self.observed_action[k]),
                   "reached": k not in failed}
            if self.goal_progress is not None:
                row["learned_progress"] = float(self.goal_progress[k])
                row["progress_floor"] = float(self.progress_floor[k])
            rows.append(row)
        return {"task": self.task, "seed": self.seed, "task_success": bool(self.task_success),
                "progress": float(self.progress),
                "assessed_success": bool(self.assessment.success),
                "pairs": [list(p) for p in self.assessment.pairs],
                "return": float(self.skill_return), "keyframes": rows,
                "log": None if self.log is None else str(self.log)}


def execute_skill(
    skill: Skill,
    *,
    task: str | None = None,
    seed: int = 0,
    width: int = CAMERA_WIDTH,
    height: int = CAMERA_HEIGHT,
    perturbations: dict[int, np.ndarray] | None = None,
    log_path: str | Path | None = None,
    overwrite: bool = False,
    noise_std: float = CAMERA_NOISE_STD,
) -> ExecuteResult:
    """Run the skill's trajectory once in simulation.

    Parameters
    ----------
    skill : Skill
        Copied, never modified.
    task : str, optional
        Defaults to the skill's task; another task raises (a skill is task-specific).
    seed : int
        Seed of the environment reset.
    width, height : int
        Camera resolution (default ``kflog.constants.CAMERA_WIDTH`` x ``CAMERA_HEIGHT``).
    noise_std : float
        Camera depth noise (m at 1 m; default ``kflog.constants.CAMERA_NOISE_STD``,
        Kinect-like; 0 is noise-free), drawn from the environment's generator.
    perturbations : dict of int to array of shape (3,), optional
        0-based keyframe index -> offset (m) added to that keyframe's action-state mean
        (:func:`kflog.execution.parse_perturbations`).
    log_path : path, optional
        Where to write the execution log (same topics as a demonstration log), streamed
        one keyframe at a time while the skill runs (``--live`` shows it as it comes).
    overwrite : bool
        Replace an existing ``log_path`` (otherwise InputError, before executing).
    """
    from kflog._files import check_new
    from kflog.log import LogWriter
    from kflog.record import DemoStream
    from kflog.record.frames import robot_links, scene_frames
    from kflog.robot import robot_joint_names, robot_timing
    from kflog.sim import CameraConfig, PandaTaskEnv

    task = task or skill.task
    if log_path is not None:
        check_new(log_path, overwrite=overwrite, what="log")
    if task != skill.task:  # before the simulation starts
        raise InputError(f"the skill was learned for {skill.task!r}, not {task!r}")
    with PandaTaskEnv(task, camera=CameraConfig(width=width, height=height,
                                                   noise_std=noise_std)) as env:
        ready = prepare(skill, perturbations, task=task, timing=robot_timing(env))
        executor = ready.executor
        env.reset(seed=seed)
        t0 = env.clock_ns
        if log_path is None:
            run, judged = executor.run_means(env, ready.means)
        else:  # streamed keyframe by keyframe while the skill runs, as record streams
            session = SessionInfo(kind="execute", task=task, object_name=env.task.object_name,
                                  teacher="skill", seed=seed, software_version=__version__,
                                  notes=f"execution of a learned {task} skill")
            labels = [f"action state {a}" for a in executor.action_states]
            with LogWriter(Path(log_path), session=session, overwrite=overwrite) as w:
                _, camera, hand_offset = scene_frames(env)
                stream = DemoStream(w, env.object_pose_world, labels, t0, live=True,
                                    camera_pose_world=camera, hand_offset=hand_offset,
                                    links=robot_links(env, hand_offset),
                                    joint_names=robot_joint_names(env))
                run, judged = executor.run_means(env, ready.means, on_chunk=stream.chunk)
    return ExecuteResult(
        task_success=run.task_success, progress=run.progress, poses=judged.poses,
        expected_goal=judged.expected_goal, observed_goal=judged.decoded_goal,
        observed_action=judged.decoded_action, assessment=judged.assessment,
        skill_return=run.normalised_return,
        log=Path(log_path) if log_path is not None else None,
        goal_progress=judged.goal_progress, progress_floor=judged.progress_floor,
        task=task, seed=seed)


def format_result(r: ExecuteResult) -> str:
    """Human-readable report (keyframes numbered from 1, as ``--perturb`` counts them)."""
    lines = [f"task success: {r.task_success} (task progress {r.progress:.2f}, simulator "
             "ground truth)",
             f"assessment: {'no failed sub-goal' if r.assessment.success else 'failed'}; "
             f"return {r.skill_return:.1f} / 250",
             "goal state: the object's state the skill expects at the keyframe, and the one "
             "its camera saw; progress:",
             "how far along the task the object looks (0 start, 1 goal; may pass 1), and the "
             "least the expected state needs",
             "keyframe  expected goal  observed goal  action state  progress  (needed)"]
    failed = set(r.assessment.failed_keyframes)
    for k, (e, g, a) in enumerate(zip(r.expected_goal, r.observed_goal, r.observed_action,
                                      strict=True)):
        prog = ("" if r.goal_progress is None else
                f"{r.goal_progress[k]:8.2f}  ({r.progress_floor[k]:.2f})")
        mark = "   <- sub-goal not reached" if k in failed else ""
        lines.append(f"{k + 1:8d}  {e:13d}  {g:13d}  {a:12d}  {prog}{mark}")
    if r.assessment.pairs:
        lines.append("sub-goals to repair (action state pairs): "
                     + ", ".join(f"{s}->{e}" for s, e in r.assessment.pairs))
    if r.log:
        lines.append(f"log: {r.log}")
    return "\n".join(lines)
