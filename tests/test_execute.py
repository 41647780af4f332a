"""Skills learned from 6 recorded expert demonstrations, executed in simulation.

The recordings and skills (``learned_skill`` in conftest.py: ``record_demonstrations`` with
6 expert demonstrations at 80 x 60 and ``learn_skill_from_logs`` with
``random_state=seed``) are made once per test run and shared with the other tests that
learn the same task and seed.
"""

import json

import numpy as np
import pytest

from kflog.app.cli import main
from kflog.constants import Topic
from kflog.execution.execute import execute_skill
from kflog.log import LogReader
from kflog.sim.teachers import PAPER_PERTURBATIONS
from kflog.skill import load_skill

pytestmark = pytest.mark.slow

TASKS = ["close-box-1", "close-box-2", "open-box-2", "open-drawer"]


@pytest.mark.parametrize("task", TASKS)
def test_learned_skill_succeeds_and_perturbed_one_fails(task, tmp_path, learned_skill):
    _, skill_path = learned_skill(task, 0)
    skill = load_skill(skill_path)
    ok = execute_skill(skill, seed=0, log_path=tmp_path / "exec.mcap")
    assert ok.task_success, f"{task}: learned skill reached progress {ok.progress:.2f} only"
    assert ok.assessment.success  # every expected goal state observed
    assert (ok.goal_progress >= ok.progress_floor).all()  # and its progress reached
    reader = LogReader(tmp_path / "exec.mcap")
    assert reader.session.kind == "execute"
    assert reader.topics[Topic.KEYFRAME].count == len(ok.poses)
    bad = execute_skill(skill, seed=0, perturbations=dict(PAPER_PERTURBATIONS[task]))
    assert not bad.task_success
    assert bad.assessment.failed_keyframes  # the assessment notices what went wrong


def test_cli_execute_exit_codes(capsys, learned_skill):
    _, skill_path = learned_skill("close-box-1", 1)
    assert main(["execute", str(skill_path)]) == 0
    assert "success: True" in capsys.readouterr().out
    assert main(["execute", str(skill_path), "--perturb", "paper"]) == 3
    out = capsys.readouterr().out
    assert "sub-goal not reached" in out and "progress  (needed)" in out
    assert main(["execute", str(skill_path), "--task", "open-drawer"]) == 1
    assert "learned for 'close-box-1'" in capsys.readouterr().err


def test_a_learned_skill_that_fails_is_judged_failed(learned_skill):
    # close-box-2's behind-lid keyframe 6 cm higher (its fingertips 2 cm below the lid's
    # edge, the scripted pose until the fix): the hand catches on the edge, the arm stops
    # short of the pull-over and press poses, and the retreat, starting from where the arm
    # stopped, leaves the lid about half shut; the sub-goal assessment sees it without
    # the ground truth (docs/algorithms.md §10.1)
    _, skill_path = learned_skill("close-box-2", 0)
    r = execute_skill(load_skill(skill_path), seed=0,
                      perturbations={1: np.array([0.0, 0.0, 0.06])})
    assert not r.task_success and r.progress < 0.9
    assert not r.assessment.success and r.assessment.failed_keyframes[-1] == len(r.poses) - 1


def test_execute_and_improve_without_episodes_agree(tmp_path, capsys, learned_skill):
    _, skill_path = learned_skill("open-box-2", 301)
    skill, perturb = str(skill_path), "2:0,0.05,0;4:0,0,-0.104"
    main(["execute", skill, "--perturb", perturb, "--seed", "301", "--json"])
    ex = json.loads(capsys.readouterr().out)
    assert main(["improve", skill, "--task", "open-box-2", "--perturb", perturb,
                 "--seed", "301", "--max-episodes", "0", "--out", str(tmp_path / "i.mcap"),
                 "--json"]) == 0
    im = json.loads(capsys.readouterr().out)
    assert im["episodes"] == 0 and im["rules"] == "kflog"
    assert ex["task_success"] == im["task_success"]
    assert ex["progress"] == im["progress"]
    assert ex["pairs"] == im["initial_pairs"]
    assert ex["return"] == im["initial_return"]
    assert [k["keyframe"] for k in ex["keyframes"]][0] == 1  # numbered as --perturb counts
