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
    rec: rr.RecordingStream,
    entity: str,
    names: Sequence[str],
    color=None,
    points: bool = False,
    colors: Sequence[tuple[int, ...]] | None = None,
) -> None:
    """Static legend names and colours of an entity's series (one per scalar)."""
    kw: dict = {"names": list(names)}
    if colors is not None:
        kw["colors"] = list(colors)
    elif color is not None:
        kw["colors"] = [color] * len(names)
    rec.log(entity, rr.SeriesPoints(**kw) if points else rr.SeriesLines(**kw), static=True)


def _multi(
    rec: rr.RecordingStream,
    entity: str,
    cols: list[rr.TimeColumn],
    values: list[list[float]],
    prefix: str,
    colors: Sequence[tuple[int, ...]] | None = None,
    points: bool = False,
) -> None:
    """Send rows of equal-length vectors as one multi-series Scalars entity.

    Series ``i`` is named ``{prefix}{i}``; ``colors`` (one per series, cycled) are its
    colours, Rerun's automatic ones when None.
    """
    width = max(len(v) for v in values)
    rows = [list(v) + [np.nan] * (width - len(v)) for v in values]
    shown = None if colors is None else [colors[i % len(colors)] for i in range(width)]
    _style(rec, entity, [f"{prefix}{i}" for i in range(width)], colors=shown, points=points)
    rec.send_columns(
        entity,
        indexes=cols,
        columns=rr.Scalars.columns(scalars=np.asarray(rows, float).reshape(-1)).partition(
            [width] * len(rows)
        ),
    )


#: The paper's return scale: a normalised return is ``RETURN_SCALE`` times the last reward.
RETURN_SCALE = 250.0


def return_colors(color: tuple[int, ...]) -> dict[str, tuple[int, int, int, int]]:
    """Colours of a run's return series: the run colour for the mean skill's line per
    episode, lighter for the rollout points, darker for BO-PI2's GP crosses."""
    return {
        "episode": _paths.tint(color, 0.0),
        "rollout": _paths.tint(color, 0.5),
        "gp_prediction": _paths.tint(color, -0.45),
    }


def _starting_return(
    summaries: Sequence[tuple[int, EpisodeSummary]],
    steps: Sequence[tuple[int, StepReward]],
) -> tuple[int, float] | None:
    """(time, return) of episode 0, the perturbed skill before any update, when the log
    has no summary for it: ``RETURN_SCALE`` times the last step reward of episode 0 (the
    initial mean-skill execution), as every mean-skill return is normalised."""
    if any(s.episode == 0 for _, s in summaries):
        return None
    first = [(t, s) for t, s in steps if s.episode == 0]
    if not first:
        return None
    t, last = max(first, key=lambda p: (p[0], p[1].step))
    return t, RETURN_SCALE * float(last.reward)


def log_returns(
    rec: rr.RecordingStream,
    run: str,
    label: str,
    color: tuple[int, int, int, int],
    clock: TimelineLookup,
    rollouts: Sequence[tuple[int, Rollout]],
    summaries: Sequence[tuple[int, EpisodeSummary]],
    steps: Sequence[tuple[int, StepReward]] = (),
    *,
    first_rollout: int = 0,
) -> None:
    """Returns per rollout (``/returns/{run}/rollout``) and per episode (``.../episode``).

    Rows of the rollout series sit on the rollout counter (order of start times), their
    episode and their start time; the episode series holds the mean skill's return, from
    episode 0 (the perturbed skill: the summary of episode 0, else the initial execution's
    normalised return from ``steps``). Each series has its own shade of ``color``
    (:func:`return_colors`) and a legend name starting with ``label``. ``first_rollout``
    is the rollout counter of ``rollouts[0]`` (for a caller logging one at a time).
    """
    base = _paths.returns(run)
    shade = return_colors(color)
    if rollouts:
        ordered = sorted(rollouts, key=lambda p: rollout_start(*p))
        _style(rec, f"{base}/rollout", [f"{label} rollout"], shade["rollout"], points=True)
        rec.send_columns(
            f"{base}/rollout",
            indexes=clock.columns(
                [rollout_start(t, r) for t, r in ordered],
                episode=[r.episode for _, r in ordered],
                rollout=first_rollout + np.arange(len(ordered)),
            ),
            columns=rr.Scalars.columns(scalars=[shown_return(r) for _, r in ordered]),
        )
        _log_gp(
            rec, f"{base}/gp_prediction", label, shade["gp_prediction"], clock, ordered,
            first_rollout,
        )
    start = _starting_return(summaries, steps) if summaries else None
    if summaries:
        ordered_s = sorted(summaries, key=lambda p: p[1].episode)
        times = [t for t, _ in ordered_s]
        eps = [s.episode for _, s in ordered_s]
        values = [s.mean_return for _, s in ordered_s]
        if start is not None:
            times, eps, values = [start[0], *times], [0, *eps], [start[1], *values]
        cols = clock.columns(times, episode=eps)
        _style(rec, f"{base}/episode", [f"{label} mean skill"], shade["episode"])
        rec.send_columns(
            f"{base}/episode",
            indexes=cols,
            columns=rr.Scalars.columns(scalars=values),
        )


def _log_gp(
    rec: rr.RecordingStream,
    entity: str,
    label: str,
    color: tuple[int, int, int, int],
    clock: TimelineLookup,
    ordered: Sequence[tuple[int, Rollout]],
    first_rollout: int = 0,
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
            rollout=[first_rollout + i for i, _, _ in rows],
        ),
        columns=rr.Scalars.columns(scalars=[r.gp_mean for _, _, r in rows]),
    )


def rollout_breaks(steps: Sequence[tuple[int, StepReward]]) -> list[int]:
    """Times (ns) just before each execution's first step (``step == 0``), in time order.

    A ``Clear`` logged at these times breaks the plotted lines, so no line is drawn across
    the pause between rollouts. It depends on each message alone, so a caller logging
    steps one at a time gets the same breaks.
    """
    return sorted(int(t) - 1 for t, s in steps if s.step == 0 and t > 0)


def _break_lines(
    rec: rr.RecordingStream, entity: str, clock: TimelineLookup, times: Sequence[int]
) -> None:
    if times:
        rec.send_columns(
            entity,
            indexes=clock.columns(list(times)),
            columns=rr.Clear.columns(is_recursive=[False] * len(times)),
        )


def log_step_rewards(
    rec: rr.RecordingStream,
    run: str,
    clock: TimelineLookup,
    steps: Sequence[tuple[int, StepReward]],
) -> None:
    """Dense reward and the online goal belief at each 10 Hz step, broken between rollouts.

    The belief's series are ``online g0``, ``online g1``, ... in the goal-state colours
    (``_paths.GOAL_COLORS``), as the DBN's beliefs (:func:`log_estimates`) are.
    """
    if not steps:
        return
    base = _paths.plots(run)
    steps = sorted(steps, key=lambda p: p[0])
    breaks = rollout_breaks(steps)
    times = [t for t, _ in steps]
    cols = clock.columns(times)
    _style(rec, f"{base}/reward/step", ["step reward"], _paths.RUN_COLORS[0])
    rec.send_columns(
        f"{base}/reward/step",
        indexes=cols,
        columns=rr.Scalars.columns(scalars=[s.reward for _, s in steps]),
    )
    _break_lines(rec, f"{base}/reward/step", clock, breaks)
    with_belief = [(t, s) for t, s in steps if s.goal_belief]
    if with_belief:
        width = max(len(s.goal_belief) for _, s in with_belief)
        _multi(
            rec,
            f"{base}/goal_belief",
            clock.columns([t for t, _ in with_belief]),
            [s.goal_belief for _, s in with_belief],
            "online g",
            colors=_paths.goal_colors(width),
        )
        _break_lines(rec, f"{base}/goal_belief", clock, breaks)


def log_estimates(
    rec: rr.RecordingStream,
    run: str,
    clock: TimelineLookup,
    estimates: Sequence[tuple[int, DBNStateEstimate]],
) -> None:
    """Goal belief of each DBN estimate, and expected vs observed (Viterbi) goal states.

    The DBN's beliefs are points (one per estimate) named ``DBN g0``, ``DBN g1``, ... in
    the goal-state colours.

    Expected and observed goal states are series over the ``keyframe`` timeline (one row
    per keyframe of the decoded sequence), also bar charts of the latest assessment.
    """
    base = _paths.plots(run)
    belief = [(t, e) for t, e in estimates if e.goal_belief]
    if belief:
        kfs = [e.keyframe_index or 0 for _, e in belief]
        width = max(len(e.goal_belief) for _, e in belief)
        _multi(
            rec,
            f"{base}/dbn_goal_belief",
            clock.columns([t for t, _ in belief], keyframe=kfs),
            [e.goal_belief for _, e in belief],
            "DBN g",
            colors=_paths.goal_colors(width),
            points=True,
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
    *,
    label: str | None = None,
    color: tuple[int, ...] | None = None,
) -> None:
    """Goal features (the DBN's y) and the simulator's true task progress over time.

    The progress series is named after the run (``label``) in the run's ``color``, so a
    view of several demonstrations has a legend that tells them apart.
    """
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
        _style(rec, f"{base}/progress", [label or "true progress"], color)
        rec.send_columns(
            f"{base}/progress",
            indexes=clock.columns([t for t, _ in truth]),
            columns=rr.Scalars.columns(scalars=[g.progress for _, g in truth]),
        )
