"""Skill files: exact JSON round trip, and clear errors naming file, field and value."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from kflog.errors import InputError
from kflog.skill import Skill, demo_ref, load_skill, save_skill, sha256_file, skill_from_json
from learners import quaternion as quat
from learners.dbn import KeyframeDBN
from learners.features import GoalFeatureModel, GridDescriptor
from schemas.skill import SKILL_SCHEMA_VERSION


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(0)
    enc = GridDescriptor(shape=(4, 4, 4), n_height_bins=4)
    poses = np.hstack([np.linspace([0, 0, 0.3], [0.3, 0.0, 0.1], 4), np.tile([1.0, 0, 0, 0],
                                                                              (4, 1))])
    clouds, xs = [], []
    for _ in range(3):
        x = poses + rng.normal(0, 0.01, poses.shape)
        x[:, 3:] = quat.normalize(x[:, 3:])
        xs.append(x)
        clouds.append([rng.random((200, 3)) * [0.2, 0.2, 0.1 + 0.05 * t] for t in range(4)])
    desc = [np.stack([enc.encode(c) for c in demo]) for demo in clouds]
    pca = GoalFeatureModel(n_components=3).fit(np.vstack(desc))
    demos = [(x, pca.transform(d)) for x, d in zip(xs, desc, strict=True)]
    dbn = KeyframeDBN(n_goal_states="auto", goal_state_range=(1, 2), random_state=0).fit(demos)
    return enc, pca, dbn, demos, clouds


def _skill(tmp_path, fitted) -> Skill:
    enc, pca, dbn, demos, _ = fitted
    refs = []
    for i, (x, _) in enumerate(demos):
        f = tmp_path / f"demo_{i}.mcap"
        f.write_bytes(f"demo {i}".encode())
        refs.append(demo_ref(f, len(x)))
    return Skill(task="close-box-1", dbn=dbn, goal_model=pca, encoder=enc, demos=refs,
                 generation_seed=3)


def test_round_trip_is_exact(tmp_path, fitted):
    skill = _skill(tmp_path, fitted)
    path = tmp_path / "skill.json"
    save_skill(path, skill)
    raw = json.loads(path.read_text())
    assert raw["schema_version"] == SKILL_SCHEMA_VERSION and raw["task"] == "close-box-1"
    assert raw["demos"][0]["sha256"] == sha256_file(tmp_path / "demo_0.mcap")
    loaded = load_skill(path)
    a, b = skill.dbn.get_params_arrays(), loaded.dbn.get_params_arrays()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert loaded.dbn.bic_ == skill.dbn.bic_
    demos, clouds = fitted[3], fitted[4]
    assert loaded.dbn.score(demos) == skill.dbn.score(demos)
    np.testing.assert_array_equal(loaded.goal_features(clouds[0][1]),
                                  skill.goal_features(clouds[0][1]))
    np.testing.assert_array_equal(loaded.trajectory().poses, skill.trajectory().poses)
    assert loaded.encoder.get_config() == skill.encoder.get_config()
    # saving the loaded skill gives the same file (created time kept)
    save_skill(tmp_path / "again.json", loaded)
    assert (tmp_path / "again.json").read_text() == path.read_text()


def _edit(tmp_path, fitted, change) -> str:
    path = tmp_path / "skill.json"
    save_skill(path, _skill(tmp_path, fitted), overwrite=True)  # called once per change
    raw = json.loads(path.read_text())
    change(raw)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(raw))
    with pytest.raises(InputError) as err:
        load_skill(bad)
    msg = str(err.value)
    assert str(bad) in msg
    return msg


def test_bad_probability_names_field(tmp_path, fitted):
    def change(raw):
        raw["dbn"]["transmat_action"]["data"][0] += 0.5

    msg = _edit(tmp_path, fitted, change)
    assert "field dbn" in msg and "transmat_action" in msg and "sum to 1" in msg


def test_bad_values_name_field_and_value(tmp_path, fitted):
    def nan_mean(raw):
        raw["goal_features"]["mean"][2] = "NaN"

    msg = _edit(tmp_path, fitted, nan_mean)
    assert "goal_features.mean.2" in msg and "'NaN'" in msg

    def bad_sha(raw):
        raw["demos"][1]["sha256"] = "xyz"

    msg = _edit(tmp_path, fitted, bad_sha)
    assert "demos.1.sha256" in msg and "'xyz'" in msg

    def bad_cov(raw):
        raw["dbn"]["covars_goal"]["data"] = [-1.0] * len(raw["dbn"]["covars_goal"]["data"])

    assert "positive definite" in _edit(tmp_path, fitted, bad_cov)

    def bad_shape(raw):
        raw["dbn"]["n_goal_features"] = 5

    assert re.search(r"means_goal must have shape \(\d, 5\)", _edit(tmp_path, fitted, bad_shape))

    def extra(raw):
        raw["pickle"] = "cos\nsystem\n"

    assert "field pickle" in _edit(tmp_path, fitted, extra)


def test_version_format_encoder_and_io_errors(tmp_path, fitted):
    def newer(raw):
        raw["schema_version"] = SKILL_SCHEMA_VERSION + 1

    assert "newer than this kflog supports" in _edit(tmp_path, fitted, newer)

    def other(raw):
        raw["format"] = "something.else"

    assert "not a kflog skill file" in _edit(tmp_path, fitted, other)

    def encoder(raw):
        raw["encoder"]["name"] = "my-autoencoder"

    assert "unknown point-cloud encoder 'my-autoencoder'" in _edit(tmp_path, fitted, encoder)
    with pytest.raises(InputError, match="cannot read skill file"):
        load_skill(tmp_path / "missing.json")
    (tmp_path / "trunc.json").write_text('{"format": "kflog.skill", ')
    with pytest.raises(InputError, match=r"trunc.json: not valid JSON \(line 1"):
        load_skill(tmp_path / "trunc.json")
    with pytest.raises(InputError, match="<snapshot>"):
        skill_from_json("[]", source="<snapshot>")
