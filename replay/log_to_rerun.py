"""Log the messages of one kflog session to a Rerun recording stream.

The mapping is :class:`SessionMapper`: one message at a time, dispatched on its type (not
its topic, so foreign MCAP files whose channels decode to kflog models are shown too).
:func:`log_session` feeds it a whole log (``kflog view``); :mod:`replay.live` feeds it
each message as a LogWriter writes it. Both take the stream as an argument (no global
``rr.log``) and messages as ``(topic, log_time_ns, message)`` triples, such as
``LogReader.messages()`` yields.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import rerun as rr

from replay import _camera, _model, _paths, _robot, _scene, _series, _text, _ucb
from replay._clock import TimelineLookup, rollout_start, shown_return
from replay._frames import FrameTree, log_transforms
from schemas import (
    REGISTRY,
    CameraCalibration,
    CompressedImage,
    DBNStateEstimate,
    EndEffectorPose,
    EpisodeSummary,
    FrameTransform,
    GoalFeatures,
    JointState,
    Keyframe,
    KflogMessage,
    ModelSnapshot,
    ObjectGroundTruth,
    PointCloud,
    PolicyUpdate,
    RawImage,
    Rollout,
    SceneUpdate,
    SessionInfo,
    StepReward,
    SubgoalFailure,
)

#: Message types shown (every registered one); anything else is counted in
#: ``RunSummary.skipped``.
SHOWN = tuple(REGISTRY.values())


@dataclass(frozen=True)
class RunSummary:
    """What was logged for one session; the blueprint is built from a list of these.

    Attributes
    ----------
    run : str
        Entity-path label of the run (``/{run}/world`` ...).
    label : str
        Human-readable name (method or file name) used in plot legends.
    kind : str
        ``SessionInfo.kind`` or ``"other"`` when the log has no session record.
    method : str or None
        The sampler of the rollouts (``bo-pi2``, ``pi2-es-cov``), None without rollouts.
    counts : dict
        Message type name -> number of messages logged.
    object_entity : str
        Entity of the object frame (keyframes, emissions and policy live below it).
    skipped : dict
        Message type or topic -> number of messages not shown.
    unreadable_snapshots : int
        Model snapshots whose skill JSON held no action emissions.
    bounds : pair of 3-tuples or None
        Lowest and highest corner (m, object frame) of the keyframes, end-effector poses
        and rollout candidates, for placing the 3D camera; None when there are none.
    models : tuple of str
        Entity-path patterns of the URDF models drawn (arm, table, object), which the
        3D views include beside ``/{run}/world/**`` (:mod:`replay._robot`).
    arm : pair of 3-tuples or None
        The drawn arm's base and a point above it (m, object frame): the 3D camera backs
        off to show it whole. None when no arm is drawn.
    cameras : tuple of str
        Pinhole entities of the camera images logged (:mod:`replay._camera`), each shown
        in a 2D view.
    """

    run: str
    label: str
    kind: str
    method: str | None
    counts: dict[str, int]
    object_entity: str
    skipped: dict[str, int] = field(default_factory=dict)
    unreadable_snapshots: int = 0
    bounds: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    models: tuple[str, ...] = ()
    arm: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    cameras: tuple[str, ...] = ()

    def has(self, kind: type[KflogMessage]) -> bool:
        """Whether any message of ``kind`` was logged."""
        return self.counts.get(kind.__name__, 0) > 0


class SessionMapper:
    """The mapping from one session's messages to Rerun, applied one message at a time.

    ``kflog view`` (:func:`log_session`) and a live session (:mod:`replay.live`) both
    feed messages through :meth:`add` and end with :meth:`finish`; they differ only in
    what the mapper knows in advance. Offline, ``clock`` and ``frames`` come from the
    whole log (so every row carries its keyframe / rollout from the start); live, the
    mapper learns them as the messages arrive (``clock=None``).

    Stream messages (clouds, poses, transforms, rewards, features, estimates) and text
    lines wait in a buffer until :meth:`flush`, which logs each kind as one column batch:
    offline that is once, at the end; live, after each batch of messages the sink takes
    from its queue. Everything else is logged on arrival.

    Parameters
    ----------
    rec : rr.RecordingStream
        Where to log.
    run : str
        Entity-path label (sanitised).
    label : str, optional
        Legend name of the run's series (defaults to ``run``).
    color : tuple of 4 ints
        RGBA colour of the run's return series.
    clock : TimelineLookup, optional
        Every keyframe and rollout of the log (offline); None grows it from the messages.
    frames : sequence of FrameTransform
        Every transform of the log (offline); live, links are learnt as they arrive.
    several_demos : bool, optional
        Whether the log holds several keyframe sequences (offline); otherwise decided from
        the session's kind (learn, improve) and the keyframes seen so far.
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        *,
        run: str,
        label: str | None = None,
        color: tuple[int, int, int, int] = _paths.RUN_COLORS[0],
        clock: TimelineLookup | None = None,
        frames: Sequence[FrameTransform] = (),
        several_demos: bool | None = None,
    ) -> None:
        self.rec = rec
        self.run = _paths.sanitize(run)
        self.label = label or self.run
        self.color = color
        self._growing = clock is None
        self.clock = clock or TimelineLookup.build([], [])
        self.tree = FrameTree(self.run, [f for f in frames if not _robot.is_link_transform(f)])
        self.models = _robot.SceneModels(rec, self.run, self.tree.root, self.tree.entity("object"))
        self._several = several_demos
        self.counts: Counter = Counter()
        self.skipped: Counter = Counter()
        self._session: SessionInfo | None = None
        self._started = False
        self._keyframes: list[tuple[int, Keyframe]] = []
        self._kf_by_index: dict[int, Keyframe] = {}
        self._seqs: list[list[Keyframe]] = []
        self._rollouts: list[tuple[int, Rollout]] = []
        self._current: list[Rollout] = []
        self._any_ucb = False
        self._methods: set[str] = set()
        self._last_start: int | None = None
        self._ee_styled: set[str] = set()
        self._ee_all: dict[str, list[tuple[int, np.ndarray]]] = {}
        self._ee_pending: dict[str, list[tuple[int, np.ndarray]]] = {}
        self._snap_times: list[int] = []
        self._snap_emissions: list = []
        self._bad_snapshots = 0
        self._failures: list[tuple[int, SubgoalFailure]] = []
        self._lo: np.ndarray | None = None
        self._hi: np.ndarray | None = None
        self._buffer: dict[type, list] = {k: [] for k in _BUFFERED}
        self._text: list[tuple[int, KflogMessage]] = []
        self._steps0: list[tuple[int, StepReward]] = []
        self._summaries = 0
        self._world_object: np.ndarray | None = None
        self._cameras: list[str] = []

    # -- public ------------------------------------------------------------------------
    def add(self, topic: str, t: int, msg: object, *, wall_ns: int | None = None) -> None:
        """Log one message (``t`` its log time, ns; ``wall_ns`` the wall clock, live)."""
        kind = type(msg)
        t = int(t)
        if kind not in _HANDLERS:
            self.skipped[f"{topic} ({kind.__name__})"] += 1
            return
        if kind is FrameTransform and _robot.is_link_transform(msg):
            # the arm's own links: drawn from the joint states (replay._robot)
            self.counts[kind.__name__] += 1
            self.models.base(msg)
            return
        if self._failures and not (
            kind is SubgoalFailure and msg.episode == self._failures[0][1].episode
        ):
            self._flush_failures()
        self.counts[kind.__name__] += 1
        if not self._started:
            self._start()
        if wall_ns is not None:
            self.clock = replace(self.clock, wall_ns=int(wall_ns))
        if kind in _BUFFERED:
            self._buffer[kind].append((t, str(topic), msg))
        _HANDLERS[kind](self, str(topic), t, msg)
        if kind in _DESCRIBED:
            self._text.append((t, msg))

    def flush(self) -> None:
        """Log the buffered stream messages and text lines (one column batch per kind)."""
        b = {k: v for k, v in self._buffer.items() if v}
        if not b and not self._text:
            return
        self._buffer = {k: [] for k in _BUFFERED}
        rec, tree, clock, run = self.rec, self.tree, self.clock, self.run
        pairs = {k: [(t, m) for t, _, m in v] for k, v in b.items()}
        if FrameTransform in b:
            log_transforms(rec, tree, clock, pairs[FrameTransform])
        if PointCloud in b:
            _scene.log_clouds(rec, tree, clock, b[PointCloud])
        if EndEffectorPose in b:
            frames = {m.frame_id for _, m in pairs[EndEffectorPose]}
            new = not frames <= self._ee_styled
            self._ee_styled |= frames
            _scene.log_ee(
                rec, tree, clock, pairs[EndEffectorPose], _paths.plots(run), static=new,
                path=False,
            )
        if StepReward in b:
            _series.log_step_rewards(rec, run, clock, pairs[StepReward])
        if DBNStateEstimate in b:
            _series.log_estimates(rec, run, clock, pairs[DBNStateEstimate])
        if CompressedImage in b or RawImage in b:
            _camera.log_images(rec, tree, clock, pairs.get(CompressedImage, []),
                               pairs.get(RawImage, []))
        if JointState in b:
            self.models.joints(clock, pairs[JointState])
        if ObjectGroundTruth in b:
            self.models.ground_truth(clock, pairs[ObjectGroundTruth])
        if GoalFeatures in b or ObjectGroundTruth in b:
            _series.log_features(
                rec, run, clock, pairs.get(GoalFeatures, []), pairs.get(ObjectGroundTruth, []),
                label=self.label, color=self.color,
            )
        if self._text:
            rows, self._text = self._text, []
            _text.log_text(rec, _paths.events(run), clock, rows)

    def refresh(self) -> None:
        """Live: redraw what offline is drawn once at the end (the end-effector path of a
        session without rollouts); static rows only, so the final recording is the same."""
        if self._rollouts or (self._session is not None and self._session.kind == "improve"):
            return
        self._static_paths()

    def finish(self) -> RunSummary:
        """Log what waits for the end (pending paths and failures) and summarise the run."""
        self._flush_failures()
        self.flush()
        if self.clock.has_rollouts:
            self._flush_paths(None)
        else:
            self._static_paths()
        return self.summary()

    def summary(self) -> RunSummary:
        """What was logged so far (logs nothing)."""
        obj = self.tree.entity("object")
        if not self.counts:
            return RunSummary(self.run, self.label, "other", None, {}, obj, dict(self.skipped))
        bounds = None
        if self._lo is not None and self._hi is not None:
            bounds = (tuple(self._lo.tolist()), tuple(self._hi.tolist()))
        base = self.models.base_in_object(self._world_object)
        return RunSummary(
            run=self.run,
            label=self.label,
            kind=self._session.kind if self._session else "other",
            method=",".join(sorted(self._methods)) or None,
            counts=dict(self.counts),
            object_entity=obj,
            skipped=dict(self.skipped),
            unreadable_snapshots=self._bad_snapshots,
            bounds=bounds,
            models=tuple(self.models.entities),
            arm=None if base is None else (tuple(base[0].tolist()), tuple(base[1].tolist())),
            cameras=tuple(self._cameras),
        )

    # -- internals ---------------------------------------------------------------------
    def _start(self) -> None:
        self._started = True
        self.rec.log(self.tree.root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.rec.log(self.tree.entity("object"), rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def _grow(self) -> None:
        if self._growing:
            self.clock = replace(
                TimelineLookup.build(self._keyframes, self._rollouts), wall_ns=self.clock.wall_ns
            )

    def _extend(self, xyz: Sequence[Sequence[float]]) -> None:
        arr = np.asarray(xyz, dtype=float).reshape(-1, 3)
        if not arr.size:
            return
        lo, hi = arr.min(axis=0), arr.max(axis=0)
        self._lo = lo if self._lo is None else np.minimum(self._lo, lo)
        self._hi = hi if self._hi is None else np.maximum(self._hi, hi)

    def _obj(self) -> str:
        return self.tree.entity("object")

    def _session_info(self, topic: str, t: int, msg: SessionInfo) -> None:
        self._session = self._session or msg
        self.models.session(self._session)

    def _transform(self, topic: str, t: int, msg: FrameTransform) -> None:
        self.tree.add(msg)
        if msg.parent_frame_id == "world" and msg.child_frame_id == "object":
            self._world_object = np.array([*msg.translation, *msg.rotation])

    def _ee(self, topic: str, t: int, msg: EndEffectorPose) -> None:
        xyz = np.asarray(msg.pose.position, dtype=float)
        self._ee_all.setdefault(msg.frame_id, []).append((t, xyz))
        self._ee_pending.setdefault(msg.frame_id, []).append((t, xyz))
        if msg.frame_id == "object":
            self._extend([xyz])

    def _static_paths(self) -> None:
        for frame, rows in self._ee_all.items():
            if rows:
                times = np.asarray([t for t, _ in rows], dtype=np.int64)
                xyz = np.asarray([p for _, p in rows])
                _scene.log_path(
                    self.rec, f"{self.tree.entity(frame)}/ee_path", self.clock, times, xyz
                )

    def _flush_paths(self, before: int | None) -> None:
        """Log the strips of the samples before ``before`` (all when None), per rollout."""
        for frame, rows in self._ee_pending.items():
            done = [p for p in rows if before is None or p[0] < before]
            if not done:
                continue
            self._ee_pending[frame] = [p for p in rows if before is not None and p[0] >= before]
            times = np.asarray([t for t, _ in done], dtype=np.int64)
            xyz = np.asarray([p for _, p in done])
            returns = [shown_return(r) for _, r in
                       sorted(self._rollouts, key=lambda p: rollout_start(*p))]
            _scene.log_path(
                self.rec, f"{self.tree.entity(frame)}/ee_path", self.clock, times, xyz, returns
            )

    def _keyframe(self, topic: str, t: int, msg: Keyframe) -> None:
        if not self._seqs or msg.index <= self._seqs[-1][-1].index:
            self._seqs.append([])
        self._seqs[-1].append(msg)
        self._keyframes.append((t, msg))
        self._kf_by_index[msg.index] = msg
        self._grow()
        # learn and improve logs hold many keyframe sequences (demonstrations, mean-skill
        # executions): known from the session, so live splits them from the first one on
        several = bool(self._several) or len(self._seqs) > 1 or (
            self._session is not None and self._session.kind in ("learn", "improve")
        )
        _scene.log_keyframe(
            self.rec, self.tree, self.clock, t, self._seqs[-1], len(self._seqs) - 1, several
        )
        if msg.frame_id == "object":
            self._extend([msg.pose.position])

    def _snapshot(self, topic: str, t: int, msg: ModelSnapshot) -> None:
        snaps, bad = _model.log_snapshots(self.rec, self._obj(), self.clock, [(t, msg)])
        self._bad_snapshots += bad
        if snaps.emissions:
            i = int(np.searchsorted(self._snap_times, t, side="right"))
            self._snap_times.insert(i, t)
            self._snap_emissions.insert(i, snaps.emissions[0])

    def _failure(self, topic: str, t: int, msg: SubgoalFailure) -> None:
        self._failures.append((t, msg))

    def _flush_failures(self) -> None:
        if not self._failures:
            return
        rows, self._failures = self._failures, []
        snaps = _model.Snapshots(
            np.asarray(self._snap_times, dtype=np.int64), tuple(self._snap_emissions)
        )
        _model.log_failures(self.rec, self._obj(), self.clock, rows, snaps, self._kf_by_index)

    def _summary(self, topic: str, t: int, msg: EpisodeSummary) -> None:
        _model.clear_failures_on_success(self.rec, self._obj(), self.clock, [(t, msg)])
        # the episode-0 start point (from the initial execution's steps) goes with the
        # first summary only, as offline where it is logged once
        steps = self._steps0 if not self._summaries else []
        self._summaries += 1
        _series.log_returns(
            self.rec, self.run, self.label, self.color, self.clock, [], [(t, msg)], steps
        )

    def _rollout(self, topic: str, t: int, msg: Rollout) -> None:
        counter = len(self._rollouts)
        self._rollouts.append((t, msg))
        self._methods.add(msg.sampler)
        self._grow()
        start = rollout_start(t, msg)
        if self._last_start is None or start > self._last_start:
            self._last_start = start
            self._flush_paths(start)
        obj, one = self._obj(), [(t, msg)]
        _model.log_candidates(
            self.rec, obj, self.clock, one, first_counter=counter, current=self._current
        )
        # a BO-PI2 rollout without candidates (mean skill, a GP without data yet) clears
        # the previous choice; known from the rollout itself, so live and offline agree
        self._any_ucb |= msg.candidate_positions is not None or msg.sampler == "bo-pi2"
        _ucb.log_ucb_candidates(
            self.rec, obj, self.clock, one, first_counter=counter, empty_rows=self._any_ucb
        )
        _model.log_trajectories(self.rec, obj, self.clock, one, first_counter=counter)
        _series.log_returns(
            self.rec, self.run, self.label, self.color, self.clock, one, [],
            first_rollout=counter,
        )
        self._extend([msg.parameters[:3]] if len(msg.parameters) >= 3 else [])
        if msg.candidate_positions is not None:
            self._extend(msg.candidate_positions.to_array())

    def _calibration(self, topic: str, t: int, msg: CameraCalibration) -> None:
        entity = _camera.log_calibration(self.rec, self.tree, msg)
        if entity not in self._cameras:
            self._cameras.append(entity)

    def _update(self, topic: str, t: int, msg: PolicyUpdate) -> None:
        _model.log_updates(self.rec, self._obj(), self.clock, [(t, msg)])

    def _buffered(self, topic: str, t: int, msg: object) -> None:
        """Stream messages: logged by :meth:`flush`."""

    def _step(self, topic: str, t: int, msg: StepReward) -> None:
        if msg.episode == 0:
            self._steps0.append((t, msg))


#: The mapping: message type -> the SessionMapper method that logs it.
_HANDLERS: dict[type, Callable[[SessionMapper, str, int, object], None]] = {
    SessionInfo: SessionMapper._session_info,
    FrameTransform: SessionMapper._transform,
    PointCloud: SessionMapper._buffered,
    EndEffectorPose: SessionMapper._ee,
    Keyframe: SessionMapper._keyframe,
    ModelSnapshot: SessionMapper._snapshot,
    SubgoalFailure: SessionMapper._failure,
    EpisodeSummary: SessionMapper._summary,
    Rollout: SessionMapper._rollout,
    PolicyUpdate: SessionMapper._update,
    StepReward: SessionMapper._step,
    DBNStateEstimate: SessionMapper._buffered,
    GoalFeatures: SessionMapper._buffered,
    ObjectGroundTruth: SessionMapper._buffered,
    JointState: SessionMapper._buffered,
    CameraCalibration: SessionMapper._calibration,
    CompressedImage: SessionMapper._buffered,
    RawImage: SessionMapper._buffered,
    # Foxglove's keyframe markers: Rerun draws the keyframes from their Keyframe messages
    SceneUpdate: SessionMapper._buffered,
}
#: Types logged by ``SessionMapper.flush`` as column batches.
_BUFFERED = (FrameTransform, PointCloud, EndEffectorPose, StepReward, DBNStateEstimate,
             GoalFeatures, ObjectGroundTruth, JointState, CompressedImage, RawImage)
#: Types that may get a line in the run's text log (``_text.describe``).
_DESCRIBED = (SessionInfo, Keyframe, SubgoalFailure, Rollout, PolicyUpdate, EpisodeSummary,
              DBNStateEstimate)


def log_session(
    rec: rr.RecordingStream,
    messages: Iterable[tuple[str, int, object]],
    *,
    run: str,
    label: str | None = None,
    color: tuple[int, int, int, int] = _paths.RUN_COLORS[0],
) -> RunSummary:
    """Log one session's messages to ``rec`` under ``/{run}`` and ``/returns/{run}``.

    The messages go through :class:`SessionMapper` in log-time order, with the clock and
    frame tree of the whole log known in advance.

    Parameters
    ----------
    rec : rr.RecordingStream
        Where to log (its sink, file, viewer or memory, is the caller's choice).
    messages : iterable of (topic, log_time_ns, message)
        The session, in any order; messages are pydantic models from ``schemas``.
    run : str
        Entity-path label (sanitised).
    label : str, optional
        Legend name of the run's series (defaults to ``run``).
    color : tuple of 4 ints
        RGBA colour of the run's return series.

    Returns
    -------
    RunSummary
    """
    ordered = sorted(messages, key=lambda m: int(m[1]))
    keyframes = [(int(t), m) for _, t, m in ordered if type(m) is Keyframe]
    mapper = SessionMapper(
        rec,
        run=run,
        label=label,
        color=color,
        clock=TimelineLookup.build(
            keyframes, [(int(t), m) for _, t, m in ordered if type(m) is Rollout]
        ),
        frames=[m for _, _, m in ordered if type(m) is FrameTransform],
        several_demos=len(_scene.keyframe_sequences(keyframes)) > 1,
    )
    for topic, t, msg in ordered:
        mapper.add(topic, t, msg)
    return mapper.finish()
