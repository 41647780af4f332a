"""Logging of a repair run: every rollout, reward, estimate, update, failure, episode.

``RepairLog`` writes the messages of ``schemas.learning`` (and the 10 Hz streams and
keyframes of each execution) to one MCAP log; ``SessionClock`` keeps one session time
across the simulator resets of a run. Used by :mod:`kflog.repair.session`.

``/tf`` holds ``world -> object`` (and ``world -> camera`` when the robot knows it) at
t = 0, and ``object -> panda_hand`` at every end-effector sample when the tool offset is
known (:func:`scene_frames`), so Foxglove can place every message. A robot that reports
its joints gets ``/robot/joint_states`` at every sample, and one that names its URDF
its links on ``/tf`` too (:class:`kflog.record.frames.LinkFrames`).
"""

from __future__ import annotations

import numpy as np

import schemas as s
from kflog.constants import STREAM_PERIOD_NS, Frame, Topic
from kflog.log import LogWriter
from kflog.record.frames import LinkFrames, hand_poses
from kflog.robot import Execution, joint_states
from learners import quaternion as quat
from learners.policy_search import EpisodeRecord, UpdateRecord
from learners.subgoals import Assessment


class SessionClock:
    """Session time (ns) across resets: every execution continues after the last one.

    It *places* log times while a run is written; ``replay._clock.TimelineLookup`` is
    the reading side, mapping a written log's times to the viewer's timelines.
    """

    def __init__(self) -> None:
        self.now_ns = 0
        self._base, self._t0 = 0, None

    def place(self, t_ns: np.ndarray) -> np.ndarray:
        """Shift an execution's times (ns from its own start) to follow the last one."""
        t = np.asarray(t_ns, dtype=np.int64)
        out = t - (t[0] if t.size else 0) + self.now_ns + STREAM_PERIOD_NS
        if out.size:
            self.now_ns = int(out[-1])
        return out

    def begin(self) -> None:
        """Start an execution placed chunk by chunk (:meth:`place_next`)."""
        self._base, self._t0 = self.now_ns, None

    def place_next(self, t_ns: np.ndarray) -> np.ndarray:
        """Place the next samples of the execution :meth:`begin` started: the chunks
        together get the times :meth:`place` gives the whole execution."""
        t = np.asarray(t_ns, dtype=np.int64)
        if not t.size:
            return t
        if self._t0 is None:
            self._t0 = int(t[0])
        out = t - self._t0 + self._base + STREAM_PERIOD_NS
        self.now_ns = int(out[-1])
        return out

    def tick(self) -> int:
        """A fresh timestamp for a message that has no stream time of its own."""
        self.now_ns += 1
        return self.now_ns


def _pair(p: tuple[int, int]) -> s.SubgoalPair:
    return s.SubgoalPair(start_state=int(p[0]), end_state=int(p[1]))


def _transform(parent: str, child: str, pose: np.ndarray) -> s.FrameTransform:
    pose = np.asarray(pose, dtype=float)
    return s.FrameTransform(parent_frame_id=parent, child_frame_id=child,
                            translation=pose[:3].tolist(), rotation=pose[3:7].tolist())


class RepairLog:
    """Writes an improve run's messages; every method is a no-op when ``writer`` is None."""

    def __init__(self, writer: LogWriter | None) -> None:
        self.writer = writer
        self.clock = SessionClock()
        self.hand_offset: float | None = None
        self.links: LinkFrames | None = None
        self.joint_names: list[str] | None = None

    def frames(self, object_pose_world: np.ndarray | None,
               camera_pose_world: np.ndarray | None = None,
               hand_offset: float | None = None, *, links: LinkFrames | None = None,
               joint_names: list[str] | None = None) -> None:
        """The static ``/tf`` at t = 0 and how the end-effector frame follows the stream.

        Parameters
        ----------
        object_pose_world : array of shape (7,) or None
            Pose of the object frame in the world; None (a robot that does not say)
            writes the identity, so the object frame still has a parent.
        camera_pose_world : array of shape (7,), optional
            Pose of the camera frame in the world (OpenGL convention: looks along -z).
        hand_offset : float, optional
            Tool-centre-point offset (m) along the hand's z; when given, :meth:`stream`
            writes ``object -> panda_hand`` at every end-effector sample.
        links : LinkFrames, optional
            The robot's URDF links: fixed ones written now, movable ones with each
            sample's joints (:meth:`stream`).
        joint_names : list of str, optional
            The robot's joint names, to read an Execution's joints (:meth:`joint_states`).
        """
        identity = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        pose = identity if object_pose_world is None else object_pose_world
        self._w(Topic.TF, _transform(Frame.WORLD.value, Frame.OBJECT.value, pose), 0)
        if camera_pose_world is not None:
            camera = _transform(Frame.WORLD.value, Frame.CAMERA.value, camera_pose_world)
            self._w(Topic.TF, camera, 0)
        self.hand_offset = hand_offset
        self.links, self.joint_names = links, joint_names
        for tf in links.static() if links is not None else ():
            self._w(Topic.TF, tf, 0)

    def joint_states(self, ex: Execution) -> list[s.JointState] | None:
        """The joints of each sample of ``ex`` (None without :meth:`frames`' names)."""
        return joint_states(ex, self.joint_names)

    def _w(self, topic: str, msg: s.KflogMessage, t: int | None = None) -> None:
        if self.writer is not None:
            self.writer.write(topic, msg, self.clock.tick() if t is None else int(t))

    def stream(self, t_ns: np.ndarray, ee_poses: np.ndarray, clouds: list | None = None,
               ground_truth: list | None = None,
               joints: list[s.JointState] | None = None) -> None:
        """10 Hz end-effector poses, object clouds, ground truth and joints (already
        placed times).

        With a ``hand_offset`` (:meth:`frames`) each sample also carries the hand frame
        on ``/tf`` (``object -> panda_hand``); with ``links``, the movable links.
        """
        hands = None if self.hand_offset is None else hand_poses(ee_poses, self.hand_offset)
        for i, t in enumerate(t_ns):
            self._w(Topic.EE_POSE, s.EndEffectorPose(pose=s.Pose.from_array(ee_poses[i])), t)
            if hands is not None:
                hand = _transform(Frame.OBJECT.value, Frame.END_EFFECTOR.value, hands[i])
                self._w(Topic.TF, hand, t)
            if clouds is not None and clouds[i] is not None:
                self._w(Topic.OBJECT_CLOUD, clouds[i], t)
            if ground_truth:
                self._w(Topic.GROUND_TRUTH, ground_truth[i], t)
            if joints:
                self._w(Topic.JOINT_STATES, joints[i], t)
                for tf in self.links.moving(joints[i]) if self.links is not None else ():
                    self._w(Topic.TF, tf, t)

    def chunk_stream(self) -> ChunkStream:
        """A :func:`kflog.execution.run_chunks` ``on_chunk`` that writes each chunk's
        samples as the robot reports them, so a killed repair loses at most the chunk
        in flight and the writer's flush period (docs/reliability.md)."""
        return ChunkStream(self)

    def keyframes(self, t_ns: np.ndarray, poses: np.ndarray, clouds: list,
                  action_states: np.ndarray) -> None:
        """The executed keyframes of a mean skill, as in a demonstration log.

        Keyframe k (the commanded pose) and the object cloud at its instant, so
        ``kflog learn`` can refit the DBN from a rollout log.
        """
        for k, t in enumerate(t_ns):
            self._w(Topic.KEYFRAME, s.Keyframe(index=k, pose=s.Pose.from_array(poses[k]),
                                               label=f"action state {action_states[k]}"), t)
            if clouds[k] is not None:
                self._w(Topic.KEYFRAME_CLOUD, clouds[k], t)

    def rewards(self, episode: int, rollout: int, t_ns: np.ndarray, rewards: np.ndarray,
                beliefs: np.ndarray) -> None:
        """One StepReward per stream sample."""
        for i, t in enumerate(t_ns):
            self._w(Topic.STEP_REWARD, s.StepReward(
                episode=episode, rollout=rollout, step=i, reward=float(rewards[i]),
                goal_belief=beliefs[i].tolist()), t)

    def rollout(self, *, episode: int, index: int, pair: tuple[int, int], state: int,
                theta: np.ndarray, commanded: np.ndarray, rewards: np.ndarray,
                normalised: float, sampler: str, gp: tuple[float | None, float | None],
                is_mean: bool, t_ns: np.ndarray, candidates: np.ndarray | None = None,
                scores: np.ndarray | None = None) -> None:
        """The Rollout message (parameters, commanded poses, returns, GP prediction).

        ``candidates`` (n, 3) and ``scores`` (n,) are the positions and UCB scores BO-PI2
        chose ``theta`` from (``Proposal.candidates``, ``Proposal.scores``), if any.
        """
        start = int(t_ns[0]) if len(t_ns) else self.clock.now_ns
        end = int(t_ns[-1]) if len(t_ns) else self.clock.now_ns
        positions = None if candidates is None else s.Matrix.from_array(candidates)
        self._w(Topic.ROLLOUT, s.Rollout(
            episode=episode, rollout_index=index, subgoal=_pair(pair), updated_state=state,
            parameters=[float(v) for v in theta],
            commanded_poses=[s.Pose.from_array(p) for p in quat.normalize_poses(commanded)],
            return_value=float(np.sum(rewards)), normalised_return=float(normalised),
            gp_mean=gp[0], gp_std=gp[1], sampler=sampler, is_mean_rollout=is_mean,
            start_time_ns=start, end_time_ns=end, candidate_positions=positions,
            candidate_scores=[] if scores is None else [float(v) for v in scores]))

    def estimate(self, source: str, *, goal_belief: np.ndarray | None = None,
                 viterbi: tuple[np.ndarray, np.ndarray] | None = None,
                 expected_goal: np.ndarray | None = None, log_likelihood: float | None = None,
                 keyframe_index: int | None = None, t: int | None = None) -> None:
        """A DBNStateEstimate (belief and/or Viterbi states)."""
        va, vg = viterbi if viterbi is not None else ([], [])
        self._w(Topic.DBN_ESTIMATE, s.DBNStateEstimate(
            source=source, keyframe_index=keyframe_index,
            goal_belief=[] if goal_belief is None else np.asarray(goal_belief).tolist(),
            viterbi_action=[int(v) for v in va], viterbi_goal=[int(v) for v in vg],
            expected_goal=[] if expected_goal is None else [int(v) for v in expected_goal],
            log_likelihood=log_likelihood), t)

    def update(self, rec: UpdateRecord, rollouts: int) -> None:
        """PolicyUpdate of the search's episode ``rec.episode`` (logged as episode + 1)."""
        self._w(Topic.POLICY_UPDATE, s.PolicyUpdate(
            episode=rec.episode + 1, subgoal=_pair(rec.pair), updated_state=rec.state,
            old_mean=rec.old.mean.tolist(), new_mean=rec.new.mean.tolist(),
            old_covariance=s.Matrix.from_array(rec.old.covariance),
            new_covariance=s.Matrix.from_array(rec.new.covariance),
            weights=rec.weights.tolist(), returns=rec.returns.tolist(),
            rollout_indices=list(range(len(rec.returns))), h=rec.h,
            covariance_floor=rec.cov_floor))

    def failures(self, episode: int, assessment: Assessment, expected: np.ndarray,
                 observed_goal: np.ndarray, observed_action: np.ndarray,
                 progress: np.ndarray | None = None, floors: np.ndarray | None = None) -> None:
        """One SubgoalFailure per failed keyframe that forms a sub-goal pair.

        ``progress`` (m,) and ``floors`` (m,) are each keyframe's progress and its
        expected goal state's floor (None without a progress axis).
        """
        for i in assessment.failed_keyframes:
            if i == 0:
                continue
            pair = (int(observed_action[i - 1]), int(observed_action[i]))
            if pair[0] == pair[1]:
                continue
            self._w(Topic.SUBGOAL_FAILURE, s.SubgoalFailure(
                episode=episode, keyframe_index=i, subgoal=_pair(pair),
                expected_goal_state=int(expected[i]), observed_goal_state=int(observed_goal[i]),
                observed_progress=None if progress is None else float(progress[i]),
                progress_floor=None if floors is None else float(floors[i])))

    def episode(self, rec: EpisodeRecord) -> None:
        """EpisodeSummary (search episode ``rec.episode`` logged as episode + 1)."""
        self._w(Topic.EPISODE_SUMMARY, s.EpisodeSummary(
            episode=rec.episode + 1, subgoal=_pair(rec.pair), updated_state=rec.state,
            mean_return=rec.skill_return, best_rollout_return=rec.best_rollout_return,
            subgoal_success=rec.subgoal_success, skill_success=rec.skill_success,
            euclidean_displacement=rec.euclidean_displacement,
            angular_displacement=rec.angular_displacement))

    def snapshot(self, after_episode: int, skill_json: str) -> None:
        """ModelSnapshot of the whole skill."""
        self._w(Topic.MODEL_SNAPSHOT, s.ModelSnapshot(after_episode=after_episode,
                                                      skill_json=skill_json))

    def setup(self, setup: s.RepairSetup) -> None:
        """The RepairSetup, once, before the first execution (t = 0)."""
        self._w(Topic.REPAIR_SETUP, setup, 0)

    def execution(self, *, episode: int, index: int, is_mean: bool, reset_seed: int | None,
                  start_episode: int | None, window, commanded: np.ndarray,
                  chunk_sizes: list[int], means: np.ndarray | None, t_ns: np.ndarray,
                  run) -> None:
        """The RobotExecution record of one execution (what its replay needs).

        Parameters
        ----------
        window : kflog.execution.RolloutWindow or None
            A rollout's window (None for a mean execution).
        commanded : array of shape (K, 7)
        means : array of shape (l_A, 7) or None
            The action means a mean execution ran.
        t_ns : array of shape (n,)
            The execution's placed sample times.
        run : kflog.execution.Run
        """
        gt = run.execution.final_ground_truth
        self._w(Topic.ROBOT_EXECUTION, s.RobotExecution(
            episode=episode, rollout_index=index, is_mean=is_mean, reset_seed=reset_seed,
            start_episode=start_episode,
            window_start=-1 if window is None else int(window.start),
            window_end=-1 if window is None else int(window.end),
            commanded=s.Matrix.from_array(np.asarray(commanded, dtype=float).reshape(-1, 7)),
            chunk_sizes=[int(c) for c in chunk_sizes],
            means=None if means is None else s.Matrix.from_array(np.asarray(means)),
            start_time_ns=int(t_ns[0]) if len(t_ns) else self.clock.now_ns,
            end_time_ns=int(t_ns[-1]) if len(t_ns) else self.clock.now_ns,
            normalised_return=float(run.normalised_return),
            task_success=None if gt is None else bool(gt.success),
            progress=None if gt is None else float(gt.progress)),
            int(t_ns[-1]) if len(t_ns) else None)


def cloud_msgs(clouds: list) -> list:
    """Object clouds (N_i, 3) as PointCloud messages in the object frame (None if empty)."""
    return [s.PointCloud(frame_id="object", points=np.asarray(c, dtype=np.float32))
            if len(c) else None for c in clouds]


class ChunkStream:
    """Writes one execution's samples chunk by chunk (:meth:`RepairLog.chunk_stream`).

    Attributes
    ----------
    times : array of shape (T,)
        The log times of the samples written so far, the execution's :meth:`SessionClock.place`.
    """

    def __init__(self, log: RepairLog) -> None:
        self.log = log
        self._times: list[np.ndarray] = []
        log.clock.begin()

    def chunk(self, ex: Execution, skip: int) -> None:
        """``on_chunk(ex, skip)``: write ``ex``'s samples after the first ``skip``."""
        log = self.log
        t = log.clock.place_next(ex.t_ns[skip:])
        joints = log.joint_states(ex)
        log.stream(t, np.asarray(ex.ee_pose)[skip:], cloud_msgs(list(ex.clouds)[skip:]),
                   list(ex.ground_truth)[skip:], None if joints is None else joints[skip:])
        self._times.append(t)

    @property
    def times(self) -> np.ndarray:
        return (np.concatenate(self._times) if self._times
                else np.zeros(0, dtype=np.int64))
