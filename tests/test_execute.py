"""Skills learned from 6 recorded expert demonstrations, executed in simulation."""

import pytest

from kflog.app.cli import main
from kflog.app.pipeline import learn_skill_from_logs, record_demonstrations
from kflog.constants import Topic
from kflog.execute import execute_skill
from kflog.log import LogReader
from kflog.sim.teachers import PAPER_PERTURBATIONS
from kflog.skill import load_skill

TASKS = ["close-box-1", "close-box-2", "open-box-2", "open-drawer"]


@pytest.mark.parametrize("task", TASKS)
def test_learned_skill_succeeds_and_perturbed_one_fails(task, tmp_path):
    logs = record_demonstrations(task=task, teacher="expert", n_demos=6, seed=0,
                                 out_dir=tmp_path / "demos", progress=False)
    learn_skill_from_logs(logs, out=tmp_path / "skill.json", random_state=0)
    skill = load_skill(tmp_path / "skill.json")
    ok = execute_skill(skill, seed=0, log_path=tmp_path / "exec.mcap")
    assert ok.success, f"{task}: learned skill reached progress {ok.progress:.2f} only"
    assert ok.assessment.success  # every expected goal state observed
    assert (ok.goal_progress >= ok.progress_floor).all()  # and its progress reached
    reader = LogReader(tmp_path / "exec.mcap")
    assert reader.session.kind == "execute"
    assert reader.topics[Topic.KEYFRAME].count == len(ok.poses)
    bad = execute_skill(skill, seed=0, perturbations=dict(PAPER_PERTURBATIONS[task]))
    assert not bad.success
    assert bad.assessment.failed_keyframes  # the assessment notices what went wrong


def test_cli_execute_exit_codes(tmp_path, capsys):
    logs = record_demonstrations(task="close-box-1", teacher="expert", n_demos=6, seed=1,
                                 out_dir=tmp_path, progress=False)
    learn_skill_from_logs(logs, out=tmp_path / "skill.json", random_state=1)
    assert main(["execute", str(tmp_path / "skill.json")]) == 0
    assert "success: True" in capsys.readouterr().out
    assert main(["execute", str(tmp_path / "skill.json"), "--perturb", "paper"]) == 3
    out = capsys.readouterr().out
    assert "sub-goal not reached" in out and "learned progress" in out
    assert main(["execute", str(tmp_path / "skill.json"), "--task", "open-drawer"]) == 1
    assert "learned for 'close-box-1'" in capsys.readouterr().err
