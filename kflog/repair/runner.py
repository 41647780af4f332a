"""The world side of a repair: the mean skill and segment rollouts on a robot, logged.

:class:`RobotRunner` is the :class:`learners.policy_search.SegmentRunner` that
:func:`kflog.repair.improve` gives the search; it executes through the shared executor
(:mod:`kflog.execution`) and writes every execution with a :class:`kflog.repair.log.RepairLog`.
"""

from __future__ import annotations

import numpy as np

import schemas as s
from kflog.errors import InputError
from kflog.execution import Judgement, Run, SkillExecutor, run_chunks
from kflog.repair.log import RepairLog
from kflog.robot import RESET_MODES, ResettableRobot, SnapshotRobot, robot_workspace
from learners import quaternion as quat
from learners.policy_search import Focus, MeanExecution, RolloutContext
from learners.reward import cumulative_return, normalised_return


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
    log : RepairLog
    seed : int
        Seed of every reset.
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
