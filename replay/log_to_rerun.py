"""Log the messages of one kflog session to a Rerun recording stream.

The single entry point is :func:`log_session`; it takes the stream as an argument (no
global ``rr.log``) and the messages as ``(topic, log_time_ns, message)`` triples, such as
``LogReader.messages()`` yields. Messages are dispatched on their type, not their topic, so
foreign MCAP files whose channels decode to kflog models are shown too.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import rerun as rr

from replay import _model, _paths, _scene, _series, _text, _ucb
from replay._clock import TimelineLookup
from replay._frames import FrameTree, log_transforms
from schemas import (
    REGISTRY,
    DBNStateEstimate,
    EndEffectorPose,
    EpisodeSummary,
    FrameTransform,
    GoalFeatures,
    Keyframe,
    KflogMessage,
    ModelSnapshot,
    ObjectGroundTruth,
    PointCloud,
    PolicyUpdate,
    Rollout,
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

    def has(self, kind: type[KflogMessage]) -> bool:
        """Whether any message of ``kind`` was logged."""
        return self.counts.get(kind.__name__, 0) > 0


def _group(
    messages: Iterable[tuple[str, int, object]],
) -> tuple[dict[type, list[tuple[int, object]]], list[tuple[int, str, PointCloud]], Counter]:
    by_type: dict[type, list[tuple[int, object]]] = {k: [] for k in SHOWN}
    clouds: list[tuple[int, str, PointCloud]] = []
    skipped: Counter = Counter()
    for topic, t, msg in messages:
        kind = type(msg)
        if kind is PointCloud:
            clouds.append((int(t), str(topic), msg))
        if kind in by_type:
            by_type[kind].append((int(t), msg))
        else:
            skipped[f"{topic} ({kind.__name__})"] += 1
    return by_type, clouds, skipped


def log_session(
    rec: rr.RecordingStream,
    messages: Iterable[tuple[str, int, object]],
    *,
    run: str,
    label: str | None = None,
    color: tuple[int, int, int, int] = _paths.RUN_COLORS[0],
) -> RunSummary:
    """Log one session's messages to ``rec`` under ``/{run}`` and ``/returns/{run}``.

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
    run = _paths.sanitize(run)
    label = label or run
    g, clouds, skipped = _group(messages)
    if not clouds and not any(g.values()):
        return RunSummary(
            run, label, "other", None, {}, _paths.world(run) + "/object", dict(skipped)
        )
    clock = TimelineLookup.build(g[Keyframe], g[Rollout])
    tree = FrameTree(run, [m for _, m in g[FrameTransform]])
    obj = tree.entity("object")
    log_transforms(rec, tree, clock, g[FrameTransform])
    rec.log(obj, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _scene.log_clouds(rec, tree, clock, clouds)
    _scene.log_ee(rec, tree, clock, g[EndEffectorPose], _paths.plots(run))
    _scene.log_keyframes(rec, tree, clock, g[Keyframe])
    snaps, bad = _model.log_snapshots(rec, obj, clock, g[ModelSnapshot])
    keyframes = {m.index: m for _, m in sorted(g[Keyframe], key=lambda p: p[0])}
    _model.log_failures(rec, obj, clock, g[SubgoalFailure], snaps, keyframes)
    _model.clear_failures_on_success(rec, obj, clock, g[EpisodeSummary])
    _model.log_candidates(rec, obj, clock, g[Rollout])
    _ucb.log_ucb_candidates(rec, obj, clock, g[Rollout])
    _model.log_updates(rec, obj, clock, g[PolicyUpdate])
    _model.log_trajectories(rec, obj, clock, g[Rollout])
    _series.log_returns(rec, run, label, color, clock, g[Rollout], g[EpisodeSummary])
    _series.log_step_rewards(rec, run, clock, g[StepReward])
    _series.log_estimates(rec, run, clock, g[DBNStateEstimate])
    _series.log_features(rec, run, clock, g[GoalFeatures], g[ObjectGroundTruth])
    described = [p for kind in SHOWN for p in g[kind]]
    _text.log_text(rec, _paths.events(run), clock, described)
    session = g[SessionInfo][0][1] if g[SessionInfo] else None
    methods = sorted({r.sampler for _, r in g[Rollout]})
    return RunSummary(
        run=run,
        label=label,
        kind=session.kind if session else "other",
        method=",".join(methods) or None,
        counts={k.__name__: len(v) for k, v in g.items() if v},
        object_entity=obj,
        skipped=dict(skipped),
        unreadable_snapshots=bad,
        bounds=_bounds(g),
    )


def _bounds(
    g: dict[type, list[tuple[int, object]]],
) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """Corners of the object-frame content (see ``RunSummary.bounds``)."""
    pts = [m.pose.position for _, m in g[Keyframe] if m.frame_id == "object"]
    pts += [m.pose.position for _, m in g[EndEffectorPose] if m.frame_id == "object"]
    pts += [m.parameters[:3] for _, m in g[Rollout] if len(m.parameters) >= 3]
    pts += [
        xyz
        for _, m in g[Rollout]
        if m.candidate_positions is not None
        for xyz in m.candidate_positions.to_array().tolist()
    ]
    if not pts:
        return None
    arr = np.asarray(pts, dtype=float)
    return tuple(arr.min(axis=0).tolist()), tuple(arr.max(axis=0).tolist())
