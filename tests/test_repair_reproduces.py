"""The kflog rules reproduce, bit for bit, a repair run recorded before the refactor.

``tests/data/repair_558b771.json`` was written at commit 558b771 (before the shared
executor and the rule presets): a skill learned in simulation for open-box-2 (seed 3),
perturbed with the paper's offsets and repaired with each method for at most 8 episodes
per sub-goal. It holds the skill file and, per method, the result and every logged
rollout (sub-goal, updated state, parameters, return) and update (new mean, covariance,
weights). The run covers held flat episodes, a widened state and an upstream state.

BO-PI2's GP targets have been scaled by at least ``TARGET_SCALE_FLOOR`` return points
since (docs/algorithms.md §8); the recorded run standardised them plainly, so BO-PI2
replays it with the floor at 0.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from kflog.constants import Topic
from kflog.log import LogReader
from kflog.repair.session import improve
from kflog.sim.camera import CameraConfig
from kflog.sim.tasks import get_task
from kflog.skill import skill_from_json
from learners.policy_search import library_method, samplers

GOLDEN = json.loads((Path(__file__).parent / "data" / "repair_558b771.json").read_text())

#: Result fields renamed since the run was recorded (recorded name -> current name):
#: 558b771's ``success`` was the method's own assessment, now ``assessed_success``.
RENAMED = {"success": "assessed_success"}


def _logged(path: Path) -> tuple[list[dict], list[dict]]:
    reader = LogReader(path)
    rollouts = [dict(episode=m.message.episode, index=m.message.rollout_index,
                     subgoal=[m.message.subgoal.start_state, m.message.subgoal.end_state],
                     state=m.message.updated_state, parameters=list(m.message.parameters),
                     is_mean=m.message.is_mean_rollout,
                     normalised_return=m.message.normalised_return)
                for m in reader.messages(Topic.ROLLOUT)]
    updates = [dict(episode=m.message.episode, state=m.message.updated_state,
                    new_mean=list(m.message.new_mean),
                    new_covariance=[list(r) for r in m.message.new_covariance],
                    weights=list(m.message.weights))
               for m in reader.messages(Topic.POLICY_UPDATE)]
    return rollouts, updates


@pytest.mark.slow
@pytest.mark.parametrize("method", ["pi2-es-cov", "bo-pi2"])
def test_kflog_rules_reproduce_the_recorded_repair_run(tmp_path, method, monkeypatch):
    monkeypatch.setattr(samplers, "TARGET_SCALE_FLOOR", 0.0)
    g = GOLDEN
    skill = skill_from_json(g["skill"], source="repair_558b771.json")
    out = tmp_path / f"{method}.mcap"
    # the recorded run used the library defaults, before the method presets
    result = improve(skill, g["task"], dict(get_task(g["task"]).perturbations),
                     library_method(method), g["seed"], out=str(out),
                     camera=CameraConfig(*g["camera"]), max_episodes=g["max_episodes"],
                     show_progress=False)
    want = g["runs"][method]
    rollouts, updates = _logged(out)
    assert len(rollouts) == len(want["rollouts"])
    for got, exp in zip(rollouts, want["rollouts"], strict=True):
        assert got == exp
    assert len(updates) == len(want["updates"])
    for got, exp in zip(updates, want["updates"], strict=True):
        assert got == exp
    res = result.to_json()
    for key, value in want["result"].items():
        key = RENAMED.get(key, key)
        assert res[key] == value, key
    assert res["rules"] == "kflog"
    assert "rules=kflog" in LogReader(out).session.notes
    # the evaluation-only metrics (docs/algorithms.md §10.6) agree with the run
    per = res["task_success_per_episode"]
    assert per[-1] == res["task_success"]
    assert res["episodes_to_task_success"] == next((e for e, ok in enumerate(per) if ok), None)
    assert 0.0 <= res["initial_cumulative_return"] < res["cumulative_return"] <= 250.0


def _golden_repair(tmp_path: Path, rules: str):
    """The recorded repair's skill, re-run with PI2-ES-Cov's library settings for three
    episodes under the rule preset ``rules``: (skill, log path, ImproveResult)."""
    g = GOLDEN
    skill = skill_from_json(g["skill"], source="repair_558b771.json")
    out = tmp_path / f"{rules}.mcap"
    result = improve(skill, g["task"], dict(get_task(g["task"]).perturbations),
                     library_method("pi2-es-cov"), g["seed"], out=str(out),
                     camera=CameraConfig(*g["camera"]), max_episodes=3, rules=rules,
                     show_progress=False)
    return skill, out, result


@pytest.mark.slow
def test_the_paper_rules_run_the_same_repair_their_own_way(tmp_path):
    skill, out, result = _golden_repair(tmp_path, "paper")
    assert result.rules == "paper" and "rules=paper" in LogReader(out).session.notes
    rollouts, updates = _logged(out)
    kflog = GOLDEN["runs"]["pi2-es-cov"]
    # the same first execution and updated state, but the first episode's rollouts are
    # drawn from the state's emission covariance (the DBN's spread), not kflog's 4 cm ...
    assert result.initial_return == kflog["result"]["initial_return"]
    first = rollouts[:6]
    assert [r["state"] for r in first] == [r["state"] for r in kflog["rollouts"][:6]]
    cov = skill.action_covariances()[first[0]["state"]]
    std = max(np.sqrt(np.diag(cov)[:3]).max(), 0.005)  # floored at 5 mm (cov_floor)
    theirs = np.ptp([r["parameters"][:3] for r in first], axis=0)
    ours = np.ptp([r["parameters"][:3] for r in kflog["rollouts"][:6]], axis=0)
    assert theirs.max() < 8 * std < ours.max()
    # ... but every episode updates (kflog held episodes 4 and 6), and only s or e
    assert [u["episode"] for u in updates] == sorted({r["episode"] for r in rollouts})
    assert all(r["state"] in r["subgoal"] for r in rollouts)
    assert any(r["state"] not in r["subgoal"] for r in kflog["rollouts"])  # kflog: upstream


@pytest.mark.slow
def test_the_lean_rules_accept_a_passing_rollout_and_the_log_replays(tmp_path):
    # the recorded repair under the lean preset: every episode that accepts a rollout
    # runs fewer than K, its logged update puts all the weight on that rollout, and the
    # log still recomputes (reupdate) and replays exactly (replay --check)
    from kflog.app.cli import main
    from kflog.repair.reupdate import reupdate

    _, out, result = _golden_repair(tmp_path, "lean")
    assert result.rules == "lean" and len(result.rollouts_run) == result.episodes
    _, updates = _logged(out)
    accepted = [u for u in updates if u["weights"][-1] == 1.0 and sum(u["weights"]) == 1.0]
    k = result.rollouts_per_episode
    assert all(r <= k for r in result.rollouts_run)
    for u in accepted:  # an accepted update is the episode's last rollout, taken whole
        assert len(u["weights"]) == result.rollouts_run[u["episode"] - 1]
    assert all(c.mean_equal and c.covariance_equal for c in reupdate(out).checks)
    assert main(["replay", str(out), "--in-sim", "--all", "--check"]) == 0
