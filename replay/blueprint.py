"""The viewer layout as data: a pure function from what was logged to a Rerun blueprint.

Three layouts, chosen from the runs' content:

* **demonstration / learn** (no rollouts): the 3D scene (cloud, end-effector path,
  keyframe frames, DBN emissions) beside goal features, true progress and the text log;
  timeline ``sim_time``.
* **repair** (one run with rollouts): the 3D scene (plus failed states, rollout
  candidates, chosen mean) beside returns, goal belief, expected vs observed goal states
  and the text log; timeline ``sim_time``.
* **comparison** (several runs with rollouts): returns of every run on one plot (rollout
  returns as points, mean-skill return per episode as a line), one 3D view per run, the
  text logs; timeline ``episode``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from enum import StrEnum

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from replay import _paths
from replay._paths import Timeline
from replay.log_to_rerun import RunSummary
from schemas import DBNStateEstimate, EndEffectorPose, GoalFeatures, ObjectGroundTruth, Rollout


class Layout(StrEnum):
    """The three layouts of :func:`build_blueprint`."""

    DEMONSTRATION = "demonstration"
    REPAIR = "repair"
    COMPARISON = "comparison"


def choose_layout(runs: Sequence[RunSummary]) -> Layout:
    """Comparison for >= 2 runs with rollouts, repair for one, demonstration otherwise."""
    with_rollouts = sum(r.has(Rollout) for r in runs)
    if with_rollouts >= 2:
        return Layout.COMPARISON
    return Layout.REPAIR if with_rollouts == 1 else Layout.DEMONSTRATION


def _eye(run: RunSummary) -> rrb.EyeControls3D | None:
    """A camera in front of, to the side of and above the content, looking at its centre."""
    if run.bounds is None:
        return None
    lo, hi = np.asarray(run.bounds[0]), np.asarray(run.bounds[1])
    centre = 0.5 * (lo + hi)
    radius = max(float(np.linalg.norm(hi - lo)), 0.3)
    if run.arm is not None:  # back off until the whole arm is in view too
        far = max(float(np.linalg.norm(np.asarray(p) - centre)) for p in run.arm)
        radius = max(radius, 1.2 * far)
    position = centre + radius * np.array([0.75, -0.9, 0.55])
    return rrb.EyeControls3D(
        position=position.tolist(), look_target=centre.tolist(), eye_up=[0.0, 0.0, 1.0]
    )


def short_names(labels: Sequence[str]) -> list[str]:
    """Labels without the part every one of them shares (prefix and suffix), for tabs.

    Demonstration logs of one recording differ only in their number, so their tabs would
    all read ``3D: close-box-1_expert_s0_d…``; a lone label, or labels that would become
    empty, are kept whole.

    >>> short_names(["close-box-1_expert_s0_d00", "close-box-1_expert_s0_d01"])
    ['d00', 'd01']
    >>> short_names(["bo-pi2", "pi2-es-cov"])
    ['bo-pi2', 'pi2-es-cov']
    >>> short_names(["demo"])
    ['demo']
    """
    if len(labels) < 2:
        return list(labels)
    prefix = os.path.commonprefix(list(labels))
    suffix = os.path.commonprefix([s[::-1] for s in labels])[::-1]
    # cut at a separator, so "d00"/"d01" keep their letter
    cut = max((prefix.rfind(c) for c in "_-. "), default=-1) + 1
    out = []
    for s in labels:
        core = s[cut : len(s) - len(suffix)] if suffix and len(s) - len(suffix) > cut else s[cut:]
        out.append(core.strip("_-. ") or s)
    return out if len(set(out)) == len(out) else list(labels)


def _scene(run: RunSummary, name: str | None = None) -> rrb.Spatial3DView:
    """The run's 3D scene in the object frame (where keyframes and emissions live)."""
    return rrb.Spatial3DView(
        origin=run.object_entity,
        # the camera's frustum and colour image, not its depth back-projected as points
        contents=[f"{_paths.world(run.run)}/**", *run.models,
                  *[f"- {c}/depth" for c in run.cameras]],
        name=f"3D: {name or run.label}",
        eye_controls=_eye(run),
    )


def _scenes(runs: Sequence[RunSummary]) -> rrb.Container | rrb.View:
    names = short_names([r.label for r in runs])
    views = [_scene(r, n) for r, n in zip(runs, names, strict=True)]
    return views[0] if len(views) == 1 else rrb.Tabs(*views, name="3D")


def _text(runs: Sequence[RunSummary]) -> rrb.TextLogView:
    return rrb.TextLogView(
        origin="/", contents=[f"{_paths.events(r.run)}/**" for r in runs], name="Events"
    )


def _plot(name: str, contents: list[str]) -> rrb.TimeSeriesView:
    """A time series over the whole log (not a window following the time cursor)."""
    whole = rr.TimeRange(start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.infinite())
    return rrb.TimeSeriesView(
        origin="/",
        contents=contents,
        name=name,
        plot_legend=rrb.PlotLegend(visible=True),
        axis_x=rrb.TimeAxis(view_range=whole),
    )


def _demonstration(runs: Sequence[RunSummary]) -> rrb.Container:
    """3D scene beside the plots this content supports (a learn log has no stream)."""
    p = [_paths.plots(r.run) for r in runs]
    side: list[rrb.View] = []
    if any(r.has(GoalFeatures) for r in runs):
        side.append(_plot("Goal features y", [f"{x}/goal_features/**" for x in p]))
    elif any(r.has(EndEffectorPose) for r in runs):
        side.append(
            _plot("End-effector position (m, object frame)", [f"{x}/ee_position" for x in p])
        )
    if any(r.has(ObjectGroundTruth) for r in runs):
        side.append(_plot("True progress", [f"{x}/progress" for x in p]))
    cameras = [c for r in runs for c in r.cameras]
    if cameras:  # the first run's camera: colour and depth images, one tab each
        side.insert(0, rrb.Tabs(
            rrb.Spatial2DView(origin=cameras[0], contents=[f"{cameras[0]}/rgb"],
                              name="Camera RGB"),
            rrb.Spatial2DView(origin=cameras[0], contents=[f"{cameras[0]}/depth"],
                              name="Camera depth"),
            name="Camera"))
    if any(r.has(DBNStateEstimate) for r in runs):
        side.append(_bars(runs[0]))
    side.append(_text(runs))
    return rrb.Horizontal(_scenes(runs), rrb.Vertical(*side), column_shares=[3, 2])


def _bars(run: RunSummary) -> rrb.BarChartView:
    """Bar charts have no series names (their legend would show entity paths), so the
    title says which colour is which and the legend is hidden."""
    return rrb.BarChartView(
        origin=f"{_paths.plots(run.run)}/goal_state_bars",
        name="Expected (green) vs observed (red) goal state",
        plot_legend=rrb.PlotLegend(visible=False),
    )


def _repair(run: RunSummary, runs: Sequence[RunSummary]) -> rrb.Container:
    p = _paths.plots(run.run)
    side = rrb.Vertical(
        _plot("Return per rollout (points) and per episode (line)", [f"/returns/{run.run}/**"]),
        _plot("Goal belief while executing", [f"{p}/goal_belief", f"{p}/dbn_goal_belief"]),
        _bars(run),
        _text(runs),
        row_shares=[3, 3, 2, 2],  # the belief plot's legend holds two series per goal state
    )
    return rrb.Horizontal(_scenes(runs), side, column_shares=[3, 2])


def _comparison(runs: Sequence[RunSummary]) -> rrb.Container:
    rollouts = [r for r in runs if r.has(Rollout)]
    top = rrb.Horizontal(
        _plot("Return per episode (mean skill)", [f"/returns/{r.run}/episode" for r in rollouts]),
        _plot("Return per rollout", [f"/returns/{r.run}/rollout" for r in rollouts]),
    )
    scenes: rrb.Container = rrb.Horizontal(*[_scene(r) for r in rollouts[:3]], name="Repairs")
    others = [r for r in runs if not r.has(Rollout)] + rollouts[3:]
    if others:  # demonstrations, learn logs, more repair runs: one tab each
        scenes = rrb.Tabs(scenes, *[_scene(r) for r in others], name="3D")
    return rrb.Vertical(top, scenes, _text(runs), row_shares=[3, 3, 1])


def _foreign(topics: Sequence[str]) -> rrb.Container:
    """Rerun's own decoding of foreign channels, beside the list of what kflog skipped."""
    return rrb.Horizontal(
        rrb.Spatial3DView(origin="/", contents=[f"{t}/**" for t in topics], name="3D: foreign"),
        rrb.TextDocumentView(origin=_paths.FOREIGN, name="Channels kflog could not decode"),
        column_shares=[3, 2],
    )


def build_blueprint(
    runs: Sequence[RunSummary], *, foreign_topics: Sequence[str] = ()
) -> rrb.Blueprint:
    """Return the blueprint for the logged runs (pure: depends only on the arguments).

    Parameters
    ----------
    runs : sequence of RunSummary
        What :func:`replay.log_to_rerun.log_session` logged, one per log file.
    foreign_topics : sequence of str
        Topics of channels kflog could not decode; when given, a tab shows what Rerun's
        MCAP importer made of them and the list of channels.

    Returns
    -------
    rrb.Blueprint
        Side panels collapsed; the time panel on the layout's timeline, following the
        newest data.
    """
    if not runs:
        raise ValueError("build_blueprint needs at least one run (got none)")
    layout = choose_layout(runs)
    if layout is Layout.COMPARISON:
        body, timeline = _comparison(runs), Timeline.EPISODE
    elif layout is Layout.REPAIR:
        main = next(r for r in runs if r.has(Rollout))
        body, timeline = _repair(main, runs), Timeline.SIM_TIME
    else:
        body, timeline = _demonstration(runs), Timeline.SIM_TIME
    if foreign_topics:
        shown = [r for r in runs if sum(r.counts.values()) > r.counts.get("SessionInfo", 0)]
        body = (
            rrb.Tabs(_foreign(foreign_topics), name="Logs")
            if not shown
            else rrb.Tabs(body, _foreign(foreign_topics), name="Logs")
        )
    return rrb.Blueprint(
        body,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=str(timeline), play_state="following"),
        collapse_panels=False,
    )
