"""``improve``: repair a perturbed skill in simulation with BO-PI2 or PI2-ES-Cov, logging all.

The learning happens in :mod:`learners.policy_search` (:func:`run_search`); this module
is the world side: a :class:`RobotRunner` that executes the mean skill and segment
rollouts in :class:`kflog.sim.PandaTaskEnv` through the shared executor
(:class:`kflog.execution.SkillExecutor`: clouds -> goal features -> beliefs -> rewards,
Viterbi and the sub-goal assessment), and an :class:`RepairLog` that writes every
rollout, reward, estimate, update, failure, episode summary and model snapshot with the
schemas of ``schemas.learning``. The loop's rules (kflog's or the paper's) are chosen
by ``SearchConfig.rules`` and recorded in the log's SessionInfo notes and the result.

Episode numbering in the log: 0 is the initial execution (before any update), the
search's episodes are 1..n. Rollout ``k`` of an episode has ``rollout_index`` k in
[0, K); the mean-skill execution of the episode has ``rollout_index`` K and
``is_mean_rollout``. The ground truth is logged on ``/sim/ground_truth`` and used only
for the result's ``task_success`` / ``progress``; it never feeds the learner.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

import schemas as s
from kflog._files import check_new
from kflog.execution import (
    check_commanded,
    prepare,
)
from kflog.record.frames import scene_frames
from kflog.repair.log import RepairLog
from kflog.repair.runner import RobotRunner
from kflog.robot import (
    SIM_ROBOT,
    ResettableRobot,
    robot_name,
    robot_workspace,
)
from learners.policy_search import (
    DEFAULT_RULES,
    EpisodeRecord,
    UpdateRecord,
)
from learners.reward import cumulative_return


@dataclass
class ImproveResult:
    """Outcome of :func:`improve`.

    Attributes
    ----------
    success : bool
        The sub-goal assessment of the final mean skill reports no failure.
    task_success : bool
        The simulator's physical success test on the final mean skill (evaluation only).
    progress : float
        True task progress in [0, 1] of the final mean skill (evaluation only).
    episodes : int
        Episodes used (termination time).
    final_return : float
        Normalised [0, 250] return of the final mean skill.
    initial_return : float
    euclidean_displacement : float
        m, summed over action states.
    angular_displacement : float
        rad, summed over action states.
    initial_pairs : list of [int, int]
        Sub-goals found by the first assessment.
    method, task : str
    seed : int
    rules : str
        The loop's rule preset ("kflog", "paper" or "custom").
    reset : str
        How rollouts reached their window ("snapshot" or "replay").
    robot : str
        What ran the skill (``SessionInfo.robot``).
    cumulative_return, initial_cumulative_return : float
        The paper's cumulative reward (:func:`learners.reward.cumulative_return`,
        ``250 * mean_t r_t``) of the final and of the initial mean skill.
    task_success_per_episode : list of bool
        The physical test of the mean skill after each episode, from episode 0 (the
        perturbed skill before any update); evaluation only.
    episodes_to_task_success : int or None
        The first episode after which the physical test passes (0: the perturbed skill
        already passes); None when it never does. Evaluation only: the search never
        sees it, and ``episodes`` is where the method itself stopped.
    """

    success: bool
    task_success: bool
    progress: float
    episodes: int
    final_return: float
    initial_return: float
    euclidean_displacement: float
    angular_displacement: float
    initial_pairs: list[list[int]]
    method: str
    task: str
    seed: int
    rules: str = DEFAULT_RULES
    reset: str = "snapshot"
    robot: str = SIM_ROBOT
    cumulative_return: float = 0.0
    initial_cumulative_return: float = 0.0
    task_success_per_episode: list[bool] | None = None
    episodes_to_task_success: int | None = None

    def to_json(self) -> dict:
        """JSON-serialisable dict of the result."""
        return asdict(self)


class _Observer:
    """Logs updates, snapshots and episode summaries; drives the progress bar."""

    def __init__(self, log: RepairLog, skill, k: int, bar) -> None:
        self.log, self.skill, self.k, self.bar = log, skill, k, bar

    def on_update(self, record: UpdateRecord, means: np.ndarray) -> None:
        from kflog.skill import skill_to_json

        self.log.update(record, self.k)
        self.skill.dbn.set_action_mean(record.state, record.new.mean)
        self.skill.after_episode = record.episode + 1
        self.log.snapshot(record.episode + 1, skill_to_json(self.skill))

    def on_episode(self, record: EpisodeRecord) -> None:
        self.log.episode(record)
        self.bar.update(1)
        self.bar.set_postfix(pair=f"{record.pair[0]}->{record.pair[1]}", state=record.state,
                             ret=f"{record.skill_return:.0f}", ok=record.skill_success)


def improve(
    skill,
    task: str,
    perturbations: dict[int, np.ndarray],
    method: str,
    seed: int,
    *,
    out: str | None = None,
    camera=None,
    config=None,
    n_candidates: int | None = None,
    alpha: float | None = None,
    progress: bool = True,
    reset: str = "snapshot",
    robot: ResettableRobot | None = None,
    overwrite: bool = False,
) -> ImproveResult:
    """Repair a skill with BO-PI2 or PI2-ES-Cov (paper Alg. 2), in simulation or on a robot.

    Parameters
    ----------
    skill : kflog.skill.Skill or path of a skill file
        The learned skill (it is copied, never modified).
    task : str
        Simulation task, e.g. "close-box-1".
    perturbations : dict of int to array of shape (3,)
        0-based keyframe index of the skill's trajectory -> position offset (m, object
        frame) added to that keyframe's action-state mean
        (:func:`kflog.execution.parse_perturbations`).
    method : {"bo-pi2", "pi2-es-cov"}
    seed : int
        Seeds the environment (start jitter) and the sampler.
    out : str, optional
        MCAP log to write (None: no log).
    camera : kflog.sim.camera.CameraConfig, optional
        Default :func:`kflog.sim.camera.learning_camera` (80 x 60).
    config : learners.policy_search.SearchConfig, optional
        Its ``rules`` choose kflog's loop (default) or the paper's.
    n_candidates, alpha : optional
        BO-PI2's candidates and UCB weight (defaults of ``learners.policy_search``).
    progress : bool
        Show a tqdm bar (one step per episode) on stderr.
    reset : {"snapshot", "replay"}
        How a rollout gets to the start of its window (:class:`RobotRunner`): restore a
        simulator snapshot, or reset the scene and re-execute the mean skill up to it.
    robot : ResettableRobot, optional
        The robot to run on (``--robot``; the caller closes it). Default: the built-in
        simulation of ``task`` (:class:`kflog.sim.PandaTaskEnv`, closed at the end).
    overwrite : bool
        Replace an existing ``out`` (otherwise InputError, before anything runs).

    Returns
    -------
    ImproveResult
    """
    from kflog import __version__
    from kflog.log import LogWriter
    from kflog.progress_bar import progress_bar
    from kflog.sim.camera import learning_camera
    from kflog.sim.env import PandaTaskEnv
    from kflog.skill import Skill, load_skill, skill_to_json
    from learners.policy_search import (
        ALPHA,
        N_CANDIDATES,
        SearchConfig,
        make_sampler,
        run_search,
    )

    skill = skill if isinstance(skill, Skill) else load_skill(skill)
    cfg = config or SearchConfig()
    sampler = make_sampler(method, n_candidates=n_candidates or N_CANDIDATES,
                           alpha=ALPHA if alpha is None else alpha)
    if out:
        check_new(out, overwrite=overwrite, what="log")
    ready = prepare(skill, perturbations, task=task)
    skill = ready.skill  # the perturbed copy; model snapshots follow its updates
    env = robot if robot is not None else PandaTaskEnv(task, camera=camera or learning_camera())
    try:
        log = RepairLog(None)
        runner = RobotRunner(ready.executor, env, log, seed=seed,
                             rollouts_per_episode=cfg.rollouts_per_episode, reset=reset)
        name = robot_name(env)
        info = s.SessionInfo(
            kind="improve", task=task, seed=seed, software_version=__version__, robot=name,
            object_name=getattr(getattr(env, "task", None), "object_name", None) or task,
            notes=f"method={method} rules={cfg.rules.name} reset={reset} "
                  f"runner=kflog.repair.RobotRunner robot={name} config={cfg!r} "
                  f"sampler={sampler!r}")
        check_commanded(ready.means[runner.traj.action_states], robot_workspace(env),
                        "keyframe")  # the perturbed skill, before anything is written
        writer = LogWriter(out, session=info, overwrite=overwrite) if out else None
        bar = progress_bar(enabled=progress, total=None, desc=f"{method} {task} s{seed}",
                           unit="episode")
        try:
            log.writer = writer
            log.frames(*scene_frames(env))
            log.snapshot(-1, skill_to_json(skill))
            result = run_search(runner, sampler, ready.means, config=cfg,
                                observer=_Observer(log, skill, cfg.rollouts_per_episode, bar),
                                seed=seed)
        finally:
            bar.close()
            if writer is not None:
                writer.close()
    finally:
        if robot is None:
            env.close()
    final = runner.mean_run
    outcomes = [runner.mean_outcomes[e] for e in sorted(runner.mean_outcomes)]
    passed = [e for e in sorted(runner.mean_outcomes) if runner.mean_outcomes[e][0]]
    return ImproveResult(
        success=result.success, task_success=final.success, progress=final.progress,
        episodes=result.episodes, final_return=result.final_return,
        initial_return=result.initial_return,
        euclidean_displacement=result.euclidean_displacement,
        angular_displacement=result.angular_displacement,
        initial_pairs=[list(p) for p in result.initial_assessment.pairs],
        method=method, task=task, seed=seed, rules=cfg.rules.name, reset=reset,
        robot=name, cumulative_return=cumulative_return(final.rewards),
        initial_cumulative_return=outcomes[0][1],
        task_success_per_episode=[ok for ok, _ in outcomes],
        episodes_to_task_success=passed[0] if passed else None)
