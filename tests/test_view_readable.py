"""The views are readable: distinct colours and names per series, episode 0 in comparisons,
lines broken between rollouts, few 3D labels, events at their levels, bounded return plots.

The repair logs are real (``kflog.repair.session.improve`` on a skill learned from three small
demonstrations), logged to an in-memory recording and read back.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kflog.constants import Topic
from kflog.log import LogReader
from replay.blueprint import Layout, build_blueprint, choose_layout, short_names
from replay.rrd_read import read_rrd
from replay.view import log_files, new_stream
from schemas import StepReward


@pytest.fixture(scope="module")
def logs(small_repairs) -> dict[str, Path]:
    """Three close-box-1 demonstrations at 40 x 30 and the repairs of the skill learned
    from them by each method (one episode of two rollouts): ``small_repairs`` of
    conftest.py, made once per run."""
    return {k: small_repairs[k] for k in ("demos", "bo-pi2", "pi2-es-cov")}


def view(paths: list[Path], tmp_path: Path) -> tuple[list, dict]:
    """Log ``paths`` to an in-memory recording; return (viewed logs, entities read back)."""
    rec = new_stream()
    memory = rec.memory_recording()
    viewed = log_files(rec, paths)
    rec.flush()
    rrd = tmp_path / "view.rrd"
    rrd.write_bytes(memory.drain_as_bytes())
    return viewed, read_rrd(rrd)


@pytest.fixture(scope="module")
def comparison(logs, tmp_path_factory) -> tuple[list, dict]:
    return view([logs["bo-pi2"], logs["pi2-es-cov"]], tmp_path_factory.mktemp("cmp"))


def _static(rrd: dict, entity: str, component: str):
    return rrd[entity].static.get(component)


def test_comparison_returns_start_at_episode_0_with_the_perturbed_return(logs, comparison):
    viewed, rrd = comparison
    assert choose_layout([v.summary for v in viewed]) is Layout.COMPARISON
    for v, method in zip(viewed, ("bo-pi2", "pi2-es-cov"), strict=True):
        steps = [m for m in LogReader(logs[method]).messages(Topic.STEP_REWARD)
                 if m.message.episode == 0]
        assert steps, "the initial execution logs its steps as episode 0"
        expected = 250.0 * steps[-1].message.reward
        series = rrd[f"/returns/{v.summary.run}/episode"].series("Scalars:scalars", "episode")
        episodes = [e for e, _ in series]
        assert episodes[0] == 0 and episodes == sorted(episodes) and len(series) >= 2
        assert series[0][1][0] == pytest.approx(expected)
        summaries = [m.message for m in LogReader(logs[method]).messages(Topic.EPISODE_SUMMARY)]
        assert [e for e in episodes[1:]] == [s.episode for s in summaries]


def test_every_return_series_has_its_own_colour_and_a_readable_name(comparison):
    viewed, rrd = comparison
    colours, names = [], []
    for v in viewed:
        base = f"/returns/{v.summary.run}"
        for leaf, kind in (("rollout", "SeriesPoints"), ("episode", "SeriesLines"),
                           ("gp_prediction", "SeriesPoints")):
            if f"{base}/{leaf}" not in rrd:
                assert leaf == "gp_prediction" and v.summary.method != "bo-pi2"
                continue
            colours += _static(rrd, f"{base}/{leaf}", f"{kind}:colors")
            names += _static(rrd, f"{base}/{leaf}", f"{kind}:names")
    assert len(colours) >= 5  # 3 series of BO-PI2, 2 of PI2-ES-Cov
    assert len(set(colours)) == len(colours), "two return series share a colour"
    assert len(set(names)) == len(names)
    assert all("/" not in n and n.split()[0] in ("bo-pi2", "pi2-es-cov") for n in names)


def test_belief_series_are_named_and_coloured_per_goal_state(comparison):
    viewed, rrd = comparison
    run = viewed[0].summary.run
    for leaf, kind, prefix in (("goal_belief", "SeriesLines", "online g"),
                               ("dbn_goal_belief", "SeriesPoints", "DBN g")):
        entity = f"/{run}/plots/{leaf}"
        names = _static(rrd, entity, f"{kind}:names")
        colours = _static(rrd, entity, f"{kind}:colors")
        assert names == [f"{prefix}{i}" for i in range(len(names))] and len(names) == 3
        assert len(set(colours)) == len(colours) == len(names)
    # no legend anywhere shows an entity path
    for entity, rows in rrd.items():
        for key in ("SeriesLines:names", "SeriesPoints:names"):
            for n in rows.static.get(key) or []:
                assert "/" not in n, f"{entity}: legend name {n!r}"


def test_goal_belief_lines_break_between_executions(logs, comparison):
    viewed, rrd = comparison
    run = viewed[0].summary.run
    steps = [(m.log_time_ns, m.message) for m in LogReader(logs["bo-pi2"]).messages(
        Topic.STEP_REWARD)]
    starts = sorted(t for t, s in steps if isinstance(s, StepReward) and s.step == 0)
    assert len(starts) >= 3  # initial execution, two rollouts, the episode's mean skill
    rows = rrd[f"/{run}/plots/goal_belief"].rows
    clears = sorted(r["sim_time"] for r in rows if r.get("Clear:is_recursive") is not None)
    values = sorted(r["sim_time"] for r in rows if r.get("Scalars:scalars") is not None)
    assert clears == [t - 1 for t in starts]
    # every gap between executions holds a clear: no line joins two of them
    for a, b in zip(starts, starts[1:], strict=False):
        before = max(v for v in values if v < b)
        assert before < b - 1 < b and a <= before


def _visible_labels(rrd: dict, prefix: str, episode: int) -> list[str]:
    """Labels Rerun draws at the end of ``episode`` under ``prefix``: each entity's latest
    row up to then (an empty row or a clear shows nothing), unless ``show_labels`` is off."""
    shown = []
    for entity, rows in rrd.items():
        if not entity.startswith(prefix):
            continue
        for arch, data in (("Points3D", "positions"), ("Ellipsoids3D", "centers")):
            key = f"{arch}:labels"
            upto = [r for r in rows.rows if r.get("episode", 0) <= episode
                    and (r.get(f"{arch}:{data}") is not None or "Clear:is_recursive" in r)]
            if upto:
                last = max(upto, key=lambda r: (r.get("episode", 0), r.get("sim_time", 0)))
                labels, flag = last.get(key), last.get(f"{arch}:show_labels")
            else:
                labels, flag = rows.static.get(key), None
            if flag is None:
                flag = rows.static.get(f"{arch}:show_labels")
            if labels and flag != [False]:
                shown += [lab for lab in labels if lab]
    return shown


def test_each_3d_view_draws_few_labels(comparison):
    viewed, rrd = comparison
    for v in viewed:
        last = max(r.get("episode", 0) for r in rrd[f"/returns/{v.summary.run}/episode"].rows)
        labels = _visible_labels(rrd, f"/{v.summary.run}/world", last)
        n_keyframes = len({lab for lab in labels if lab.startswith("kf ")})
        assert n_keyframes == 5  # the mean skill's trajectory labels each keyframe once
        assert len(labels) == len(set(labels)), labels
        assert len(labels) <= n_keyframes + 4, labels  # + failed states, the update
        assert all(len(lab) <= 16 for lab in labels), labels


def test_events_have_levels_by_kind(comparison):
    viewed, rrd = comparison
    rows = rrd[f"/{viewed[0].summary.run}/events"].rows
    by_level: dict[str, list[str]] = {}
    for r in rows:
        by_level.setdefault(r["TextLog:level"][0], []).append(r["TextLog:text"][0])
    assert "DEBUG" not in by_level
    assert any("FAILED" in t for t in by_level["WARN"])  # the perturbation's failure
    assert any(t.startswith("session:") for t in by_level["INFO"])
    assert all("FAILED" not in t for t in by_level["INFO"])


def test_several_demonstrations_get_readable_tabs_and_a_legend(logs, tmp_path):
    viewed, rrd = view(logs["demos"], tmp_path)
    labels = [v.summary.label for v in viewed]
    assert short_names(labels) == ["d00", "d01", "d02"]
    progress = [rrd[f"/{v.summary.run}/plots/progress"].static for v in viewed]
    assert [p["SeriesLines:names"] for p in progress] == [[lab] for lab in labels]
    colours = [tuple(p["SeriesLines:colors"]) for p in progress]
    assert len(set(colours)) == len(colours)
    bp = build_blueprint([v.summary for v in viewed])
    assert bp is not None
    assert short_names(["bo-pi2", "pi2-es-cov"]) == ["bo-pi2", "pi2-es-cov"]
    assert short_names(["a_run", "a_run"]) == ["a_run", "a_run"]


def _runs(curves: list[list[float]], method: str, start: float) -> list[dict]:
    return [{"task": "close-box-1", "method": method, "returns_per_episode": c,
             "initial_return": start} for c in curves]


def test_return_plot_band_stays_in_range_and_episodes_are_integers():
    import matplotlib.pyplot as plt

    from kflog.app.experiment.report import returns_figure

    # returns near the top with a large spread: mean + std would pass 250
    runs = _runs([[250.0, 250.0], [60.0, 250.0], [250.0]], "bo-pi2", 2.0)
    runs += _runs([[10.0, 120.0, 250.0], [5.0]], "pi2-es-cov", 1.6)
    fig = returns_figure(runs, ["close-box-1"])
    try:
        ax = fig.axes[0]
        bands = [c for c in ax.collections if c.get_paths()]
        assert len(bands) == 2
        for band in bands:
            ys = np.concatenate([p.vertices[:, 1] for p in band.get_paths()])
            assert ys.min() >= 0.0 and ys.max() <= 250.0
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        x = lines["bo-pi2"].get_xdata()
        assert x[0] == 0 and lines["bo-pi2"].get_ydata()[0] == pytest.approx(2.0)
        ticks = ax.get_xticks()
        lo, hi = ax.get_xlim()
        shown = [t for t in ticks if lo <= t <= hi]
        assert shown and all(float(t).is_integer() for t in shown)
        colours = [band.get_facecolor()[0][:3] for band in bands]
        assert [tuple(c) for c in colours] != [tuple(colours[0])] * 2
    finally:
        plt.close(fig)
