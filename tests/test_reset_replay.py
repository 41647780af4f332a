"""Repair without simulator snapshots: --reset replay and a plugged-in robot (--robot)."""

import json
from pathlib import Path

import pytest

from kflog.app.cli import main
from kflog.constants import Topic
from kflog.errors import InputError
from kflog.log import LogReader
from kflog.repair.session import improve
from kflog.robot import load_robot
from kflog.sim import learning_camera
from kflog.sim.tasks import get_task
from kflog.skill import save_skill, skill_from_json

GOLDEN = json.loads((Path(__file__).parent / "data" / "repair_558b771.json").read_text())


def _returns(path):
    return [(m.message.episode, m.message.rollout_index, m.message.normalised_return)
            for m in LogReader(path).messages(Topic.ROLLOUT)]


@pytest.mark.slow
def test_replay_resets_reach_the_rollout_windows_that_snapshots_restore(tmp_path):
    skill = skill_from_json(GOLDEN["skill"])
    perturb = dict(get_task(GOLDEN["task"]).perturbations)
    runs = {}
    for mode in ("snapshot", "replay"):
        out = tmp_path / f"{mode}.mcap"
        r = improve(skill, GOLDEN["task"], perturb, "pi2-es-cov", GOLDEN["seed"], out=str(out),
                    camera=learning_camera(), max_episodes=1, show_progress=False, reset=mode)
        assert r.reset == mode and f"reset={mode}" in LogReader(out).session.notes
        runs[mode] = (r, _returns(out))
    (snap, rs), (rep, rr) = runs["snapshot"], runs["replay"]
    assert snap.initial_return == rep.initial_return  # both start from a reset
    assert [x[:2] for x in rs[:7]] == [x[:2] for x in rr[:7]]
    # episode 1 draws the same thetas around the same mean in both modes; its rollouts
    # start from a re-executed prefix instead of a restored snapshot, which reaches the
    # same state up to the simulator's contact and controller state and a new start
    # jitter: the returns agree to within 2 of 250 (later episodes diverge)
    first = [(a[2], b[2]) for a, b in zip(rs, rr, strict=False) if a[0] == 1]
    assert len(first) == 7 and max(abs(a - b) for a, b in first) < 2.0


@pytest.mark.slow
def test_a_plugged_in_robot_without_snapshots_repairs_with_replay(tmp_path, capsys):
    skill = skill_from_json(GOLDEN["skill"])
    save_skill(tmp_path / "skill.json", skill)
    args = ["improve", str(tmp_path / "skill.json"), "--task", GOLDEN["task"],
            "--robot", "scene_reset_robot:ResetOnlyPanda", "--max-episodes", "1",
            "--rollouts", "2",  # the plumbing is checked here, not the repair
            "--method", "pi2-es-cov", "--seed", str(GOLDEN["seed"]), "--json",
            "--perturb", "paper"]
    assert main([*args, "--reset", "snapshot", "--out", str(tmp_path / "snap.mcap")]) == 1
    assert "use --reset replay" in capsys.readouterr().err
    assert not (tmp_path / "snap.mcap").exists()  # refused before anything was written
    assert main([*args, "--out", str(tmp_path / "r.mcap")]) == 0  # replay: the default
    result = json.loads(capsys.readouterr().out)
    assert result["robot"] == "reset_only_panda" and result["reset"] == "replay"
    session = LogReader(tmp_path / "r.mcap").session
    assert session.robot == "reset_only_panda" and "runner=kflog.repair.RobotRunner" in \
        session.notes
    assert result["episodes"] >= 1


def test_load_robot_explains_what_is_wrong():
    with pytest.raises(InputError, match="MODULE:CLASS"):
        load_robot("scene_reset_robot", "close-box-1")
    with pytest.raises(InputError, match="cannot import module 'no_such_module'"):
        load_robot("no_such_module:Robot", "close-box-1")
    with pytest.raises(InputError, match="has no 'Missing'"):
        load_robot("scene_reset_robot:Missing", "close-box-1")
    with pytest.raises(InputError, match="missing ee_pose, object_cloud, reset"):
        load_robot("scene_reset_robot:NotARobot", "close-box-1")


@pytest.mark.slow
def test_every_execution_on_a_resettable_robot_starts_with_a_reset():
    from scene_reset_robot import ResetOnlyPanda

    skill = skill_from_json(GOLDEN["skill"])
    robot = ResetOnlyPanda(task=GOLDEN["task"])
    try:
        r = improve(skill, GOLDEN["task"], dict(get_task(GOLDEN["task"]).perturbations),
                    "pi2-es-cov", GOLDEN["seed"], max_episodes=1,
                    settings={"rollouts_per_episode": 2},  # K=2 counts as well as 6
                    show_progress=False, reset="replay", robot=robot)
        k = int(r.settings.get("rollouts_per_episode", 6))
        assert k == 2
        assert robot.resets == 1 + r.episodes * (k + 1)  # the first, then K rollouts + mean
        assert r.robot == "reset_only_panda" and r.reset == "replay"
    finally:
        robot.close()
