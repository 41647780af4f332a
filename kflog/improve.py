"""``improve``: repair a perturbed skill in simulation with BO-PI2 or PI2-ES-Cov, logging all.

The learning happens in :mod:`learners.policy_search` (:func:`run_search`); this module
is the world side: a :class:`SimRunner` that executes the mean skill and segment
rollouts in :class:`kflog.sim.PandaTaskEnv`, turns object clouds into goal features,
rewards (:mod:`learners.reward`) and the sub-goal assessment (:mod:`learners.subgoals`),
and an :class:`ImproveLog` that writes every rollout, reward, estimate, update,
failure, episode summary and model snapshot with the schemas of ``schemas.learning``.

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
from kflog._improve_log import ImproveLog
from kflog.errors import InputError
from kflog.log import LogWriter
from learners import quaternion as quat
from learners.policy_search import EpisodeRecord, MeanExecution, RolloutContext, UpdateRecord
from learners.progress import assess_with_progress
from learners.reward import fit_pomrp_reward, normalised_return


def parse_perturbations(text: str, paper: dict[int, np.ndarray] | None = None) -> dict[
        int, np.ndarray]:
    """Parse ``--perturb``: "paper", "none", or "K:dx,dy,dz;K:dx,dy,dz".

    K is the 1-based keyframe number, as in the paper's table ("state 3"); offsets
    are metres in the object frame. Returns 0-based keyframe index -> offset (3,).
    """
    text = text.strip()
    if text == "paper":
        if paper is None:
            raise InputError("--perturb paper needs a task with paper perturbations")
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
        out[k - 1] = offset
    return out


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

    def to_json(self) -> dict:
        """JSON-serialisable dict of the result."""
        return asdict(self)


@dataclass
class _Run:
    """One execution as the learner sees it (plus ground truth for evaluation)."""

    t_ns: np.ndarray
    ee: np.ndarray
    clouds: list
    features: np.ndarray
    beliefs: np.ndarray
    rewards: np.ndarray
    kf_sample: np.ndarray
    kf_pose: np.ndarray
    progress: float
    success: bool
    ground_truth: list


class SimRunner:
    """:class:`learners.policy_search.SegmentRunner` on :class:`kflog.sim.env.PandaTaskEnv`.

    Rollouts of sub-goal (s, e) restore the snapshot taken at keyframe s during the
    latest mean-skill execution and command ``[theta]`` when the end state e is
    updated, or restore at the keyframe before s and command ``[theta, mu_e]`` when s
    is updated (so the motion into s is part of the rollout), or, for a state p
    executed before s (:meth:`upstream`), restore at the keyframe before p and
    command ``[theta, ..., mu_s, mu_e]``. Each commanded pose is its own chunk, as in
    the mean execution. The return window of the mean execution used for the GP is the
    same window.
    """

    def __init__(self, skill, env, reward, log: ImproveLog, *, seed: int,
                 rollouts_per_episode: int) -> None:
        self.skill, self.env, self.reward, self.log = skill, env, reward, log
        self.seed, self.k = seed, rollouts_per_episode
        self.traj = skill.trajectory()
        self.axis = skill.progress_axis()
        self.snapshots: list = []
        self.mean_run: _Run | None = None
        self.last_rollout: _Run | None = None
        self.windows: dict[tuple[int, int], tuple[int, int]] = {}
        self.current: RolloutContext | None = None
        self.last_success = False
        self.last_progress = 0.0
        self.initial_return = 0.0

    # ------------------------------------------------------------ observation
    def _observe(self, clouds: list, prior: np.ndarray | None) -> tuple[np.ndarray, ...]:
        enc, gm = self.skill.encoder, self.skill.goal_model
        feats = gm.transform(np.stack([enc.encode(c) for c in clouds]))
        beliefs = self.reward.beliefs(feats, prior)
        return feats, beliefs, self.reward.rewards(beliefs, feats)

    def _execute(self, chunks: list[np.ndarray], prior: np.ndarray | None,
                 snapshot: bool) -> _Run:
        """Execute pose chunks one after the other (snapshot after each if asked)."""
        t, ee, clouds, kf, kf_pose, gts = [], [], [], [], [], []
        snaps = []
        for chunk in chunks:
            ex = self.env.execute(chunk)
            skip = 1 if t else 0  # a chunk's first sample repeats the previous last one
            base = len(t) - skip
            t += list(ex.t_ns[skip:])
            ee += list(ex.ee_pose[skip:])
            clouds += list(ex.clouds[skip:])
            kf += [base + int(i) for i in ex.keyframe_sample]
            kf_pose += list(ex.keyframe_ee_pose)
            gts += list(ex.ground_truth[skip:])
            if snapshot:
                snaps.append(self.env.snapshot())
        if snapshot:
            self.snapshots = snaps
        feats, beliefs, rewards = self._observe(clouds, prior)
        gt = gts[-1] if gts else None
        return _Run(np.asarray(t, dtype=np.int64), np.asarray(ee), clouds, feats, beliefs,
                    rewards, np.asarray(kf), np.asarray(kf_pose),
                    float(gt.progress) if gt else 0.0, bool(gt.success) if gt else False, gts)

    # ------------------------------------------------------------ mean skill
    def upstream(self, pair: tuple[int, int]) -> tuple[int, ...]:
        """The action states executed before ``pair[0]``, nearest first."""
        j_s = self.windows[pair][1] - 1
        return tuple(int(a) for a in self.traj.action_states[:max(j_s, 0)][::-1])

    def _depth(self, pair: tuple[int, int], state: int) -> int:
        """Keyframes the rollout of ``pair`` updating ``state`` commands (e 1, s 2, p_k
        k + 2 for the k-th state before s)."""
        if state == pair[1]:
            return 1
        if state == pair[0]:
            return 2
        before = self.upstream(pair)
        if state in before:
            return before.index(state) + 3
        raise ValueError(f"state {state} is not e, s or a state before s of pair {pair}")

    def _window(self, pair: tuple[int, int], j_e: int, state: int) -> tuple[int, int]:
        """Keyframe window (start, stop] of the rollout of ``pair`` updating ``state``."""
        return j_e - self._depth(pair, state), j_e

    def _segment_return(self, run: _Run, j_start: int, j_e: int) -> float:
        lo = int(run.kf_sample[j_start]) if j_start >= 0 else 0
        return normalised_return(run.rewards[lo: int(run.kf_sample[j_e]) + 1])

    def execute_mean(self, episode: int, means: np.ndarray) -> MeanExecution:
        """Execute the whole mean skill, assess it and log it (episode -1: initial)."""
        dbn = self.skill.dbn
        for a in range(len(means)):
            dbn.set_action_mean(a, means[a])
        self.env.reset(seed=self.seed)
        poses = dbn.means_action_[self.traj.action_states]
        run = self._execute([p[None] for p in poses], None, snapshot=True)
        self.mean_run, self.last_success, self.last_progress = run, run.success, run.progress
        # action observations are the commanded keyframe poses: where contact stops the
        # arm short of a pose, that is the goal failing, not another action state
        ll, obs_a, obs_g = dbn.decode(poses, run.features[run.kf_sample])
        # the executed keyframe i *is* action state traj[i] (its mean was commanded);
        # Viterbi agrees unless two means coincide, and Alg. 1 gets the executed states
        executed = self.traj.action_states
        assessment = assess_with_progress(self.axis, self.traj.goal_states, obs_g, executed,
                                          run.features[run.kf_sample])
        for i in assessment.failed_keyframes:
            if i > 0:
                self.windows.setdefault((int(executed[i - 1]), int(executed[i])), (i - 1, i))
        ctx = self.current
        seg = {}
        for pair, (_, j_e) in self.windows.items():
            state = ctx.state if ctx is not None and ctx.pair == pair else pair[1]
            seg[pair] = self._segment_return(run, *self._window(pair, j_e, state))
        skill_return = normalised_return(run.rewards)
        if episode < 0:
            self.initial_return = skill_return
        self._log_mean(episode + 1, run, poses, means, seg, (ll, obs_a, obs_g), assessment)
        return MeanExecution(assessment, seg, skill_return)

    def _log_mean(self, episode: int, run: _Run, poses, means, seg, decoded, assessment) -> None:
        ll, obs_a, obs_g = decoded
        log, ctx = self.log, self.current
        t = log.clock.place(run.t_ns)
        clouds = self._cloud_msgs(run.clouds)
        log.stream(t, run.ee, clouds, run.ground_truth)
        kf = run.kf_sample.astype(int)
        log.keyframes(t[kf], quat.normalize_poses(np.asarray(poses)), [clouds[i] for i in kf],
                      self.traj.action_states)
        log.rewards(episode, self.k, t, run.rewards, run.beliefs)
        log.estimate(f"episode {episode} mean skill", goal_belief=run.beliefs[-1],
                     viterbi=(obs_a, obs_g), expected_goal=self.traj.goal_states,
                     log_likelihood=float(ll), t=int(t[-1]))
        axis = self.axis
        prog = None if axis is None else axis.progress(run.features[run.kf_sample])
        floors = None if axis is None else axis.keyframe_floors(self.traj.goal_states)
        log.failures(episode, assessment, self.traj.goal_states, obs_g, self.traj.action_states,
                     prog, floors)
        if ctx is not None and episode > 0:
            log.rollout(episode=episode, index=self.k, pair=ctx.pair, state=ctx.state,
                        theta=means[ctx.state], commanded=poses, rewards=run.rewards,
                        normalised=seg.get(ctx.pair, 0.0), sampler=ctx.sampler, gp=(None, None),
                        is_mean=True, t_ns=t)

    @staticmethod
    def _cloud_msgs(clouds: list) -> list:
        return [s.PointCloud(frame_id="object", points=np.asarray(c, dtype=np.float32))
                if len(c) else None for c in clouds]

    # ------------------------------------------------------------ rollouts
    def rollout(self, context: RolloutContext, means: np.ndarray, theta: np.ndarray) -> float:
        """Execute one segment rollout and return its normalised return."""
        self.current = context
        pair, state = context.pair, context.state
        j_e = self.windows[pair][1]
        j_start, _ = self._window(pair, j_e, state)
        run0 = self.mean_run
        if j_start >= 0:
            self.env.restore(self.snapshots[j_start])
            # the rollout's first sample is the restored state: filter it again from the
            # belief just before it, as the mean execution did
            i0 = int(run0.kf_sample[j_start])
            prior = run0.beliefs[i0 - 1] if i0 > 0 else None
        else:
            self.env.reset(seed=self.seed)
            prior = None
        states = self.traj.action_states[j_start + 2: j_e + 1]  # those after theta's
        commanded = [theta, *(means[int(a)] for a in states)]
        # one chunk per keyframe, as the mean skill is executed: each segment starts
        # from the *measured* pose, which differs from the commanded one where contact
        # stops the arm (a press on a lid); a single chunk would start the next segment
        # from the commanded pose and evaluate a motion the skill never makes
        run = self._execute([np.asarray([c]) for c in commanded], prior, snapshot=False)
        ret = normalised_return(run.rewards)
        self.last_rollout = run
        self._log_rollout(context, theta, np.asarray(commanded), run, ret)
        return ret

    def _log_rollout(self, ctx: RolloutContext, theta, commanded, run: _Run, ret: float) -> None:
        log, episode = self.log, ctx.episode + 1
        t = log.clock.place(run.t_ns)
        log.stream(t, run.ee, self._cloud_msgs(run.clouds), run.ground_truth)
        log.rewards(episode, ctx.rollout_index, t, run.rewards, run.beliefs)
        kf = np.concatenate([[0], run.kf_sample])  # the restored keyframe, then the reached ones
        poses = np.concatenate([run.ee[:1], commanded])
        _, va, vg = self.skill.dbn.decode(poses, run.features[kf])
        log.estimate(f"episode {episode} rollout {ctx.rollout_index}",
                     goal_belief=run.beliefs[-1], viterbi=(va, vg), t=int(t[-1]))
        prop = ctx.proposal
        log.rollout(episode=episode, index=ctx.rollout_index, pair=ctx.pair, state=ctx.state,
                    theta=theta, commanded=commanded, rewards=run.rewards, normalised=ret,
                    sampler=ctx.sampler, gp=(prop.gp_mean, prop.gp_std), is_mean=False,
                    t_ns=t, candidates=prop.candidates, scores=prop.scores)


def expected_samples_per_keyframe(poses: np.ndarray) -> float:
    """Expected 10 Hz samples per keyframe of a trajectory (the env's timing law).

    Each segment takes max(distance / LINEAR_SPEED, 0.2 s) plus the dwell, rounded up
    to whole samples; the average over the segments is returned (>= 1).
    """
    from kflog.sim.env import DWELL_S, LINEAR_SPEED, SAMPLE_HZ

    d = np.linalg.norm(np.diff(np.asarray(poses)[:, :3], axis=0), axis=1)
    n = np.ceil(np.maximum(d / LINEAR_SPEED, 0.2) * SAMPLE_HZ) + round(DWELL_S * SAMPLE_HZ)
    return float(max(1.0, n.mean())) if n.size else 1.0


def skill_reward(skill, samples_per_keyframe: float):
    """The POMRP reward (:mod:`learners.reward`) of a skill's DBN goal chain."""
    dbn = skill.dbn
    return fit_pomrp_reward(
        transmat_goal=dbn.transmat_goal_, occupancy=dbn.goal_occupancy_, goal_paths=None,
        means_goal=dbn.means_goal_, covars_goal=dbn.covars_goal_,
        startprob_goal=dbn.startprob_goal_, terminal=dbn.terminal_,
        samples_per_keyframe=samples_per_keyframe, progress=skill.progress_axis())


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
) -> ImproveResult:
    """Repair a skill in simulation with BO-PI2 or PI2-ES-Cov (paper Alg. 2).

    Parameters
    ----------
    skill : kflog.skill.Skill or path of a skill file
        The learned skill (it is copied, never modified).
    task : str
        Simulation task, e.g. "close-box-1".
    perturbations : dict of int to array of shape (3,)
        0-based keyframe index of the skill's trajectory -> position offset (m, object
        frame) added to that keyframe's action-state mean (:func:`parse_perturbations`).
    method : {"bo-pi2", "pi2-es-cov"}
    seed : int
        Seeds the environment (start jitter) and the sampler.
    out : str, optional
        MCAP log to write (None: no log).
    camera : kflog.sim.camera.CameraConfig, optional
        Default 80 x 60.
    config : learners.policy_search.SearchConfig, optional
    n_candidates, alpha : optional
        BO-PI2's candidates and UCB weight (defaults of ``learners.policy_search``).
    progress : bool
        Show a tqdm bar (one step per episode) on stderr.

    Returns
    -------
    ImproveResult
    """
    from tqdm import tqdm

    from kflog import __version__
    from kflog.sim.camera import CameraConfig
    from kflog.sim.env import PandaTaskEnv
    from kflog.skill import Skill, load_skill, skill_from_json, skill_to_json
    from learners.policy_search import (
        ALPHA,
        N_CANDIDATES,
        SearchConfig,
        make_sampler,
        run_search,
    )

    skill = skill if isinstance(skill, Skill) else load_skill(skill)
    skill = skill_from_json(skill_to_json(skill))
    cfg = config or SearchConfig()
    sampler = make_sampler(method, n_candidates=n_candidates or N_CANDIDATES,
                           alpha=ALPHA if alpha is None else alpha)
    traj = skill.trajectory()
    reward = skill_reward(skill, expected_samples_per_keyframe(traj.poses))
    for k, off in sorted(perturbations.items()):
        if not 0 <= k < len(traj.action_states):
            raise InputError(f"perturbation keyframe {k + 1} is outside the skill's "
                             f"{len(traj.action_states)} keyframes")
        state = int(traj.action_states[k])
        mean = skill.dbn.means_action_[state].copy()
        mean[:3] += off
        skill.dbn.set_action_mean(state, mean)
    initial_means = skill.dbn.means_action_.copy()
    env = PandaTaskEnv(task, camera=camera or CameraConfig(width=80, height=60))
    info = s.SessionInfo(kind="improve", task=task, object_name=env.task.object_name, seed=seed,
                         software_version=__version__,
                         notes=f"method={method} config={cfg!r}")
    writer = LogWriter(out, session=info) if out else None
    bar = tqdm(total=None, desc=f"{method} {task} s{seed}", unit="episode", disable=not progress,
               leave=False)
    try:
        log = ImproveLog(writer)
        log.snapshot(-1, skill_to_json(skill))
        runner = SimRunner(skill_from_json(skill_to_json(skill)), env, reward, log, seed=seed,
                           rollouts_per_episode=cfg.rollouts_per_episode)
        result = run_search(runner, sampler, initial_means, config=cfg,
                            observer=_Observer(log, skill, cfg.rollouts_per_episode, bar),
                            seed=seed)
    finally:
        bar.close()
        env.close()
        if writer is not None:
            writer.close()
    return ImproveResult(
        success=result.success, task_success=runner.last_success,
        progress=runner.last_progress, episodes=result.episodes,
        final_return=result.final_return,
        initial_return=runner.initial_return,
        euclidean_displacement=result.euclidean_displacement,
        angular_displacement=result.angular_displacement,
        initial_pairs=[list(p) for p in result.initial_assessment.pairs],
        method=method, task=task, seed=seed)
