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
from kflog.errors import InputError
from kflog.execution import (
    check_commanded,
    prepare,
)
from kflog.record.frames import robot_links, scene_frames
from kflog.repair.log import RepairLog
from kflog.repair.runner import RobotRunner
from kflog.robot import (
    SIM_ROBOT,
    ResettableRobot,
    Timing,
    robot_joint_names,
    robot_name,
    robot_timing,
    robot_workspace,
)
from learners.policy_search import (
    DEFAULT_METHOD,
    DEFAULT_RULES,
    EpisodeRecord,
    Method,
    UpdateRecord,
    get_method,
)
from learners.reward import cumulative_return


@dataclass
class ImproveResult:
    """Outcome of :func:`improve`.

    Attributes
    ----------
    assessed_success : bool
        The method's own test on the final mean skill: the sub-goal assessment reports no
        failure (or kflog's goal-return stop is met).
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
    settings : dict of str to float
        The method's settings as they ran (the preset with the overrides).
    rollouts_per_episode, max_episodes : int
        K and the episode budget per sub-goal the run had (what the comparison's primary
        metric counts executions and budgets with, docs/algorithms.md §10.8).
    camera_noise : float or None
        The simulated camera's depth noise (m at 1 m); None on a user's robot.
    rollouts_run : list of int
        The rollouts each episode ran: K, or fewer when ``Rules.accept`` ended it
        (§9.2.7); each episode also made one mean execution.
    """

    assessed_success: bool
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
    settings: dict[str, float] | None = None
    rollouts_per_episode: int | None = None
    max_episodes: int | None = None
    camera_noise: float | None = None
    rollouts_run: list[int] | None = None

    def to_json(self) -> dict:
        """JSON-serialisable dict of the result."""
        return asdict(self)


class _Observer:
    """Logs updates, model snapshots and episode summaries; drives the progress bar.

    A snapshot is the perturbed skill with the search's means at that update (the
    search owns the means; nothing here keeps a copy of them).
    """

    def __init__(self, log: RepairLog, skill, k: int, bar) -> None:
        self.log, self.skill, self.k, self.bar = log, skill, k, bar

    def on_update(self, record: UpdateRecord, means: np.ndarray) -> None:
        self.log.update(record, self.k)
        self.log.snapshot(record.episode + 1,
                          skill_json_with_means(self.skill, means, record.episode + 1))

    def on_episode(self, record: EpisodeRecord) -> None:
        self.log.episode(record)
        self.bar.update(1)
        self.bar.set_postfix(pair=f"{record.pair[0]}->{record.pair[1]}", state=record.state,
                             ret=f"{record.skill_return:.0f}", ok=record.skill_success)


def skill_json_with_means(skill, means: np.ndarray, after_episode: int) -> str:
    """The skill file text of ``skill`` with action means ``means`` (l_A, 7).

    ``skill`` is not changed: a copy gets every state whose mean differs from the
    skill's, through ``KeyframeDBN.set_action_mean`` (so quaternions are normalised as
    in any update).
    """
    from kflog.skill import skill_from_json, skill_to_json

    out = skill_from_json(skill_to_json(skill))
    base = skill.dbn.means_action_
    for a in range(len(means)):
        if not np.array_equal(means[a], base[a]):
            out.dbn.set_action_mean(a, means[a])
    out.after_episode = after_episode
    return skill_to_json(out)


def repair_setup(*, method: Method, settings: dict[str, float], config, reset: str, seed: int,
                 perturbations: dict[int, np.ndarray], skill_json: str, samples: float,
                 timing: Timing, sampler_name: str, robot: object) -> s.RepairSetup:
    """The RepairSetup message of a run (what its replay rebuilds the executor from)."""
    import dataclasses
    import json

    from kflog.sim.env import PandaTaskEnv

    camera = (json.dumps(dataclasses.asdict(robot.camera_config), sort_keys=True)
              if isinstance(robot, PandaTaskEnv) else "")
    return s.RepairSetup(camera=camera,
        method=method.name, sampler=sampler_name,
        settings=[s.Setting(name=k, value=float(v)) for k, v in sorted(settings.items())],
        rules=config.rules.name, reset=reset, seed=seed,
        rollouts_per_episode=config.rollouts_per_episode, max_episodes=config.max_episodes,
        perturbations=[s.KeyframeOffset(keyframe_index=int(k),
                                        offset=[float(v) for v in np.asarray(off)])
                       for k, off in sorted((perturbations or {}).items())],
        skill_json=skill_json, samples_per_keyframe=float(samples),
        linear_speed=timing.linear_speed, min_segment_s=timing.min_segment_s,
        dwell_s=timing.dwell_s, sample_hz=timing.sample_hz)


def improve(
    skill,
    task: str,
    perturbations: dict[int, np.ndarray],
    method: str | Method = DEFAULT_METHOD,
    seed: int = 0,
    *,
    settings: dict[str, float] | None = None,
    rules: str | None = None,
    max_episodes: int | None = None,
    out: str | None = None,
    camera=None,
    show_progress: bool = True,
    reset: str = "snapshot",
    robot: ResettableRobot | None = None,
    overwrite: bool = False,
) -> ImproveResult:
    """Repair a skill by policy search (paper Alg. 2), in simulation or on a robot.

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
    method : str or learners.policy_search.Method
        A key of :data:`learners.policy_search.METHODS` ("bo-pi2", "pi2-es-cov", "cma-es",
        "random"): the sampler and its settings, the same as ``kflog improve --method``
        runs.
    seed : int
        Seeds the environment (start jitter) and the sampler.
    settings : dict, optional
        Overrides of the method's settings (:data:`learners.policy_search.SETTINGS`),
        as ``kflog improve --set`` / ``--h`` ... give them.
    rules : str, optional
        The loop's rule preset (:data:`learners.policy_search.RULES`; default kflog's).
    max_episodes : int, optional
        Episode budget per sub-goal (default ``SearchConfig``'s; 0 only executes and
        assesses the perturbed skill).
    out : str, optional
        MCAP log to write (None: no log).
    camera : kflog.sim.camera.CameraConfig, optional
        Default :func:`kflog.sim.camera.learning_camera` (80 x 60, Kinect-like depth
        noise ``kflog.constants.CAMERA_NOISE_STD``).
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
    from learners.policy_search import run_search

    skill = skill if isinstance(skill, Skill) else load_skill(skill)
    try:
        preset = get_method(method)
        resolved = preset.resolve(settings)
        cfg = preset.search_config(settings, rules=rules, max_episodes=max_episodes)
        sampler = preset.make_sampler(settings)
    except ValueError as e:
        raise InputError(str(e)) from None
    if out:
        check_new(out, overwrite=overwrite, what="log")
    if task != skill.task:
        raise InputError(f"the skill was learned for {skill.task!r}, not {task!r}")
    env = robot if robot is not None else PandaTaskEnv(task, camera=camera or learning_camera())
    try:
        timing = robot_timing(env)
        ready = prepare(skill, perturbations, task=task, timing=timing)
        log = RepairLog(None)
        runner = RobotRunner(ready.executor, env, log, seed=seed,
                             rollouts_per_episode=cfg.rollouts_per_episode, reset=reset)
        name = robot_name(env)
        info = s.SessionInfo(
            kind="improve", task=task, seed=seed, software_version=__version__, robot=name,
            object_name=getattr(getattr(env, "task", None), "object_name", None) or task,
            notes=f"method={preset.name} rules={cfg.rules.name} reset={reset} "
                  f"runner=kflog.repair.RobotRunner robot={name} config={cfg!r} "
                  f"sampler={sampler!r}")
        check_commanded(ready.means[runner.traj.action_states], robot_workspace(env),
                        "keyframe")  # the perturbed skill, before anything is written
        writer = LogWriter(out, session=info, overwrite=overwrite) if out else None
        bar = progress_bar(enabled=show_progress, total=None, desc=f"{preset.name} {task} s{seed}",
                           unit="episode")
        try:
            log.writer = writer
            log.setup(repair_setup(
                method=preset, settings=resolved, config=cfg, reset=reset, seed=seed,
                perturbations=perturbations, skill_json=skill_to_json(skill),
                samples=ready.samples_per_keyframe, timing=timing,
                sampler_name=sampler.name, robot=env))
            log.frames(*scene_frames(env), links=robot_links(env, scene_frames(env)[2]),
                       joint_names=robot_joint_names(env))
            log.snapshot(-1, skill_to_json(ready.skill))
            result = run_search(runner, sampler, ready.means, config=cfg,
                                observer=_Observer(log, ready.skill, cfg.rollouts_per_episode,
                                                   bar),
                                seed=seed, emission_covariances=skill.action_covariances())
        finally:
            bar.close()
            if writer is not None:
                writer.close()
    finally:
        if robot is None:
            env.close()
    camera = getattr(env, "camera_config", None) if robot is None else None
    noise = None if camera is None else float(camera.noise_std)
    runs = [m.world.mean.run for m in result.mean_executions]
    final = runs[-1]
    passed = [e for e, r in enumerate(runs) if r.task_success]
    return ImproveResult(
        assessed_success=result.success, task_success=final.task_success,
        progress=final.progress,
        episodes=result.episodes, final_return=result.final_return,
        initial_return=result.initial_return,
        euclidean_displacement=result.euclidean_displacement,
        angular_displacement=result.angular_displacement,
        initial_pairs=[list(p) for p in result.initial_assessment.pairs],
        method=preset.name, task=task, seed=seed, rules=cfg.rules.name, reset=reset,
        robot=name, cumulative_return=cumulative_return(final.rewards),
        initial_cumulative_return=cumulative_return(runs[0].rewards),
        task_success_per_episode=[bool(r.task_success) for r in runs],
        episodes_to_task_success=passed[0] if passed else None,
        settings=resolved, rollouts_per_episode=int(cfg.rollouts_per_episode),
        max_episodes=int(cfg.max_episodes), camera_noise=noise,
        rollouts_run=[int(r.rollouts) for r in result.episode_records])
