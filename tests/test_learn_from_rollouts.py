"""``kflog learn`` refits the DBN from a rollout (improve) log: the repaired execution."""

import pytest

from kflog.app.cli import main
from kflog.app.pipeline import repair_skill
from kflog.constants import Topic
from kflog.errors import InputError
from kflog.log import LogReader
from kflog.skill import load_skill
from kflog.skill.demos import read_demonstration


@pytest.fixture
def learned(learned_skill):
    """Six recorded close-box-1 expert demos and the skill learned from them (seed 0; made
    once per test run, conftest.py)."""
    return learned_skill("close-box-1", 0)


@pytest.mark.slow
def test_refit_from_a_repaired_rollout_log(learned, tmp_path):
    logs, skill_path = learned
    r = repair_skill(skill_path=skill_path, task="close-box-1", method="bo-pi2",
                     seed=0, out=tmp_path / "bo.mcap", max_episodes=8)
    assert r["subgoal_success"]
    reader = LogReader(tmp_path / "bo.mcap")
    n_exec = reader.topics[Topic.EPISODE_SUMMARY].count
    # every mean execution has its keyframes: the initial one (episode 0) and one per episode
    assert reader.topics[Topic.KEYFRAME].count == 5 * (n_exec + 1)
    repaired = read_demonstration(tmp_path / "bo.mcap")
    assert repaired.poses.shape == (5, 7) and len(repaired.clouds) == 5
    out = tmp_path / "refit.json"
    assert main(["learn", *map(str, logs), str(tmp_path / "bo.mcap"), "--out", str(out)]) == 0
    skill = load_skill(out)
    assert [d.file for d in skill.demos][-1].endswith("bo.mcap") and len(skill.demos) == 7


def test_failed_repair_is_not_a_demonstration(learned, tmp_path):
    _, skill_path = learned
    r = repair_skill(skill_path=skill_path, task="close-box-1", method="pi2-es-cov",
                     seed=0, out=tmp_path / "pi2.mcap", max_episodes=1,
                     settings={"rollouts_per_episode": 2})  # six repaired it: skipped
    if r["subgoal_success"]:
        pytest.skip("one PI2-ES-Cov episode already repaired the skill")
    with pytest.raises(InputError, match=r"pi2\.mcap: the repair .* did not succeed"):
        read_demonstration(tmp_path / "pi2.mcap")
