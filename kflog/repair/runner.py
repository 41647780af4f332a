"""The world side of a repair: the mean skill and segment rollouts on a robot, logged.

:class:`RobotRunner` is the :class:`learners.policy_search.SegmentRunner` that
:func:`kflog.repair.improve` gives the search. It executes through the shared executor
(:func:`kflog.execution.execute_mean`, :func:`kflog.execution.execute_rollout`, with the
window of :func:`kflog.execution.rollout_window`) and writes every execution with a
:class:`kflog.repair.log.RepairLog`, including the :class:`schemas.RobotExecution` record
that lets ``kflog replay`` reproduce it.

The runner keeps nothing between calls: a mean execution comes back to the search as a
value (:class:`MeanState`, in ``MeanExecution.world``) and the search hands it back with
each rollout (``RolloutContext.mean``), so the same rollouts give the same returns in
any order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kflog.constants import RESET_MODES
from kflog.errors import InputError
from kflog.execution import (
    MeanRun,
    Run,
    SkillExecutor,
    execute_mean,
    execute_rollout,
    reset_seed,
    rollout_window,
    upstream_states,
    window_poses,
)
from kflog.repair.log import RepairLog, cloud_msgs
from kflog.robot import ResettableRobot, SnapshotRobot, robot_workspace
from learners import quaternion as quat
from learners.policy_search import Focus, MeanExecution, RolloutContext, RolloutOutcome
from learners.progress import keyframe_met
from learners.reward import normalised_return


@dataclass(frozen=True)
class MeanState:
    """A mean execution of the repair, as the search carries it (``MeanExecution.world``).

    Attributes
    ----------
    episode : int
        Its logged episode (0: the perturbed skill before any update).
    mean : MeanRun
        The execution itself: run, judgement, means, snapshots, reset seed.
    """

    episode: int
    mean: MeanRun


class RobotRunner:
    """:class:`learners.policy_search.SegmentRunner` on a :class:`kflog.robot.ResettableRobot`.

    Rollouts of sub-goal (s, e), whose e is keyframe j of the trajectory, start at
    keyframe j - 1 and command ``[theta]`` when e is updated, or start at keyframe j - 2
    and command ``[theta, mu_e]`` when s is updated (so the motion into s is part of the
    rollout), or, for a state p executed before s (:meth:`upstream`), start at the
    keyframe before p and command ``[theta, ..., mu_s, mu_e]``
    (:func:`kflog.execution.rollout_window`). Each commanded pose is its own chunk, as in
    the mean execution (docs/algorithms.md §10.5).

    How a rollout gets to its start keyframe is ``reset``: "snapshot" restores the
    simulator state saved there during the mean execution it starts from (needs a
    :class:`kflog.robot.SnapshotRobot`); "replay" resets the scene and executes that
    mean skill's keyframes up to it, one chunk each, as a real robot must. Either way the
    rollout's beliefs resume from the mean execution's belief at that keyframe. Every
    reset's seed is :func:`kflog.execution.reset_seed` of the run's seed, the episode
    and the rollout, and is logged.

    Parameters
    ----------
    executor : SkillExecutor
    env : ResettableRobot
        ``reset(seed=...)`` plus the :class:`kflog.robot.Robot` protocol; in snapshot
        mode also ``snapshot()`` and ``restore(state)``.
    log : RepairLog
    seed : int
        Seed of the run's resets.
    rollouts_per_episode : int
        K, the rollout index the mean execution is logged with.
    reset : {"snapshot", "replay"}
    """

    def __init__(self, executor: SkillExecutor, env: ResettableRobot, log: RepairLog, *,
                 seed: int, rollouts_per_episode: int, reset: str = "snapshot") -> None:
        if reset not in RESET_MODES:
            raise InputError(f"--reset must be one of {', '.join(RESET_MODES)} (got {reset!r})")
        if reset == "snapshot" and not isinstance(env, SnapshotRobot):
            raise InputError(f"--reset snapshot needs a robot that can save and restore its "
                             f"state (kflog.robot.SnapshotRobot); {type(env).__name__} cannot: "
                             "use --reset replay")
        self.executor, self.env, self.log = executor, env, log
        self.seed, self.k, self.reset = seed, rollouts_per_episode, reset
        self.traj = executor.trajectory

    # ------------------------------------------------------------ mean skill
    def upstream(self, pair: tuple[int, int], keyframe: int) -> tuple[int, ...]:
        """The action states executed before ``pair[0]``, nearest first."""
        return upstream_states(self.traj.action_states, keyframe)

    @staticmethod
    def _return_at(run: Run, keyframe: int) -> float:
        """The normalised return of ``run`` up to keyframe ``keyframe`` (250 r at it)."""
        return normalised_return(run.rewards[: int(run.kf_sample[keyframe]) + 1])

    def execute_mean(self, episode: int, means: np.ndarray,
                     focus: Focus | None = None) -> MeanExecution:
        """Execute the whole mean skill, assess it and log it (episode -1: initial)."""
        logged = episode + 1
        stream = self.log.chunk_stream()  # samples are written while the arm moves
        mean = execute_mean(self.executor, self.env, means,
                            reset_seed=reset_seed(self.seed, self.reset, logged, self.k),
                            snapshots=self.reset == "snapshot", on_chunk=stream.chunk)
        assessment = mean.judgement.assessment
        seg = {pair: self._return_at(mean.run, j)
               for pair, j in zip(assessment.pairs, assessment.pair_keyframes, strict=True)}
        if focus is not None:
            seg[focus.pair] = self._return_at(mean.run, focus.keyframe)
        self._log_mean(logged, mean, means, seg, focus, stream.times)
        return MeanExecution(assessment, seg, normalised_return(mean.run.rewards),
                             world=MeanState(logged, mean))

    def _log_mean(self, episode: int, mean: MeanRun, means: np.ndarray, seg: dict,
                  focus: Focus | None, t: np.ndarray) -> None:
        """Log what follows the streamed samples (placed at ``t``) of a mean execution."""
        log, run, judged, poses = self.log, mean.run, mean.judgement, mean.poses
        kf = run.kf_sample.astype(int)
        log.keyframes(t[kf], quat.normalize_poses(np.asarray(poses)),
                      cloud_msgs([run.clouds[i] for i in kf]), self.traj.action_states)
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
        log.execution(episode=episode, index=self.k, is_mean=True, reset_seed=mean.reset_seed,
                      start_episode=None, window=None, commanded=poses,
                      chunk_sizes=[1] * len(poses), means=mean.means, t_ns=t, run=run)

    # ------------------------------------------------------------ rollouts
    def rollout(self, context: RolloutContext, means: np.ndarray,
                theta: np.ndarray) -> RolloutOutcome:
        """Execute one segment rollout from the context's mean execution: its return and
        whether its window passed the sub-goal test at the pair's keyframe."""
        run, passed = self._rollout(context, means, theta)
        return RolloutOutcome(normalised_return(run.rewards), passed)

    def run_rollout(self, context: RolloutContext, means: np.ndarray, theta: np.ndarray) -> Run:
        """Execute and log one segment rollout (:meth:`rollout`); the run itself."""
        return self._rollout(context, means, theta)[0]

    def _rollout(self, context: RolloutContext, means: np.ndarray,
                 theta: np.ndarray) -> tuple[Run, bool]:
        """Execute and log one rollout: the run, and whether its window passed."""
        if context.mean is None or not isinstance(context.mean.world, MeanState):
            raise ValueError("RobotRunner.rollout needs the mean execution it starts from "
                             "(RolloutContext.mean, from RobotRunner.execute_mean)")
        start: MeanState = context.mean.world
        window = rollout_window(self.traj.action_states, context.pair, context.keyframe,
                                context.state)
        poses = window_poses(window, theta, means, robot_workspace(self.env))
        episode = context.episode + 1
        seed = (None if self.reset == "snapshot" and window.start >= 0
                else reset_seed(self.seed, self.reset, episode, context.rollout_index))
        stream = self.log.chunk_stream()
        run = execute_rollout(self.executor, self.env, start.mean, window, poses,
                              reset=self.reset, reset_seed=seed, on_chunk=stream.chunk)
        passed = self._log_rollout(context, theta, poses, run, normalised_return(run.rewards),
                                   start, window, seed, stream.times)
        return run, passed

    def _log_rollout(self, ctx: RolloutContext, theta, commanded, run: Run, ret: float,
                     start: MeanState, window, seed: int | None, t: np.ndarray) -> bool:
        """Log what follows the streamed samples (placed at ``t``) of a rollout; whether
        its window passed the sub-goal test at the pair's keyframe."""
        log, episode = self.log, ctx.episode + 1
        log.rewards(episode, ctx.rollout_index, t, run.rewards, run.beliefs)
        kf = np.concatenate([[0], run.kf_sample])  # the start keyframe, then the reached ones
        poses = np.concatenate([run.ee[:1], commanded])
        # decoded with the model of the mean execution it started from, never with one
        # that a later call changed
        dbn = self.executor.dbn_with_means(start.mean.means)
        _, va, vg = dbn.decode(poses, run.features[kf])
        # the window's end is the pair's keyframe: judged as the assessment judges it
        passed = keyframe_met(self.executor.axis, self.traj.goal_states, window.end,
                              int(vg[-1]), run.features[kf[-1]])
        log.estimate(f"episode {episode} rollout {ctx.rollout_index}",
                     goal_belief=run.beliefs[-1], viterbi=(va, vg), t=int(t[-1]))
        prop = ctx.proposal
        log.rollout(episode=episode, index=ctx.rollout_index, pair=ctx.pair, state=ctx.state,
                    theta=theta, commanded=commanded, rewards=run.rewards, normalised=ret,
                    sampler=ctx.sampler, gp=(prop.gp_mean, prop.gp_std), is_mean=False,
                    t_ns=t, candidates=prop.candidates, scores=prop.scores)
        log.execution(episode=episode, index=ctx.rollout_index, is_mean=False, reset_seed=seed,
                      start_episode=start.episode, window=window, commanded=commanded,
                      chunk_sizes=[1] * len(commanded), means=None, t_ns=t, run=run)
        return passed
