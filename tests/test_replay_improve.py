"""A real `kflog.repair.session` log (learned in simulation, perturbed, repaired) in the viewer
and re-executed rollout by rollout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kflog.app.cli import main
from kflog.log import LogReader
from replay.rrd_read import read_rrd
from replay.view import log_files, new_stream
from schemas import (
    EpisodeSummary,
    RobotExecution,
    Rollout,
    SessionInfo,
    StepReward,
    SubgoalFailure,
)

TASK = "close-box-1"


@pytest.fixture(scope="module")
def improve_log(tmp_path_factory, sim_skill) -> tuple[Path, list]:
    from kflog.repair.session import improve
    from kflog.sim.camera import learning_camera
    from kflog.sim.teachers import PAPER_PERTURBATIONS

    path = tmp_path_factory.mktemp("improve") / "bo_pi2.mcap"
    cam = learning_camera(noise_std=0.0)  # the noise-free camera this log was made with
    skill = sim_skill(TASK, seed=0, n_demos=4, camera=cam)  # learned once (conftest)
    improve(
        skill,
        TASK,
        dict(PAPER_PERTURBATIONS[TASK]),
        "bo-pi2",
        seed=0,
        out=str(path),
        camera=cam,
        settings={"rollouts_per_episode": 3}, max_episodes=2,
        show_progress=False,
    )
    return path, [m.message for m in LogReader(path).messages()]


def test_view_of_a_real_improve_log(improve_log, tmp_path):
    path, messages = improve_log
    rec = new_stream()
    rec.save(tmp_path / "v.rrd")
    (viewed,) = log_files(rec, [path])
    rec.flush()
    rec.disconnect()
    rrd, s = read_rrd(tmp_path / "v.rrd"), viewed.summary
    assert s.kind == "improve" and s.method == "bo-pi2" and s.unreadable_snapshots == 0
    rollouts = [m for m in messages if isinstance(m, Rollout)]
    got = rrd[f"/returns/{s.run}/rollout"].series("Scalars:scalars", "rollout")
    np.testing.assert_allclose([v[0] for _, v in got], [r.normalised_return for r in rollouts])
    gp = rrd[f"/returns/{s.run}/gp_prediction"].series("Scalars:scalars", "rollout")
    assert [(k, v[0]) for k, v in gp] == [
        (k, r.gp_mean) for k, r in enumerate(rollouts) if r.gp_mean is not None
    ]
    summaries = [m for m in messages if isinstance(m, EpisodeSummary)]
    got = rrd[f"/returns/{s.run}/episode"].series("Scalars:scalars", "episode")
    # episode 0 is the perturbed skill: the initial execution's normalised return
    first = [m for m in messages if isinstance(m, StepReward) and m.episode == 0][-1]
    assert [e for e, _ in got] == [0] + [e.episode for e in summaries]
    np.testing.assert_allclose(
        [v[0] for _, v in got], [250.0 * first.reward] + [e.mean_return for e in summaries]
    )
    failed = {}
    for f in (m for m in messages if isinstance(m, SubgoalFailure)):
        failed.setdefault(f.episode, set()).update({f.subgoal.start_state, f.subgoal.end_state})
    rows = rrd[f"{s.object_entity}/dbn/failed_states"].series("Points3D:class_ids", "episode")
    assert {e: set(ids) for e, ids in rows} == failed
    n_states = len(rrd[f"{s.object_entity}/dbn/action_emissions"].rows[0]["Ellipsoids3D:centers"])
    assert n_states >= 5
    assert f"{s.object_entity}/trajectory/path" in rrd


def test_view_shows_the_ucb_candidates_and_the_chosen_one(improve_log, tmp_path):
    from kflog.app.cli import main

    path, messages = improve_log
    out = tmp_path / "ucb.rrd"
    assert main(["view", str(path), "--out", str(out)]) == 0
    rrd = read_rrd(out)
    base = "/bo_pi2/world/object/policy/ucb"
    rollouts = sorted((m for m in messages if isinstance(m, Rollout)),
                      key=lambda r: r.start_time_ns)
    scored = {k: r for k, r in enumerate(rollouts) if r.candidate_positions is not None}
    # every rollout was chosen by UCB but the mean-skill ones and the first of each
    # (sub-goal, state), whose GP had no data yet
    searched = [r for r in rollouts if not r.is_mean_rollout]
    groups = {(r.subgoal.start_state, r.subgoal.end_state, r.updated_state) for r in searched}
    assert len(scored) == len(searched) - len(groups) > 0
    for r in scored.values():
        xyz = r.candidate_positions.to_array()
        assert xyz.shape == (64, 3) and len(r.candidate_scores) == 64
        np.testing.assert_array_equal(xyz[np.argmax(r.candidate_scores)], r.parameters[:3])
    cands = dict(rrd[f"{base}/candidates"].series("Points3D:positions", "rollout"))
    chosen = dict(rrd[f"{base}/chosen"].series("Points3D:positions", "rollout"))
    assert sorted(k for k, v in cands.items() if v) == sorted(scored)
    for k, r in scored.items():
        np.testing.assert_allclose(cands[k], r.candidate_positions.to_array(), atol=1e-6)
        np.testing.assert_allclose(chosen[k], [r.parameters[:3]], atol=1e-6)
    # rollouts without candidates clear the view
    assert all(cands[k] == [] and chosen[k] == [] for k in range(len(rollouts)) if k not in scored)


def test_every_execution_replays_exactly_as_the_repair_ran_it(improve_log, tmp_path, capsys):
    path, messages = improve_log
    executions = [m for m in messages if isinstance(m, RobotExecution)]
    assert any(e.is_mean for e in executions)
    assert any(not e.is_mean and e.commanded.rows > 1 for e in executions), \
        "the run must have a multi-pose rollout (a start-state update)"
    assert main(["replay", str(path), "--in-sim", "--all", "--json", "--check"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["matches"] is True
    rows = report["rollouts"]
    assert [(r["episode"], r["rollout"]) for r in rows] == [
        (e.episode, e.rollout_index) for e in executions]
    for r in rows:  # snapshot resets: the replay equals the log
        assert r["max_deviation_mm"] <= 0.01, r
        assert abs(r["logged_return"] - r["replayed_return"]) <= 1e-6, r
        assert abs(r["logged_progress"] - r["replayed_progress"]) <= 0.005, r
        assert r["matches"] is True
    assert set(rows[0]) >= {"episode", "rollout", "max_deviation_mm", "logged_return",
                            "replayed_return", "logged_progress", "replayed_progress",
                            "matches"}
    # one multi-pose rollout alone, saved for the viewer
    multi = next(e for e in executions if not e.is_mean and e.commanded.rows > 1)
    rrd = tmp_path / "one.rrd"
    assert main(["replay", str(path), "--in-sim", "--episode", str(multi.episode),
                 "--rollout", str(multi.rollout_index), "--check", "--out", str(rrd)]) == 0
    assert "1 executions replayed: 1 match the log" in capsys.readouterr().out
    assert rrd.stat().st_size > 0


def test_check_exits_3_when_the_log_differs_from_the_replay(improve_log, tmp_path, capsys):
    # the same log with one execution's logged return changed by 1e-3
    from kflog.log import LogWriter

    path, _ = improve_log
    reader = LogReader(path)
    tampered = tmp_path / "tampered.mcap"
    target = None
    with LogWriter(tampered, session=reader.session) as w:
        for m in reader.messages():
            msg = m.message
            if isinstance(msg, SessionInfo):
                continue
            if isinstance(msg, RobotExecution) and target is None and not msg.is_mean:
                target = (msg.episode, msg.rollout_index)
                msg = msg.model_copy(update={"normalised_return": msg.normalised_return + 1e-3})
            w.write(m.topic, msg, m.log_time_ns)
    assert target is not None
    code = main(["replay", str(tampered), "--in-sim", "--episode", str(target[0]),
                 "--rollout", str(target[1]), "--check"])
    assert code == 3
    assert "DIFFERS" in capsys.readouterr().out


def test_a_repair_with_replay_resets_replays_exactly_too(tmp_path):
    # replay resets draw a new start state each time (a person putting the lid back), and
    # every capture draws depth noise; the log records each reset's seed and snapshots
    # carry the noise generator, so the replay reproduces every one of them
    from kflog.record import learn_sim_skill
    from kflog.repair import improve
    from kflog.sim.camera import CameraConfig
    from kflog.sim.teachers import PAPER_PERTURBATIONS
    from replay.repair_replay import replay_repair

    cam = CameraConfig(width=32, height=24, noise_std=0.0015)  # Kinect-like depth noise
    path = tmp_path / "replay_resets.mcap"
    improve(learn_sim_skill(TASK, seed=2, n_demos=3, camera=cam), TASK,
            dict(PAPER_PERTURBATIONS[TASK]), "pi2-es-cov", seed=2, out=str(path), camera=cam,
            settings={"rollouts_per_episode": 2}, max_episodes=1, reset="replay",
            show_progress=False)
    executions = [m.message for m in LogReader(path).messages("/repair/execution")]
    seeds = [e.reset_seed for e in executions]
    assert seeds[0] == 2 and len(set(seeds)) == len(seeds)  # every reset its own start
    checks = replay_repair(LogReader(path))
    assert len(checks) == len(executions) >= 4
    assert all(c.matches and c.max_deviation_mm <= 0.01 for c in checks), [
        c.format() for c in checks]


def test_rollout_paths_are_coloured_by_return_and_the_arm_moves(improve_log, tmp_path):
    from replay._clock import rollout_start, shown_return
    from replay._paths import ramp

    path, messages = improve_log
    rec = new_stream()
    rec.save(tmp_path / "v.rrd")
    (viewed,) = log_files(rec, [path])
    rec.flush()
    rec.disconnect()
    rrd, s = read_rrd(tmp_path / "v.rrd"), viewed.summary
    r = LogReader(path)
    rollouts = sorted(((m.log_time_ns, m.message) for m in r.messages("/policy/rollout")),
                      key=lambda p: rollout_start(*p))
    starts = [rollout_start(*p) for p in rollouts]
    rows = rrd[f"{s.object_entity}/ee_path"].series("LineStrips3D:colors", "sim_time")
    coloured = 0
    for t, colors in rows:
        k = int(np.searchsorted(starts, t, side="right")) - 1
        if k < 0:
            continue  # the initial execution, before any rollout
        want = ramp(np.array([shown_return(rollouts[k][1]) / 250.0]))[0]
        got = np.asarray(colors[0], dtype=np.uint32)
        assert got == (int(want[0]) << 24 | int(want[1]) << 16 | int(want[2]) << 8 | int(want[3]))
        coloured += 1
    assert coloured >= len(rollouts) - 1 and len({c[0] for _, c in rows}) >= 2
    # the arm is drawn and moves with every execution's joint states
    joints = list(r.messages("/robot/joint_states"))
    assert len(joints) == r.topics["/robot/ee_pose"].count
    moved = rrd[f"/{s.run}/urdf/panda/joints/panda_joint4"].rows
    assert len(moved) == len(joints)
