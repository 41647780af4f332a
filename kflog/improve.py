"""``improve``: repair a perturbed skill in simulation with BO-PI2 or PI2-ES-Cov, logging all.

The learning happens in :mod:`learners.policy_search` (:func:`run_search`); this module
is the world side: a :class:`RobotRunner` that executes the mean skill and segment
rollouts in :class:`kflog.sim.PandaTaskEnv` through the shared executor
(:class:`kflog.execution.SkillExecutor`: clouds -> goal features -> beliefs -> rewards,
Viterbi and the sub-goal assessment), and an :class:`ImproveLog` that writes every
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
from kflog._improve_log import ImproveLog, scene_frames
from kflog.errors import InputError
from kflog.execution import (
    Judgement,
    Run,
    SkillExecutor,
    check_commanded,
    prepare,
    run_chunks,
)
from kflog.robot import (
    RESET_MODES,
    SIM_ROBOT,
    ResettableRobot,
    SnapshotRobot,
    robot_name,
    robot_workspace,
)
from learners import quaternion as quat
from learners.policy_search import (
    DEFAULT_RULES,
    EpisodeRecord,
    Focus,
    MeanExecution,
    RolloutContext,
    UpdateRecord,
)
from learners.reward import cumulative_return, normalised_return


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


class RobotRunner:
    """:class:`learners.policy_search.SegmentRunner` on a :class:`kflog.robot.ResettableRobot`.

    Rollouts of sub-goal (s, e), whose e is keyframe j of the trajectory, start at
    keyframe j - 1 and command ``[theta]`` when e is updated, or start at keyframe j - 2
    and command ``[theta, mu_e]`` when s is updated (so the motion into s is part of the
    rollout), or, for a state p executed before s (:meth:`upstream`), start at the
    keyframe before p and command ``[theta, ..., mu_s, mu_e]``. Each commanded pose is
    its own chunk, as in the mean execution (docs/algorithms.md §10.5).

    How a rollout gets to its start keyframe is ``reset``: "snapshot" restores the
    simulator state saved there during the latest mean execution (needs a
    :class:`kflog.robot.SnapshotRobot`); "replay" resets the scene and executes the
    latest mean skill's keyframes up to it, one chunk each, as a real robot must. Either
    way the rollout's beliefs resume from the mean execution's belief at that keyframe.

    What a call needs comes in its arguments (the pair, the state, the keyframe j); the
    runner keeps only what the world holds: the latest mean execution (``mean_run``),
    its commanded poses and, in snapshot mode, the states saved during it.

    Parameters
    ----------
    executor : SkillExecutor
    env : ResettableRobot
        ``reset(seed=...)`` plus the :class:`kflog.robot.Robot` protocol; in snapshot
        mode also ``snapshot()`` and ``restore(state)``.
    log : ImproveLog
    seed : int
        Seed of every reset.
    rollouts_per_episode : int
        K, the rollout index the mean execution is logged with.
    reset : {"snapshot", "replay"}
    """

    def __init__(self, executor: SkillExecutor, env: ResettableRobot, log: ImproveLog, *,
                 seed: int, rollouts_per_episode: int, reset: str = "snapshot") -> None:
        if reset not in RESET_MODES:
            raise InputError(f"--reset must be one of {', '.join(RESET_MODES)} (got {reset!r})")
        if reset == "snapshot" and not isinstance(env, SnapshotRobot):
            raise InputError(f"--reset snapshot needs a robot that can save and restore its "
                             f"state (kflog.robot.SnapshotRobot); {type(env).__name__} cannot: "
                             "use --reset replay")
        self.executor, self.env, self.log = executor, env, log
        self.seed, self.k, self.reset = seed, rollouts_per_episode, reset
        self.mean_poses: np.ndarray | None = None
        self.resets = 0  # resets so far (the first one is seeded)
        self.traj = executor.trajectory
        self.snapshots: list = []
        self.mean_run: Run | None = None
        #: episode (0 = initial) -> (physical test, cumulative return) of its mean skill
        self.mean_outcomes: dict[int, tuple[bool, float]] = {}
        self.last_rollout: Run | None = None  # for inspection; nothing reads it

    def _reset_scene(self) -> None:
        """Put the scene in its start state. A snapshot run resets to the same start state
        each time (bit for bit the runs before --reset existed); under replay only the
        first reset gets the seed, so later ones draw new start states from the robot's
        generator, as a person resetting the scene would not reproduce the last one."""
        if self.reset == "snapshot" or self.resets == 0:
            self.env.reset(seed=self.seed)
        else:
            self.env.reset(seed=None)
        self.resets += 1

    # ------------------------------------------------------------ mean skill
    def upstream(self, pair: tuple[int, int], keyframe: int) -> tuple[int, ...]:
        """The action states executed before ``pair[0]``, nearest first."""
        return tuple(int(a) for a in self.traj.action_states[:max(keyframe - 1, 0)][::-1])

    def _start(self, pair: tuple[int, int], keyframe: int, state: int) -> int:
        """Index of the keyframe the rollout of ``pair`` updating ``state`` restarts at
        (-1: from the reset); it then commands keyframes start + 1 .. ``keyframe``."""
        if state == pair[1]:
            return keyframe - 1
        if state == pair[0]:
            return keyframe - 2
        before = self.upstream(pair, keyframe)
        if state in before:
            return keyframe - 3 - before.index(state)
        raise ValueError(f"state {state} is not e, s or a state before s of pair {pair}")

    @staticmethod
    def _return_at(run: Run, keyframe: int) -> float:
        """The normalised return of ``run`` up to keyframe ``keyframe`` (250 r at it)."""
        return normalised_return(run.rewards[: int(run.kf_sample[keyframe]) + 1])

    def execute_mean(self, episode: int, means: np.ndarray,
                     focus: Focus | None = None) -> MeanExecution:
        """Execute the whole mean skill, assess it and log it (episode -1: initial)."""
        self._reset_scene()
        snaps: list = []
        save = (lambda: snaps.append(self.env.snapshot())) if self.reset == "snapshot" else None
        # an updated mean outside the robot's workspace runs at its nearest point in it
        clipped = robot_workspace(self.env).clip(means)
        run, judged = self.executor.run_means(self.env, clipped, after_chunk=save)
        self.snapshots, self.mean_run, self.mean_poses = snaps, run, judged.poses
        self.mean_outcomes[episode + 1] = (bool(run.success), cumulative_return(run.rewards))
        assessment = judged.assessment
        seg = {pair: self._return_at(run, j)
               for pair, j in zip(assessment.pairs, assessment.pair_keyframes, strict=True)}
        if focus is not None:
            seg[focus.pair] = self._return_at(run, focus.keyframe)
        self._log_mean(episode + 1, run, means, seg, judged, focus)
        return MeanExecution(assessment, seg, normalised_return(run.rewards))

    def _log_mean(self, episode: int, run: Run, means: np.ndarray, seg: dict,
                  judged: Judgement, focus: Focus | None) -> None:
        log, poses = self.log, judged.poses
        t = log.clock.place(run.t_ns)
        clouds = self._cloud_msgs(run.clouds)
        log.stream(t, run.ee, clouds, run.ground_truth)
        kf = run.kf_sample.astype(int)
        log.keyframes(t[kf], quat.normalize_poses(np.asarray(poses)), [clouds[i] for i in kf],
                      self.traj.action_states)
        log.rewards(episode, self.k, t, run.rewards, run.beliefs)
        log.estimate(f"episode {episode} mean skill", goal_belief=run.beliefs[-1],
                     viterbi=(judged.decoded_action, judged.decoded_goal),
                     expected_goal=self.traj.goal_states,
                     log_likelihood=judged.log_likelihood, t=int(t[-1]))
        log.failures(episode, judged.assessment, self.traj.goal_states, judged.decoded_goal,
                     self.traj.action_states, judged.goal_progress, judged.progress_floor)
        if focus is not None and episode > 0:
            log.rollout(episode=episode, index=self.k, pair=focus.pair, state=focus.state,
                        theta=means[focus.state], commanded=poses, rewards=run.rewards,
                        normalised=seg.get(focus.pair, 0.0), sampler=focus.sampler,
                        gp=(None, None), is_mean=True, t_ns=t)

    @staticmethod
    def _cloud_msgs(clouds: list) -> list:
        return [s.PointCloud(frame_id="object", points=np.asarray(c, dtype=np.float32))
                if len(c) else None for c in clouds]

    # ------------------------------------------------------------ rollouts
    def rollout(self, context: RolloutContext, means: np.ndarray, theta: np.ndarray) -> float:
        """Execute one segment rollout and return its normalised return."""
        j_e = context.keyframe
        j_start = self._start(context.pair, j_e, context.state)
        run0 = self.mean_run
        if j_start >= 0:
            if self.reset == "snapshot":
                self.env.restore(self.snapshots[j_start])
            else:  # as on a real robot: reset the scene, re-execute up to the window
                self._reset_scene()
                run_chunks(self.env, [p[None] for p in self.mean_poses[: j_start + 1]],
                           capture_clouds=False, capture_keyframe_clouds=False)
            # the rollout's first sample is the state at keyframe j_start: filter it again
            # from the belief just before it, as the mean execution did
            i0 = int(run0.kf_sample[j_start])
            prior = run0.beliefs[i0 - 1] if i0 > 0 else None
        else:
            self._reset_scene()
            prior = None
        states = self.traj.action_states[j_start + 2: j_e + 1]  # those after theta's
        commanded = [theta, *(means[int(a)] for a in states)]
        # a sample outside the robot's workspace is executed at its nearest point in it
        # (docs/repair.md "Workspace"); the log keeps the sampled theta
        commanded = list(robot_workspace(self.env).clip(np.asarray(commanded)))
        # one chunk per keyframe, as the mean skill is executed: each segment starts
        # from the *measured* pose, which differs from the commanded one where contact
        # stops the arm (a press on a lid); a single chunk would start the next segment
        # from the commanded pose and evaluate a motion the skill never makes
        run = self.executor.run(self.env, commanded, prior=prior)
        ret = normalised_return(run.rewards)
        self.last_rollout = run
        self._log_rollout(context, theta, np.asarray(commanded), run, ret)
        return ret

    def _log_rollout(self, ctx: RolloutContext, theta, commanded, run: Run, ret: float) -> None:
        log, episode = self.log, ctx.episode + 1
        t = log.clock.place(run.t_ns)
        log.stream(t, run.ee, self._cloud_msgs(run.clouds), run.ground_truth)
        log.rewards(episode, ctx.rollout_index, t, run.rewards, run.beliefs)
        kf = np.concatenate([[0], run.kf_sample])  # the restored keyframe, then the reached ones
        poses = np.concatenate([run.ee[:1], commanded])
        _, va, vg = self.executor.skill.dbn.decode(poses, run.features[kf])
        log.estimate(f"episode {episode} rollout {ctx.rollout_index}",
                     goal_belief=run.beliefs[-1], viterbi=(va, vg), t=int(t[-1]))
        prop = ctx.proposal
        log.rollout(episode=episode, index=ctx.rollout_index, pair=ctx.pair, state=ctx.state,
                    theta=theta, commanded=commanded, rewards=run.rewards, normalised=ret,
                    sampler=ctx.sampler, gp=(prop.gp_mean, prop.gp_std), is_mean=False,
                    t_ns=t, candidates=prop.candidates, scores=prop.scores)


class _Observer:
    """Logs updates, snapshots and episode summaries; drives the progress bar."""

    def __init__(self, log: ImproveLog, skill, k: int, bar) -> None:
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
        log = ImproveLog(None)
        runner = RobotRunner(ready.executor, env, log, seed=seed,
                             rollouts_per_episode=cfg.rollouts_per_episode, reset=reset)
        name = robot_name(env)
        info = s.SessionInfo(
            kind="improve", task=task, seed=seed, software_version=__version__, robot=name,
            object_name=getattr(getattr(env, "task", None), "object_name", None) or task,
            notes=f"method={method} rules={cfg.rules.name} reset={reset} "
                  f"runner=kflog.improve.RobotRunner robot={name} config={cfg!r} "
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
