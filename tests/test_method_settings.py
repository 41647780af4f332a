"""Each method's own settings in a sweep (docs/algorithms.md §10.7): parsed, validated,
stored with the config, refused on resume when they differ, and passed to the search."""

import json

import pytest

from kflog.app.cli.cmd_experiment import parse_settings
from kflog.app.experiment.config import ExperimentConfig
from kflog.app.experiment.runner import prepare_output
from kflog.app.pipeline import search_settings
from kflog.errors import InputError
from learners.policy_search import ALPHA, SearchConfig


def test_set_items_become_per_method_settings():
    got = parse_settings(["pi2-es-cov.h=5", "bo-pi2.alpha=2.5", "bo-pi2.candidates=50",
                          "bo-pi2.rollouts_per_episode=4"])
    assert got == {"pi2-es-cov": {"h": 5.0},
                   "bo-pi2": {"alpha": 2.5, "candidates": 50, "rollouts_per_episode": 4}}
    assert isinstance(got["bo-pi2"]["candidates"], int)


@pytest.mark.parametrize("item, message", [
    ("h=5", "METHOD.NAME=VALUE"),
    ("pi2-es-cov.h", "METHOD.NAME=VALUE"),
    ("pi2-es-cov.h=abc", "not a number"),
    ("pi2-es-cov.h=nan", "finite"),
    ("pi2-es-cov.h=-1", "> 0"),
    ("pi2-es-cov.alpha=1", "only bo-pi2"),
    ("bo-pi2.temperature=1", "unknown setting"),
    ("cma-es.h=1", "unknown method"),
    ("bo-pi2.candidates=2.5", "not a number"),
])
def test_bad_set_items_are_refused_with_the_item(item, message):
    with pytest.raises(InputError, match=message):
        parse_settings([item])


def test_a_setting_given_twice_is_refused():
    with pytest.raises(InputError, match="twice"):
        parse_settings(["bo-pi2.h=1", "bo-pi2.h=2"])


def test_settings_round_trip_and_a_resume_with_others_is_refused(tmp_path):
    config = ExperimentConfig(tasks=("open-drawer",), seeds=(0,),
                              method_settings={"pi2-es-cov": {"h": 5.0}})
    assert ExperimentConfig.from_json(config.to_json()) == config
    prepare_output(config, tmp_path)
    assert json.loads((tmp_path / "config.json").read_text())["method_settings"] == {
        "pi2-es-cov": {"h": 5.0}}
    other = ExperimentConfig(tasks=("open-drawer",), seeds=(0,),
                             method_settings={"pi2-es-cov": {"h": 10.0}})
    with pytest.raises(InputError, match="other settings"):
        prepare_output(other, tmp_path)


def test_settings_reach_the_search_config_and_the_sampler():
    cfg, candidates, alpha = search_settings(
        rules="paper", max_episodes=3,
        settings={"h": 4.0, "position_std": 0.02, "rollouts_per_episode": 4.0,
                  "candidates": 7, "alpha": 0.5})
    assert (cfg.h, cfg.position_std, cfg.rollouts_per_episode, cfg.max_episodes) == (
        4.0, 0.02, 4, 3)
    assert cfg.rules.name == "paper"
    assert (candidates, alpha) == (7, 0.5)
    base, c0, a0 = search_settings()
    assert base == SearchConfig() and (c0, a0) == (None, None) and ALPHA > 0


def test_sweeps_default_to_the_tuned_settings_and_old_configs_to_none(tmp_path):
    from kflog.app.cli.cmd_experiment import with_tuned
    from kflog.app.experiment.config import TUNED_SETTINGS

    assert ExperimentConfig().method_settings == TUNED_SETTINGS
    old = json.loads(ExperimentConfig().to_json())
    del old["method_settings"]  # a config saved before the field existed ran the defaults
    assert ExperimentConfig.from_json(json.dumps(old)).method_settings == {}
    merged = with_tuned({"pi2-es-cov": {"h": 5.0}, "bo-pi2": {"alpha": 2.0}})
    assert merged == {"pi2-es-cov": {**TUNED_SETTINGS["pi2-es-cov"], "h": 5.0},
                      "bo-pi2": {**TUNED_SETTINGS.get("bo-pi2", {}), "alpha": 2.0}}


@pytest.mark.parametrize("method", ["pi2-es-cov", "bo-pi2"])
def test_improve_runs_each_method_with_its_tuned_settings(tmp_path, method):
    from pathlib import Path

    from kflog.app.cli import main
    from kflog.app.experiment.config import TUNED_SETTINGS
    from kflog.log import LogReader
    from learners.policy_search import ALPHA, N_CANDIDATES

    tuned = {"position_std": SearchConfig().position_std, "h": SearchConfig().h,
             **({"alpha": ALPHA, "n_candidates": N_CANDIDATES} if method == "bo-pi2" else {}),
             **{("n_candidates" if k == "candidates" else k): v
                for k, v in TUNED_SETTINGS.get(method, {}).items()}}

    golden = json.loads((Path(__file__).parent / "data" / "repair_558b771.json").read_text())
    skill = tmp_path / "skill.json"
    skill.write_text(golden["skill"])
    out = tmp_path / "run.mcap"
    assert main(["improve", "--skill", str(skill), "--method", method, "--max-episodes", "0",
                 "--out", str(out), "--no-progress"]) == 0
    notes = LogReader(out).session.notes
    for name, value in tuned.items():  # in the SearchConfig or the sampler logged
        assert f"{name}={value!r}" in notes, (name, notes)
    out2 = tmp_path / "run2.mcap"
    assert main(["improve", "--skill", str(skill), "--method", method, "--max-episodes", "0",
                 "--position-std", "0.05", "--out", str(out2), "--no-progress"]) == 0
    assert "position_std=0.05" in LogReader(out2).session.notes
