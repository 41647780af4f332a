"""Plots and text of one run: returns, beliefs, goal states, rewards, the event log."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from replay import _paths
from replay._clock import TimelineLookup, rollout_start, shown_return
from schemas import (
    DBNStateEstimate,
    EpisodeSummary,
    GoalFeatures,
    ObjectGroundTruth,
    Rollout,
    StepReward,
)


def _style(
    rec: rr.RecordingStream, entity: str, names: Sequence[str], color=None, points: bool = False
) -> None:
    kw = {"names": list(names)}
    if color is not None:
        kw["colors"] = [color] * len(names)
    rec.log(entity, rr.SeriesPoints(**kw) if points else rr.SeriesLines(**kw), static=True)


def _multi(
    rec: rr.RecordingStream,
    entity: str,
    cols: list[rr.TimeColumn],
    values: list[list[float]],
    prefix: str,
) -> None:
    """Send rows of equal-length vectors as one multi-series Scalars entity."""
    width = max(len(v) for v in values)
    rows = [list(v) + [np.nan] * (width - len(v)) for v in values]
    _style(rec, entity, [f"{prefix}{i}" for i in range(width)])
    rec.send_columns(
        entity,
        indexes=cols,
        columns=rr.Scalars.columns(scalars=np.asarray(rows, float).reshape(-1)).partition(
            [width] * len(rows)
        ),
    )


def log_returns(
    rec: rr.RecordingStream,
    run: str,
    label: str,
    color: tuple[int, int, int, int],
    clock: TimelineLookup,
    rollouts: Sequence[tuple[int, Rollout]],
    summaries: Sequence[tuple[int, EpisodeSummary]],
) -> None:
    """Returns per rollout (``/returns/{run}/rollout``) and per episode (``.../episode``).

    Rows of the rollout series sit on the rollout counter (order of start times), their
    episode and their start time; the episode series holds the mean skill's return.
    """
    base = _paths.returns(run)
    if rollouts:
        ordered = sorted(rollouts, key=lambda p: rollout_start(*p))
        _style(rec, f"{base}/rollout", [f"{label} rollout"], color, points=True)
        rec.send_columns(
            f"{base}/rollout",
            indexes=clock.columns(
                [rollout_start(t, r) for t, r in ordered],
                episode=[r.episode for _, r in ordered],
                rollout=np.arange(len(ordered)),
            ),
            columns=rr.Scalars.columns(scalars=[shown_return(r) for _, r in ordered]),
        )
        _log_gp(rec, f"{base}/gp_prediction", label, color, clock, ordered)
    if summaries:
        ordered_s = sorted(summaries, key=lambda p: p[1].episode)
        times = [t for t, _ in ordered_s]
        eps = [s.episode for _, s in ordered_s]
        cols = clock.columns(times, episode=eps)
        _style(rec, f"{base}/episode", [f"{label} episode (mean skill)"], color)
        rec.send_columns(
            f"{base}/episode",
            indexes=cols,
            columns=rr.Scalars.columns(scalars=[s.mean_return for _, s in ordered_s]),
        )


def _log_gp(
    rec: rr.RecordingStream,
    entity: str,
    label: str,
    color: tuple[int, int, int, int],
    clock: TimelineLookup,
    ordered: Sequence[tuple[int, Rollout]],
) -> None:
    """BO-PI2's GP prediction of each executed candidate's return (crosses)."""
    rows = [(i, t, r) for i, (t, r) in enumerate(ordered) if r.gp_mean is not None]
    if not rows:
        return
    rec.log(
        entity,
        rr.SeriesPoints(
            names=[f"{label} GP prediction"], colors=[color], markers=["cross"], marker_sizes=[4.0]
        ),
        static=True,
    )
    rec.send_columns(
        entity,
        indexes=clock.columns(
            [rollout_start(t, r) for _, t, r in rows],
            episode=[r.episode for _, _, r in rows],
            rollout=[i for i, _, _ in rows],
        ),
        columns=rr.Scalars.columns(scalars=[r.gp_mean for _, _, r in rows]),
    )


def log_step_rewards(
    rec: rr.RecordingStream,
    run: str,
    clock: TimelineLookup,
    steps: Sequence[tuple[int, StepReward]],
) -> None:
    """Dense reward and the online goal belief at each 10 Hz step."""
    if not steps:
        return
    base = _paths.plots(run)
    times = [t for t, _ in steps]
    cols = clock.columns(times)
    _style(rec, f"{base}/reward/step", ["step reward"])
    rec.send_columns(
        f"{base}/reward/step",
        indexes=cols,
        columns=rr.Scalars.columns(scalars=[s.reward for _, s in steps]),
    )
    with_belief = [(t, s) for t, s in steps if s.goal_belief]
    if with_belief:
        _multi(
            rec,
            f"{base}/goal_belief",
            clock.columns([t for t, _ in with_belief]),
            [s.goal_belief for _, s in with_belief],
            "g",
        )


def log_estimates(
    rec: rr.RecordingStream,
    run: str,
    clock: TimelineLookup,
    estimates: Sequence[tuple[int, DBNStateEstimate]],
) -> None:
    """Goal belief of each DBN estimate, and expected vs observed (Viterbi) goal states.

    Expected and observed goal states are series over the ``keyframe`` timeline (one row
    per keyframe of the decoded sequence), also bar charts of the latest assessment.
    """
    base = _paths.plots(run)
    belief = [(t, e) for t, e in estimates if e.goal_belief]
    if belief:
        kfs = [e.keyframe_index or 0 for _, e in belief]
        _multi(
            rec,
            f"{base}/dbn_goal_belief",
            clock.columns([t for t, _ in belief], keyframe=kfs),
            [e.goal_belief for _, e in belief],
            "g",
        )
    if any(e.expected_goal for _, e in estimates):
        for name, color in (
            ("expected", _paths.COLOR_EXPECTED),
            ("observed", _paths.COLOR_OBSERVED),
        ):
            _style(rec, f"{base}/goal_state/{name}", [f"{name} goal state"], color)
    for t, e in estimates:
        if not e.expected_goal:  # a rollout's segment, not an assessment of the whole skill
            continue
        observed, expected = list(e.viterbi_goal), list(e.expected_goal)
        for name, vals in (("expected", expected), ("observed", observed)):
            if not vals:
                continue
            m = len(vals)
            rec.send_columns(
                f"{base}/goal_state/{name}",
                indexes=clock.columns([t] * m, keyframe=np.arange(m)),
                columns=rr.Scalars.columns(scalars=vals),
            )
            color = _paths.COLOR_EXPECTED if name == "expected" else _paths.COLOR_OBSERVED
            # grouped bars: expected on the left, observed on the right of each keyframe,
            # keyframes numbered from 1 as in every table kflog prints
            shift = 0.0 if name == "expected" else 0.4
            bars = rr.BarChart(
                np.asarray(vals, float),
                color=color,
                abscissa=np.arange(1, m + 1, dtype=float) + shift,
                widths=np.full(m, 0.4, dtype=np.float32),
            )
            clock.log_at(rec, f"{base}/goal_state_bars/{name}", t, bars)


def log_features(
    rec: rr.RecordingStream,
    run: str,
    clock: TimelineLookup,
    features: Sequence[tuple[int, GoalFeatures]],
    truth: Sequence[tuple[int, ObjectGroundTruth]],
) -> None:
    """Goal features (the DBN's y) and the simulator's true task progress over time."""
    base = _paths.plots(run)
    feats = [(t, f) for t, f in features if f.values]
    if feats:
        _multi(
            rec,
            f"{base}/goal_features",
            clock.columns([t for t, _ in feats]),
            [f.values for _, f in feats],
            "y",
        )
    if truth:
        _style(rec, f"{base}/progress", ["true progress"])
        rec.send_columns(
            f"{base}/progress",
            indexes=clock.columns([t for t, _ in truth]),
            columns=rr.Scalars.columns(scalars=[g.progress for _, g in truth]),
        )
