"""Method presets (learners.policy_search.METHODS, docs/algorithms.md §10.7): one owner of
each method's settings; overrides parsed, validated, stored with a sweep's config, refused
on resume when they differ, and the same settings from Python and from the CLI."""

import json

import pytest

from kflog.app.cli.cmd_experiment import parse_settings
from kflog.app.experiment.config import ExperimentConfig
from kflog.app.experiment.runner import prepare_output
from kflog.errors import InputError
from learners.policy_search import (
    ALPHA,
    METHODS,
    SearchConfig,
    canonical_method,
    check_settings,
    library_defaults,
    library_method,
)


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
    ("pi2-es-cov.alpha=1", r"only methods with the GP-UCB sampler \(bo-pi2\)"),
    ("bo-pi2.temperature=1", "unknown setting"),
    ("nelder-mead.h=1", "unknown method"),
    ("cma-es.h=1", "cma-es owns its update"),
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
    bo = METHODS["bo-pi2"]
    cfg = bo.search_config({"h": 4.0, "position_std": 0.02, "rollouts_per_episode": 4.0,
                            "candidates": 7, "alpha": 0.5}, rules="paper", max_episodes=3)
    assert (cfg.h, cfg.position_std, cfg.rollouts_per_episode, cfg.max_episodes) == (
        4.0, 0.02, 4, 3)
    assert isinstance(cfg.rollouts_per_episode, int)
    assert cfg.rules.name == "paper"
    sampler = bo.make_sampler({"candidates": 7, "alpha": 0.5})
    assert (sampler.n_candidates, sampler.alpha, sampler.name) == (7, 0.5, "bo-pi2")
    # no overrides: the preset over the library defaults
    assert bo.search_config() == SearchConfig(**bo.settings)
    assert bo.make_sampler().alpha == ALPHA > 0
    assert library_method("bo-pi2").search_config() == SearchConfig()


def test_every_preset_names_its_own_sampler_and_only_known_settings():
    for name, method in METHODS.items():
        assert method.name == name and method.make_sampler().name == name
        check_settings(method, method.settings)
        assert canonical_method(name.upper().replace("-", "_")) == name
    with pytest.raises(ValueError, match="only methods with the GP-UCB sampler"):
        METHODS["pi2-es-cov"].resolve({"alpha": 1.0})
    with pytest.raises(ValueError, match="unknown method"):
        canonical_method("cma")


def test_sweeps_default_to_the_presets_and_old_configs_to_the_library(tmp_path):
    assert ExperimentConfig().method_settings == {}  # the presets, nothing over them
    old = json.loads(ExperimentConfig().to_json())
    del old["method_settings"]  # a config saved before the field existed ran the defaults
    undone = ExperimentConfig.from_json(json.dumps(old)).method_settings
    library = library_defaults()
    for method in ExperimentConfig().methods:
        resolved = METHODS[method].resolve(undone.get(method))
        assert all(resolved[k] == library[k] for k in resolved), method


@pytest.mark.parametrize("method", ["pi2-es-cov", "bo-pi2"])
def test_python_and_the_cli_run_and_log_the_same_settings(tmp_path, method):
    from pathlib import Path

    from kflog.app.cli import main
    from kflog.constants import Topic
    from kflog.log import LogReader
    from kflog.repair import improve
    from kflog.sim.camera import learning_camera
    from kflog.skill import skill_from_json

    golden = json.loads((Path(__file__).parent / "data" / "repair_558b771.json").read_text())
    skill = tmp_path / "skill.json"
    skill.write_text(golden["skill"])
    cli, py = tmp_path / "cli.mcap", tmp_path / "py.mcap"
    assert main(["improve", str(skill), "--method", method, "--max-episodes", "0",
                 "--perturb", "none", "--out", str(cli), "--no-progress"]) == 0
    task = golden["task"]
    result = improve(skill_from_json(golden["skill"]), task, {}, method, 0, max_episodes=0,
                     out=str(py), camera=learning_camera(), show_progress=False)
    assert result.settings == METHODS[method].resolve()

    def logged(path):
        reader = LogReader(path)
        setup = next(m.message for m in reader.messages(Topic.REPAIR_SETUP))
        return reader.session.notes, setup.model_dump()

    assert logged(cli) == logged(py)
    notes, setup = logged(cli)
    want = {**library_defaults(), **METHODS[method].settings}
    for name, value in setup_settings(setup).items():
        assert value == want[name], name
    for name in ("h", "position_std"):  # in the SearchConfig logged in the notes too
        assert f"{name}={want[name]!r}" in notes, (name, notes)
    # an override from the command line and from Python alike
    out2 = tmp_path / "run2.mcap"
    assert main(["improve", str(skill), "--method", method, "--max-episodes", "0",
                 "--position-std", "0.05", "--set", "h=7", "--out", str(out2),
                 "--no-progress"]) == 0
    notes2, setup2 = logged(out2)
    assert "position_std=0.05" in notes2 and "h=7.0" in notes2
    assert setup_settings(setup2)["h"] == 7.0


def setup_settings(setup: dict) -> dict[str, float]:
    return {s["name"]: s["value"] for s in setup["settings"]}


def test_baselines_repair_through_the_cli_and_python(tmp_path):
    """One cma-es episode of K = 3 on a 32 x 24 camera through the CLI (CMA-ES's own update
    in the shared loop; reupdate refuses its log), and random search from Python."""
    from pathlib import Path

    from kflog.app.cli import main
    from kflog.constants import Topic
    from kflog.log import LogReader
    from kflog.repair import improve
    from kflog.repair.reupdate import reupdate
    from kflog.sim.camera import CameraConfig
    from kflog.skill import skill_from_json

    golden = json.loads((Path(__file__).parent / "data" / "repair_558b771.json").read_text())
    skill = tmp_path / "skill.json"
    skill.write_text(golden["skill"])
    cli = tmp_path / "cli.mcap"
    assert main(["improve", "--skill", str(skill), "--method", "cma-es", "--max-episodes", "1",
                 "--rollouts", "3", "--width", "32", "--height", "24", "--out", str(cli),
                 "--perturb", "4:0,0,0.06", "--no-progress", "--camera-noise", "0"]) == 0
    setup = next(m.message for m in LogReader(cli).messages(Topic.REPAIR_SETUP))
    assert (setup.method, setup.sampler, setup.rollouts_per_episode) == ("cma-es", "cma-es", 3)
    rollouts = [m.message for m in LogReader(cli).messages(Topic.ROLLOUT)]
    searched = [r for r in rollouts if not r.is_mean_rollout]
    assert searched and len(searched) % 3 == 0  # K = 3 per episode
    assert {r.sampler for r in searched} == {"cma-es"}
    with pytest.raises(InputError, match="a cma-es repair"):
        reupdate(cli)
    result = improve(skill_from_json(golden["skill"]), golden["task"], {3: [0.0, 0.0, 0.06]},
                     "random", 0, settings={"rollouts_per_episode": 3}, max_episodes=0,
                     camera=CameraConfig(width=32, height=24), show_progress=False)
    assert result.method == "random" and result.episodes == 0
    assert result.settings == {"rollouts_per_episode": 3}
