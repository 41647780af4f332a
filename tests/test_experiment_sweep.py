"""A real (tiny) sweep in simulation: results, resume, crash isolation, the Ray backend."""

import json

import pytest

from kflog.app.experiment import ExperimentConfig, run_sweep, write_report
from kflog.app.experiment.config import Case

#: One case, two demonstrations at 40 x 30, one episode per sub-goal of two rollouts (the
#: sweep's files, resume and crash isolation are checked here, not the repair).
TINY = dict(tasks=("close-box-1",), seeds=(0,), n_demos=2, max_episodes=1,
            camera_width=40, camera_height=30,
            method_settings={"bo-pi2": {"rollouts_per_episode": 2},
                             "pi2-es-cov": {"rollouts_per_episode": 2}})


@pytest.mark.slow
def test_local_sweep_resumes_and_isolates_crashes(tmp_path):
    config = ExperimentConfig(**TINY)
    outcomes = run_sweep(config, tmp_path, jobs=2, show_progress=False)
    assert [o.status for o in outcomes] == ["done"]
    d = Case("expert", "close-box-1", 0).directory(tmp_path)
    for method in ("bo-pi2", "pi2-es-cov"):
        result = json.loads((d / f"{method}.json").read_text())
        assert result["method"] == method and result["episodes"] >= 1
        assert result["rules"] == "kflog"
        assert 0.0 <= result["final_return"] <= 250.0
        assert (d / f"{method}.mcap").stat().st_size > 0
    first = (d / "bo-pi2.json").read_text()
    # a second invocation redoes nothing
    again = run_sweep(config, tmp_path, jobs=2, show_progress=False)
    assert [o.status for o in again] == ["skipped"]
    assert (d / "bo-pi2.json").read_text() == first
    # an unknown task crashes its own case only; finished work stays
    bad = ExperimentConfig(**{**TINY, "tasks": ("close-box-1", "no-such-task")})
    mixed = run_sweep(bad, tmp_path, jobs=2, show_progress=False)
    status = {o.case.task: o.status for o in mixed}
    assert status == {"close-box-1": "skipped", "no-such-task": "crashed"}
    crashed = [f"{o.case.name}: {o.detail}" for o in mixed if o.status == "crashed"]
    assert "no-such-task" in crashed[0]
    md = write_report(tmp_path, bad, "kflog experiment (test)", 1.0, crashed).read_text()
    assert "| close-box-1 | bo-pi2 | 1 |" in md and "Crashed cases" in md
    assert "Rules: kflog" in md


def test_settings_change_is_refused(tmp_path):
    run_sweep(ExperimentConfig(**{**TINY, "tasks": ()}), tmp_path, show_progress=False)
    with pytest.raises(Exception, match="other settings"):
        run_sweep(ExperimentConfig(**{**TINY, "tasks": (), "n_demos": 3}), tmp_path,
                  show_progress=False)
    with pytest.raises(Exception, match="other settings"):  # the rules are a setting too
        run_sweep(ExperimentConfig(**{**TINY, "tasks": (), "rules": "paper"}), tmp_path,
                  show_progress=False)


@pytest.mark.slow
def test_ray_backend_runs_the_same_sweep(tmp_path, ray_head):
    ray = pytest.importorskip("ray")
    from kflog.app.experiment.runner import start_ray

    _, address = ray_head  # the tests' one cluster (conftest.py); Ray is initialised first
    assert start_ray(address, 1)
    try:
        outcomes = run_sweep(ExperimentConfig(**TINY), tmp_path, backend="ray", show_progress=False)
    finally:
        ray.shutdown()
    assert [o.status for o in outcomes] == ["done"]
    d = Case("expert", "close-box-1", 0).directory(tmp_path)
    assert json.loads((d / "pi2-es-cov.json").read_text())["method"] == "pi2-es-cov"


def test_a_results_directory_saved_with_the_retired_extra_field_resumes(tmp_path):
    from kflog.app.experiment.runner import prepare_output

    config = ExperimentConfig(**TINY)
    old = {**json.loads(config.to_json()), "extra": {}}  # as saved before `extra` went
    (tmp_path / "config.json").write_text(json.dumps(old))
    assert ExperimentConfig.from_json(json.dumps(old)) == config
    prepare_output(config, tmp_path)  # the same settings: no "other settings" refusal
    assert "extra" not in json.loads((tmp_path / "config.json").read_text())


def test_a_sweep_from_before_the_shared_executor_is_not_resumed(tmp_path):
    from kflog.app.experiment.runner import prepare_output
    from kflog.errors import InputError

    config = ExperimentConfig(**TINY)
    old = json.loads(config.to_json())
    del old["rules"], old["execution"]  # as saved at 2f70b55
    (tmp_path / "config.json").write_text(json.dumps(old))
    loaded = ExperimentConfig.from_json(json.dumps(old))
    assert loaded.rules == "kflog" and loaded.execution == 1
    with pytest.raises(InputError, match="other settings"):
        prepare_output(config, tmp_path)  # its skill checks ran the trajectory as one call


def test_the_default_budget_is_the_search_config_one():
    from learners.policy_search import SearchConfig

    assert ExperimentConfig().max_episodes == SearchConfig().max_episodes
    saved = json.loads(ExperimentConfig().to_json())
    assert saved["max_episodes"] == SearchConfig().max_episodes  # the number is recorded


def test_the_rule_presets_of_the_cli_are_the_learners():
    from kflog.app.experiment.config import RULE_PRESETS
    from learners.policy_search import DEFAULT_RULES, RULES

    assert set(RULE_PRESETS) == set(RULES) and RULE_PRESETS[0] == DEFAULT_RULES
    with pytest.raises(ValueError, match="rules"):
        ExperimentConfig(rules="fast")


@pytest.mark.slow
def test_a_sweep_with_replay_resets_records_them(tmp_path):
    config = ExperimentConfig(**{**TINY, "reset": "replay"})
    assert [o.status for o in run_sweep(config, tmp_path, jobs=1, show_progress=False)] == ["done"]
    d = Case("expert", "close-box-1", 0).directory(tmp_path)
    result = json.loads((d / "bo-pi2.json").read_text())
    assert result["reset"] == "replay" and result["robot"] == "franka_panda_sim"
    with pytest.raises(Exception, match="other settings"):  # resumed with other resets
        run_sweep(ExperimentConfig(**TINY), tmp_path, show_progress=False)
