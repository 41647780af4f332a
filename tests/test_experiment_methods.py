"""``kflog experiment --methods`` and ``--camera-noise``: parsed, validated and recorded in
the sweep's config; old configs load as what they ran (two methods, no camera noise)."""

import json

import pytest

from kflog.app.cli import build_parser
from kflog.app.experiment.config import ALL_METHODS, METHODS, ExperimentConfig
from kflog.constants import CAMERA_NOISE_STD
from learners.policy_search import METHODS as PRESETS


def _parse(argv):
    return build_parser().parse_args(argv)


def test_the_cli_knows_every_method_preset():
    assert ALL_METHODS == tuple(PRESETS)
    assert METHODS == ("bo-pi2", "pi2-es-cov") == ExperimentConfig().methods


def test_methods_comma_list_and_camera_noise_reach_the_config(tmp_path):
    args = _parse(["experiment", "--methods", "bo-pi2,CMA_ES,random", "--camera-noise", "0",
                   "--out", str(tmp_path)])
    assert args.methods == ("bo-pi2", "cma-es", "random") and args.camera_noise == 0.0
    default = _parse(["experiment", "--out", str(tmp_path)])
    assert default.methods == METHODS and default.camera_noise == CAMERA_NOISE_STD == 0.0015
    config = ExperimentConfig(methods=args.methods, camera_noise=0.0)
    saved = json.loads(config.to_json())
    assert saved["methods"] == ["bo-pi2", "cma-es", "random"] and saved["camera_noise"] == 0.0
    assert ExperimentConfig.from_json(config.to_json()) == config


@pytest.mark.parametrize("text", ["bo-pi2,cma", "bo-pi2,bo-pi2", ","])
def test_bad_method_lists_are_refused(text, capsys, tmp_path):
    with pytest.raises(SystemExit):
        _parse(["experiment", "--methods", text, "--out", str(tmp_path)])
    assert "--methods" in capsys.readouterr().err


def test_config_refuses_unknown_methods_and_bad_noise():
    with pytest.raises(ValueError, match="ExperimentConfig.methods"):
        ExperimentConfig(methods=("bo-pi2", "nelder-mead"))
    with pytest.raises(ValueError, match="ExperimentConfig.methods"):
        ExperimentConfig(methods=("random", "random"))
    assert ExperimentConfig(methods=()).methods == ()  # a sweep that only prepares cases
    with pytest.raises(ValueError, match="ExperimentConfig.camera_noise"):
        ExperimentConfig(camera_noise=-0.001)


def test_a_config_saved_before_camera_noise_loads_as_noise_free():
    old = json.loads(ExperimentConfig().to_json())
    del old["camera_noise"]
    assert ExperimentConfig.from_json(json.dumps(old)).camera_noise == 0.0


def test_camera_noise_on_record_execute_and_improve():
    from kflog.sim.camera import learning_camera

    assert learning_camera().noise_std == CAMERA_NOISE_STD
    assert learning_camera(0.0).noise_std == 0.0
    for argv in (["record", "--task", "close-box-1"], ["execute", "skill.json"],
                 ["improve", "s.json", "--out", "o.mcap"]):
        assert _parse(argv).camera_noise == CAMERA_NOISE_STD
        assert _parse([*argv, "--camera-noise", "0"]).camera_noise == 0.0
    assert _parse(["record", "--task", "close-box-1", "--noise", "0.002"]).camera_noise == 0.002
    with pytest.raises(SystemExit):
        _parse(["execute", "skill.json", "--camera-noise", "-1"])
