"""The one way kflog runs a skill on a robot and judges what happened.

``kflog execute``, the repair runner (:class:`kflog.repair.RobotRunner`) and ``kflog
replay --in-sim`` are clients of this module (docs/algorithms.md §10):

- :func:`parse_perturbations` / :func:`perturb_skill`: one parser and one meaning of
  ``--perturb``. ``K`` is the **1-based keyframe number** of the skill's trajectory, as
  in the paper's table ("state 3") and in every table kflog prints; the offset (m, object
  frame) is added to the mean of the action state that keyframe executes, so every
  keyframe of that state moves (the policy's parameters are perturbed, not one pose).
- :func:`run_chunks`: execute pose chunks one after the other on any
  :class:`kflog.robot.Robot`, as one :class:`~kflog.robot.Execution`.
- :class:`SkillExecutor`: a skill's commanded poses, one chunk per keyframe, then clouds
  -> goal features -> beliefs -> rewards, Viterbi decoding of the commanded poses and the
  sub-goal assessment (paper Alg. 1) of the executed action states.

Arrays and log fields index keyframes from 0; only text meant for people (command-line
arguments, printed tables, error messages) numbers them from 1.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from kflog.constants import PERTURB_HELP
from kflog.errors import InputError
from kflog.robot import DEFAULT_TIMING, Execution, Robot, Timing, Workspace, robot_workspace
from learners.progress import assess_with_progress
from learners.reward import POMRPReward, fit_pomrp_reward, normalised_return
from learners.subgoals import Assessment

if TYPE_CHECKING:
    from kflog.skill import Skill
    from learners.dbn import KeyframeDBN



#: Largest ``--perturb`` offset (m, Euclidean norm), longest ``--perturb`` text (characters)
#: and largest keyframe number K it accepts.
MAX_PERTURBATION_M = 1.0
MAX_PERTURB_TEXT = 10_000
MAX_PERTURB_KEYFRAME = 1000


def parse_perturbations(text: str, paper: dict[int, np.ndarray] | None = None) -> dict[
        int, np.ndarray]:
    """Parse ``--perturb``: "paper", "none", or "K:dx,dy,dz;K:dx,dy,dz".

    Parameters
    ----------
    text : str
        K is the 1-based keyframe number; offsets are metres in the object frame.
    paper : dict of int to array of shape (3,), optional
        The task's paper perturbations (0-based keyframe index -> offset), for "paper".

    Returns
    -------
    dict of int to array of shape (3,)
        0-based keyframe index -> offset.
    """
    if len(text) > MAX_PERTURB_TEXT:
        raise InputError(f"--perturb is {len(text)} characters long (at most "
                         f"{MAX_PERTURB_TEXT})")
    text = text.strip()
    if text == "paper":
        if paper is None:
            raise InputError("--perturb paper needs one of the simulation tasks, whose "
                             "perturbations the paper gives; use --perturb none or K:dx,dy,dz")
        return {int(k): np.asarray(v, dtype=float) for k, v in paper.items()}
    if text in ("", "none"):
        return {}
    out: dict[int, np.ndarray] = {}
    for item in text.split(";"):
        try:
            key, vals = item.split(":")
            offset = np.array([float(v) for v in vals.split(",")])
            k = int(key)
        except ValueError:
            raise InputError(
                f"--perturb item {item!r} must look like 'K:dx,dy,dz' (K the 1-based keyframe "
                f"number, offsets in m), e.g. '3:0,0,0.09;4:0,0,0.06'") from None
        if offset.shape != (3,) or k < 1 or not np.all(np.isfinite(offset)):
            raise InputError(f"--perturb item {item!r}: need K >= 1 and three finite offsets")
        with np.errstate(over="ignore"):  # no clamp: 1e150 m reads 1e+150 m, 2e308 inf
            length = float(np.hypot.reduce(offset))
        if k > MAX_PERTURB_KEYFRAME:
            raise InputError(f"--perturb item {item!r}: K must be at most "
                             f"{MAX_PERTURB_KEYFRAME} (got {k})")
        if length > MAX_PERTURBATION_M:
            raise InputError(f"--perturb item {item!r}: the offset must be at most "
                             f"{MAX_PERTURBATION_M:g} m long (got {length:g} m)")
        if k - 1 in out:
            raise InputError(f"--perturb gives keyframe {k} twice ({text!r}); give each "
                             "keyframe once with its total offset")
        out[k - 1] = offset
    return out


def perturb_skill(skill: Skill, perturbations: dict[int, np.ndarray] | None) -> np.ndarray:
    """Add each perturbation to the mean of its keyframe's action state, in place.

    Parameters
    ----------
    skill : kflog.skill.Skill
        Its DBN's action means change (pass a copy to keep the original).
    perturbations : dict of int to array of shape (3,), optional
        0-based keyframe index of the skill's trajectory -> position offset (m, object
        frame), from :func:`parse_perturbations`. Applied in keyframe order through
        ``KeyframeDBN.set_action_mean``; offsets of keyframes sharing an action state
        add up.

    Returns
    -------
    array of shape (l_A, 7)
        The perturbed action means (a copy).
    """
    dbn = skill.dbn
    states = skill.trajectory().action_states
    for k, off in sorted((perturbations or {}).items()):
        if not 0 <= k < len(states):
            raise InputError(f"--perturb: keyframe {k + 1} is outside the skill's "
                             f"{len(states)} keyframes (K counts from 1)")
        state = int(states[k])
        mean = dbn.means_action_[state].copy()
        mean[:3] += np.asarray(off, dtype=float)
        dbn.set_action_mean(state, mean)
    return dbn.means_action_.copy()


def check_commanded(poses: np.ndarray, workspace: Workspace, what: str = "commanded pose",
                    ) -> None:
    """Refuse poses a robot must not be given, before it moves.

    Parameters
    ----------
    poses : array of shape (K, 7)
        Object frame: position (m) and quaternion.
    workspace : Workspace
        The robot's (:func:`kflog.robot.robot_workspace`).
    what : str
        What pose k is called in the error (``"<what> <k>"``, k from 1).

    Raises
    ------
    InputError
        A non-finite value, a zero quaternion or a position outside ``workspace``.
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 7)
    finite = np.all(np.isfinite(poses), axis=1)
    finite &= np.linalg.norm(np.where(np.isfinite(poses[:, 3:]), poses[:, 3:], 0), axis=1) > 1e-6
    inside = workspace.contains(np.where(np.isfinite(poses[:, :3]), poses[:, :3], np.inf))
    for k in np.flatnonzero(~finite | ~inside):
        pose = poses[k]
        if not finite[k]:
            raise InputError(f"{what} {k + 1} {pose.tolist()} needs finite values and a "
                             "non-zero quaternion; nothing was moved")
        raise InputError(f"{what} {k + 1} at position {np.round(pose[:3], 4).tolist()} m is "
                         f"outside the robot's workspace ({workspace.describe()}); nothing "
                         "was moved")


def run_chunks(robot: Robot, chunks: Sequence[np.ndarray], *, capture_clouds: bool = True,
               capture_keyframe_clouds: bool = True,
               after_chunk: Callable[[], None] | None = None,
               on_chunk: Callable[[Execution, int], None] | None = None) -> Execution:
    """Execute pose chunks one after the other and join them into one Execution.

    Each chunk starts from the pose the previous one *reached* (contact can stop the arm
    short of a commanded pose). A chunk's first sample repeats the previous chunk's last
    one and is dropped.

    Parameters
    ----------
    robot : Robot
    chunks : sequence of arrays of shape (K_i, 7)
        Commanded poses (object frame).
    capture_clouds, capture_keyframe_clouds : bool
        Passed to :meth:`Robot.execute`.
    after_chunk : callable, optional
        Called after each chunk (e.g. to snapshot a simulator).
    on_chunk : callable, optional
        ``on_chunk(ex, skip)`` after each chunk, with the chunk's own Execution and the
        number of its leading samples the joined one drops (1 after the first chunk):
        what a log writer streams while the skill runs (``kflog execute``).

    Returns
    -------
    Execution
        ``keyframe_sample`` indexes the joined samples; ``commanded`` is (sum K_i, 7);
        ``extra`` joins the per-sample arrays every chunk has.
    """
    ws = robot_workspace(robot)
    chunks = [np.asarray(c, dtype=float).reshape(-1, 7) for c in chunks]
    for chunk in chunks:  # the whole call is checked before the robot moves
        if len(chunk) > ws.max_poses:
            raise InputError(f"one motion may have at most {ws.max_poses} poses (got "
                             f"{len(chunk)}); nothing was moved")
    check_commanded(np.concatenate(chunks) if chunks else np.zeros((0, 7)), ws)
    t: list[int] = []
    ee, clouds, truth, kf, kf_clouds, kf_pose, commanded = [], [], [], [], [], [], []
    extra: dict[str, list[np.ndarray]] | None = None  # the keys every chunk has
    for chunk in chunks:
        ex = robot.execute(np.asarray(chunk), capture_clouds=capture_clouds,
                           capture_keyframe_clouds=capture_keyframe_clouds)
        skip = 1 if t else 0
        base = len(t) - skip
        t += list(ex.t_ns[skip:])
        ee += list(ex.ee_pose[skip:])
        clouds += list(ex.clouds[skip:])
        truth += list(ex.ground_truth[skip:])
        kf += [base + int(i) for i in ex.keyframe_sample]
        kf_clouds += list(ex.keyframe_clouds)
        kf_pose += list(ex.keyframe_ee_pose)
        commanded += list(ex.commanded)
        extra = ({k: [v[skip:]] for k, v in ex.extra.items()} if extra is None else
                 {k: v + [ex.extra[k][skip:]] for k, v in extra.items() if k in ex.extra})
        if on_chunk is not None:
            on_chunk(ex, skip)
        if after_chunk is not None:
            after_chunk()
    return Execution(
        t_ns=np.asarray(t, dtype=np.int64), ee_pose=np.asarray(ee).reshape(-1, 7),
        clouds=clouds, ground_truth=truth, keyframe_sample=np.asarray(kf, dtype=np.int64),
        keyframe_clouds=kf_clouds, keyframe_ee_pose=np.asarray(kf_pose).reshape(-1, 7),
        commanded=np.asarray(commanded).reshape(-1, 7),
        extra={k: np.concatenate(v) for k, v in (extra or {}).items()})


def expected_samples_per_keyframe(poses: np.ndarray, timing: Timing | None = None) -> float:
    """Expected stream samples per keyframe of a trajectory on a robot with ``timing``.

    Parameters
    ----------
    poses : array of shape (m, 7)
    timing : kflog.robot.Timing, optional
        The robot's (:func:`kflog.robot.robot_timing`); default ``DEFAULT_TIMING``.
    """
    return (timing or DEFAULT_TIMING).samples_per_keyframe(poses)


def skill_reward(skill: Skill, samples_per_keyframe: float | None = None, *,
                 timing: Timing | None = None) -> POMRPReward:
    """The POMRP reward (docs/algorithms.md §4) of a skill's DBN goal chain.

    ``samples_per_keyframe`` defaults to :func:`expected_samples_per_keyframe` of the
    skill's trajectory on a robot with ``timing``.
    """
    dbn = skill.dbn
    if samples_per_keyframe is None:
        samples_per_keyframe = expected_samples_per_keyframe(skill.trajectory().poses, timing)
    return fit_pomrp_reward(
        transmat_goal=dbn.transmat_goal_, occupancy=dbn.goal_occupancy_, goal_paths=None,
        means_goal=dbn.means_goal_, covars_goal=dbn.covars_goal_,
        startprob_goal=dbn.startprob_goal_, terminal=dbn.terminal_,
        samples_per_keyframe=samples_per_keyframe, progress=skill.progress_axis(),
        final_states=(None if skill.final_goal_states is None  # §11; None: older files
                      else np.array(skill.final_goal_states)))


@dataclass
class Run:
    """One execution as the learner sees it, plus the ground truth for evaluation.

    Attributes
    ----------
    execution : Execution
        What the robot reported (n samples, K keyframes).
    features : array of shape (n, k)
        Goal features of each sample's cloud.
    beliefs : array of shape (n, l_G)
        Online goal-state belief after each sample.
    rewards : array of shape (n,)
        Reward of each sample.
    """

    execution: Execution
    features: np.ndarray
    beliefs: np.ndarray
    rewards: np.ndarray

    @property
    def t_ns(self) -> np.ndarray:
        """Sample times (n,), int64."""
        return self.execution.t_ns

    @property
    def ee(self) -> np.ndarray:
        """Measured tool poses (n, 7)."""
        return self.execution.ee_pose

    @property
    def clouds(self) -> list[np.ndarray]:
        """Object clouds, one per sample."""
        return self.execution.clouds

    @property
    def kf_sample(self) -> np.ndarray:
        """Sample index at which each keyframe was reached (K,)."""
        return self.execution.keyframe_sample

    @property
    def ground_truth(self) -> list:
        """Simulator ground truth per sample (empty on a real robot)."""
        return self.execution.ground_truth

    @property
    def keyframe_features(self) -> np.ndarray:
        """Goal features at each keyframe instant (K, k)."""
        return self.features[self.kf_sample]

    @property
    def task_success(self) -> bool:
        """The task's physical success test at the last sample (False without truth)."""
        gt = self.execution.final_ground_truth
        return bool(gt.success) if gt else False

    @property
    def progress(self) -> float:
        """True task progress in [0, 1] at the last sample (0 without truth)."""
        gt = self.execution.final_ground_truth
        return float(gt.progress) if gt else 0.0

    @property
    def normalised_return(self) -> float:
        """The run's normalised [0, 250] return (docs/algorithms.md §4)."""
        return normalised_return(self.rewards)


@dataclass(frozen=True)
class Judgement:
    """What the skill's models make of a run's keyframes.

    Attributes
    ----------
    log_likelihood : float
        Viterbi log-likelihood of the commanded poses and keyframe features.
    decoded_action, decoded_goal : int arrays of shape (K,)
        Viterbi action and goal states.
    expected_goal, executed_action : int arrays of shape (K,)
        The trajectory's goal states and the action states it commanded.
    assessment : Assessment
        Paper Alg. 1 with the progress floor, on the executed action states.
    goal_progress, progress_floor : arrays of shape (K,) or None
        Learned progress of each keyframe's features and the floor its expected goal
        state needs; None without a progress axis.
    poses : array of shape (K, 7)
        The commanded keyframe poses that were decoded.
    """

    log_likelihood: float
    decoded_action: np.ndarray
    decoded_goal: np.ndarray
    expected_goal: np.ndarray
    executed_action: np.ndarray
    assessment: Assessment
    goal_progress: np.ndarray | None
    progress_floor: np.ndarray | None
    poses: np.ndarray


class SkillExecutor:
    """Runs a skill's keyframes on a robot and scores them with the skill's own models.

    The executor never changes its skill: each whole-skill run decodes with a copy of
    the DBN whose action means are the ones that ran (:meth:`dbn_with_means`).

    Parameters
    ----------
    skill : kflog.skill.Skill
    reward : POMRPReward, optional
        Default :func:`skill_reward` of ``skill``.
    """

    def __init__(self, skill: Skill, reward: POMRPReward | None = None) -> None:
        self.skill = skill
        self.trajectory = skill.trajectory()
        self.axis = skill.progress_axis()
        self.reward = reward if reward is not None else skill_reward(skill)

    @property
    def action_states(self) -> np.ndarray:
        """The action state of each keyframe of the trajectory (m,)."""
        return np.asarray(self.trajectory.action_states)

    def dbn_with_means(self, means: np.ndarray) -> KeyframeDBN:
        """A copy of the skill's DBN with action means ``means`` (l_A, 7)."""
        dbn = copy.deepcopy(self.skill.dbn)
        for a in range(len(means)):
            dbn.set_action_mean(a, means[a])
        return dbn

    def observe(self, clouds: Sequence[np.ndarray], prior: np.ndarray | None = None) -> tuple[
            np.ndarray, np.ndarray, np.ndarray]:
        """Goal features, beliefs and rewards of a cloud sequence.

        Parameters
        ----------
        clouds : sequence of n arrays of shape (n_i, 3), float32
            Object clouds in the object frame, one per stream sample.
        prior : array of shape (l_G,), optional
            The goal belief just before the first cloud (None: the goal chain's start
            distribution).

        Returns
        -------
        features : array of shape (n, k)
        beliefs : array of shape (n, l_G)
        rewards : array of shape (n,)
        """
        enc, gm = self.skill.encoder, self.skill.goal_model
        feats = gm.transform(np.stack([enc.encode(c) for c in clouds]))
        beliefs = self.reward.beliefs(feats, prior)
        return feats, beliefs, self.reward.rewards(beliefs, feats)

    def run(self, robot: Robot, poses: Sequence[np.ndarray] | np.ndarray, *,
            prior: np.ndarray | None = None,
            after_chunk: Callable[[], None] | None = None,
            on_chunk: Callable[[Execution, int], None] | None = None) -> Run:
        """Execute poses one chunk per pose from the robot's current state and observe.

        Parameters
        ----------
        robot : Robot
        poses : array of shape (K, 7), or a sequence of K arrays of shape (7,)
            Commanded poses (object frame).
        prior : array of shape (l_G,), optional
            Goal belief before the first sample (:meth:`observe`).
        after_chunk, on_chunk : callable, optional
            Called after each pose (:func:`run_chunks`).

        Returns
        -------
        Run
        """
        ex = run_chunks(robot, [np.asarray([p]) for p in poses], after_chunk=after_chunk,
                        on_chunk=on_chunk)
        feats, beliefs, rewards = self.observe(ex.clouds, prior)
        return Run(ex, feats, beliefs, rewards)

    def run_means(self, robot: Robot, means: np.ndarray, *,
                  after_chunk: Callable[[], None] | None = None,
                  on_chunk: Callable[[Execution, int], None] | None = None,
                  ) -> tuple[Run, Judgement]:
        """Execute the whole skill with the given action means and judge it.

        The trajectory's poses under ``means`` are commanded one chunk each from the
        robot's current state (reset it first), and decoded with a DBN holding those
        means (:meth:`dbn_with_means`).

        Parameters
        ----------
        robot : Robot
        means : array of shape (l_A, 7)
            Action-state means (position, unit quaternion).
        after_chunk : callable, optional
            Called after each keyframe (e.g. to save a simulator snapshot).
        on_chunk : callable, optional
            Called after each keyframe with its chunk (:func:`run_chunks`).

        Returns
        -------
        run : Run
        judgement : Judgement
        """
        dbn = self.dbn_with_means(means)
        poses = dbn.means_action_[self.action_states]
        check_commanded(poses, robot_workspace(robot), "keyframe")  # before anything moves
        run = self.run(robot, poses, after_chunk=after_chunk, on_chunk=on_chunk)
        return run, self.judge(run, poses, dbn)

    def judge(self, run: Run, poses: np.ndarray, dbn: KeyframeDBN | None = None) -> Judgement:
        """Decode and assess a run of the whole trajectory commanded as ``poses``.

        Action observations are the commanded keyframe poses: where contact stops the arm
        short of a pose, that is the goal failing, not another action state. The executed
        keyframe i *is* action state traj[i] (its mean was commanded); Viterbi agrees
        unless two means coincide, and Alg. 1 gets the executed states.

        Parameters
        ----------
        run : Run
            A run of the whole trajectory (m keyframes).
        poses : array of shape (m, 7)
            The commanded keyframe poses.
        dbn : KeyframeDBN, optional
            The model to decode with (default: the skill's, as learned).

        Returns
        -------
        Judgement
        """
        y = run.keyframe_features
        ll, obs_a, obs_g = (dbn or self.skill.dbn).decode(poses, y)
        expected = np.asarray(self.trajectory.goal_states)
        executed = self.action_states
        axis = self.axis
        return Judgement(
            log_likelihood=float(ll), decoded_action=np.asarray(obs_a),
            decoded_goal=np.asarray(obs_g), expected_goal=expected, executed_action=executed,
            assessment=assess_with_progress(axis, expected, obs_g, executed, y),
            goal_progress=None if axis is None else axis.progress(y),
            progress_floor=None if axis is None else axis.keyframe_floors(expected),
            poses=np.asarray(poses))


# ---------------------------------------------------------------- rollout windows
@dataclass(frozen=True)
class RolloutWindow:
    """Where a segment rollout starts and what it commands (docs/algorithms.md §10.5).

    Attributes
    ----------
    start : int
        Index of the mean execution's keyframe the rollout starts from: the robot is
        put in the state it had there (restored, or reached by re-executing keyframes
        0..start); -1: from the scene's reset.
    end : int
        Index of the keyframe the window ends at (the pair's e).
    states : tuple of int
        The action states commanded after theta, in order (their current means).
    """

    start: int
    end: int
    states: tuple[int, ...]

    @property
    def n_poses(self) -> int:
        """Poses the rollout commands: theta, then one per state of :attr:`states`."""
        return 1 + len(self.states)


def upstream_states(action_states: Sequence[int], keyframe: int) -> tuple[int, ...]:
    """The action states executed before the pair ending at keyframe ``keyframe``, nearest
    first (those before its s, which is keyframe - 1)."""
    return tuple(int(a) for a in list(action_states)[:max(keyframe - 1, 0)][::-1])


def rollout_window(action_states: Sequence[int], pair: tuple[int, int], keyframe: int,
                   state: int) -> RolloutWindow:
    """The window of a rollout of ``pair`` (ending at keyframe ``keyframe``) that updates
    ``state``.

    Updating e starts at keyframe j - 1 and commands ``[theta]``; updating s starts at
    j - 2 and commands ``[theta, mu_e]``; updating a state p executed before s starts at
    the keyframe before p and commands ``[theta, ..., mu_s, mu_e]``.

    Parameters
    ----------
    action_states : sequence of int, length m
        The trajectory's action state of each keyframe.
    pair : (int, int)
        The sub-goal (s, e).
    keyframe : int
        Index j of the keyframe the pair ends at.
    state : int
        e, s or one of :func:`upstream_states`.
    """
    if state == pair[1]:
        start = keyframe - 1
    elif state == pair[0]:
        start = keyframe - 2
    else:
        before = upstream_states(action_states, keyframe)
        if state not in before:
            raise ValueError(f"state {state} is not e, s or a state before s of pair {pair}")
        start = keyframe - 3 - before.index(state)
    states = tuple(int(a) for a in list(action_states)[start + 2: keyframe + 1])
    return RolloutWindow(start=start, end=keyframe, states=states)


def window_poses(window: RolloutWindow, theta: np.ndarray, means: np.ndarray,
                 workspace: Workspace) -> np.ndarray:
    """The poses a rollout commands: theta, then the means of the window's states.

    A pose outside the robot's workspace is commanded at its nearest point in it
    (docs/repair.md "Workspace").

    Returns
    -------
    array of shape (window.n_poses, 7)
    """
    poses = [np.asarray(theta, dtype=float), *(means[a] for a in window.states)]
    return workspace.clip(np.asarray(poses))


@dataclass(frozen=True)
class MeanRun:
    """A whole-skill execution, as a value: what its rollouts start from.

    Attributes
    ----------
    run : Run
    judgement : Judgement
    means : array of shape (l_A, 7)
        The action means that ran (inside the workspace).
    snapshots : tuple
        The robot's state saved after each keyframe (snapshot resets), else empty.
    reset_seed : int or None
        The seed of the reset before it.
    """

    run: Run
    judgement: Judgement
    means: np.ndarray
    snapshots: tuple = ()
    reset_seed: int | None = None

    @property
    def poses(self) -> np.ndarray:
        """The commanded keyframe poses (m, 7)."""
        return self.judgement.poses


def execute_mean(executor: SkillExecutor, robot: Robot, means: np.ndarray, *,
                 reset_seed: int | None, snapshots: bool,
                 on_chunk: Callable[[Execution, int], None] | None = None) -> MeanRun:
    """Reset the scene, execute the whole skill with ``means`` and judge it.

    Parameters
    ----------
    executor : SkillExecutor
    robot : ResettableRobot
        A :class:`kflog.robot.SnapshotRobot` when ``snapshots``.
    means : array of shape (l_A, 7)
        Clipped into the robot's workspace before they run.
    reset_seed : int or None
        Passed to ``robot.reset``.
    snapshots : bool
        Save the robot's state after each keyframe.
    on_chunk : callable, optional
        :func:`run_chunks`'s.
    """
    robot.reset(seed=reset_seed)
    saved: list = []
    save = (lambda: saved.append(robot.snapshot())) if snapshots else None
    clipped = robot_workspace(robot).clip(np.asarray(means, dtype=float))
    run, judged = executor.run_means(robot, clipped, after_chunk=save, on_chunk=on_chunk)
    return MeanRun(run, judged, clipped, tuple(saved), reset_seed)


def execute_rollout(executor: SkillExecutor, robot: Robot, mean: MeanRun,
                    window: RolloutWindow, poses: np.ndarray, *, reset: str,
                    reset_seed: int | None,
                    on_chunk: Callable[[Execution, int], None] | None = None) -> Run:
    """Put the robot at the window's start, execute ``poses`` one chunk each, observe.

    The robot reaches keyframe ``window.start`` of ``mean`` by restoring the snapshot
    saved there (``reset="snapshot"``) or by resetting the scene and re-executing the
    mean's keyframes up to it (``"replay"``, as a real robot must); a window that
    starts before the first keyframe resets the scene. The rollout's beliefs resume
    from the mean execution's belief just before that keyframe's sample.

    Parameters
    ----------
    executor : SkillExecutor
    robot : ResettableRobot
    mean : MeanRun
        The mean execution the rollout starts from.
    window : RolloutWindow
    poses : array of shape (window.n_poses, 7)
        :func:`window_poses`.
    reset : {"snapshot", "replay"}
    reset_seed : int or None
        Seed of the scene's reset, when there is one.
    on_chunk : callable, optional
        :func:`run_chunks`'s, for the rollout's own poses (not the replayed prefix).

    Returns
    -------
    Run
    """
    prior = None
    if window.start >= 0:
        if reset == "snapshot":
            robot.restore(mean.snapshots[window.start])
        else:
            robot.reset(seed=reset_seed)
            run_chunks(robot, [p[None] for p in mean.poses[: window.start + 1]],
                       capture_clouds=False, capture_keyframe_clouds=False)
        i0 = int(mean.run.kf_sample[window.start])
        prior = mean.run.beliefs[i0 - 1] if i0 > 0 else None
    else:
        robot.reset(seed=reset_seed)
    # one chunk per pose, as the mean skill is executed: each segment starts from the
    # *measured* pose, which differs from the commanded one where contact stops the arm
    return executor.run(robot, np.asarray(poses), prior=prior, on_chunk=on_chunk)


def reset_seed(seed: int, reset: str, episode: int, index: int) -> int:
    """The seed of the scene's reset before execution ``index`` of logged ``episode``.

    Snapshot resets always reset to the run's start state (``seed``). Replay resets
    stand for a person putting the object back, who does not reproduce the last start
    state: each draws its own seed from (seed, episode, index), except the first
    execution's (episode 0), which gets ``seed``, so every reset of a run is known
    from the log and the replay reproduces it.
    """
    if reset == "snapshot" or episode == 0:
        return int(seed)
    return int(np.random.SeedSequence([int(seed), int(episode), int(index)]).generate_state(1)[0])


@dataclass
class Prepared:
    """A skill made ready to execute: perturbed, with its reward and an executor.

    Attributes
    ----------
    skill : kflog.skill.Skill
        A perturbed copy of the skill (the caller's skill is never modified).
    executor : SkillExecutor
        Over a second copy.
    means : array of shape (l_A, 7)
        The perturbed action means.
    samples_per_keyframe : float
        The reward's timing law (:func:`expected_samples_per_keyframe`).
    """

    skill: Skill
    executor: SkillExecutor
    means: np.ndarray
    samples_per_keyframe: float = 1.0


def prepare(skill: Skill, perturbations: dict[int, np.ndarray] | None = None, *,
            task: str | None = None, timing: Timing | None = None) -> Prepared:
    """Copy a skill, fit its reward, then perturb it (:func:`perturb_skill`).

    The reward is fitted before the perturbation: it belongs to the skill as learned
    (its timing law comes from the unperturbed trajectory on the robot's ``timing``).
    ``kflog execute``, the repair, the replay and the Gymnasium env start here, so the
    same skill, perturbation and seed give the same first execution.

    Parameters
    ----------
    skill : Skill
        Copied, never modified.
    perturbations : dict of int to array of shape (3,), optional
        0-based keyframe index -> offset (m), as :func:`parse_perturbations` returns.
    task : str, optional
        The task it will run on; a skill is task-specific, so another task than the
        skill's raises :class:`InputError`.
    timing : kflog.robot.Timing, optional
        The robot's (:func:`kflog.robot.robot_timing`); default ``DEFAULT_TIMING``.

    Returns
    -------
    Prepared
    """
    from kflog.skill import skill_from_json, skill_to_json

    if task is not None and task != skill.task:
        raise InputError(f"the skill was learned for {skill.task!r}, not {task!r}")

    copy_ = skill_from_json(skill_to_json(skill))
    samples = expected_samples_per_keyframe(copy_.trajectory().poses, timing)
    reward = skill_reward(copy_, samples)
    means = perturb_skill(copy_, perturbations)
    return Prepared(copy_, SkillExecutor(skill_from_json(skill_to_json(copy_)), reward), means,
                    samples)


__all__ = [
    "MAX_PERTURBATION_M",
    "PERTURB_HELP",
    "Judgement",
    "MeanRun",
    "Prepared",
    "RolloutWindow",
    "Run",
    "SkillExecutor",
    "check_commanded",
    "execute_mean",
    "execute_rollout",
    "expected_samples_per_keyframe",
    "parse_perturbations",
    "perturb_skill",
    "prepare",
    "reset_seed",
    "rollout_window",
    "run_chunks",
    "skill_reward",
    "upstream_states",
    "window_poses",
]
