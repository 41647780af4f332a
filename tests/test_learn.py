"""Learning a skill from demonstration logs written to tmp_path (synthetic clouds)."""

import json

import numpy as np
import pytest

import schemas as s
from kflog.app.cli import main
from kflog.constants import Topic
from kflog.errors import InputError
from kflog.log import LogReader, LogWriter
from kflog.skill import load_skill
from kflog.skill.demos import read_demonstrations
from kflog.skill.learn import learn_skill, write_learn_log


def _lid_cloud(angle: float, rng: np.random.Generator) -> np.ndarray:
    """A box body (0.2 x 0.2 x 0.1 m) with a 0.2 m lid hinged at the back, open by ``angle``."""
    body = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.1], (300, 3))
    u = rng.uniform(0, 0.2, 200)
    v = rng.uniform(-0.1, 0.1, 200)
    lid = np.stack([0.1 - u * np.cos(angle), v, 0.1 + u * np.sin(angle)], axis=1)
    return np.concatenate([body, lid]).astype(np.float32)


def write_demo(path, seed: int, task: str = "close-box-1", n_keyframes: int = 5) -> None:
    """A synthetic closing demonstration: keyframes push the lid from 90 deg to 0."""
    rng = np.random.default_rng(seed)
    session = s.SessionInfo(task=task, object_name="box", teacher="expert",
                            software_version="test", seed=seed)
    base = np.array([[0.2, 0, 0.35], [0.05, 0, 0.3], [-0.02, 0, 0.22], [-0.05, 0, 0.13],
                     [0.0, 0, 0.3], [0.1, 0, 0.35]])[:n_keyframes]
    angles = np.linspace(np.pi / 2, 0.0, len(base))
    with LogWriter(path, session=session) as w:
        for i, (p, a) in enumerate(zip(base, angles, strict=True)):
            t = (i + 1) * 1_000_000_000
            pos = p + rng.normal(0, 0.005, 3)
            w.write(Topic.KEYFRAME, s.Keyframe(index=i, pose=s.Pose(
                position=pos.tolist(), orientation=[1.0, 0, 0, 0]), label=f"k{i}"), t)
            w.write(Topic.KEYFRAME_CLOUD, s.PointCloud(points=_lid_cloud(a, rng),
                                                       frame_id="object"), t)


@pytest.fixture
def demo_paths(tmp_path):
    paths = []
    for i in range(4):
        p = tmp_path / f"demo{i}.mcap"
        write_demo(p, seed=i)
        paths.append(p)
    return paths


def test_learn_skill_from_logs(demo_paths, tmp_path):
    demos = read_demonstrations(demo_paths)
    assert [d.poses.shape for d in demos] == [(5, 7)] * 4
    skill, summary = learn_skill(demos, n_goal_states=3, random_state=0)
    assert summary.n_action_states == 5 and summary.n_goal_states == 3
    assert np.isfinite(summary.log_likelihood)
    # the generated trajectory visits distinct action states near the demonstrated poses
    mean_demo = np.mean([d.poses[:, :3] for d in demos], axis=0)
    assert len(summary.trajectory_poses) == 5
    assert np.abs(summary.trajectory_poses[:, :3] - mean_demo).max() < 0.03
    log = tmp_path / "learn.mcap"
    write_learn_log(log, skill, demos, summary)
    reader = LogReader(log)
    assert reader.session.kind == "learn"
    assert reader.topics[Topic.DBN_ESTIMATE].count == 5  # 4 demos + generated trajectory
    snap = [m.message for m in reader.messages(Topic.MODEL_SNAPSHOT)]
    assert json.loads(snap[0].skill_json)["task"] == "close-box-1"


def test_learn_is_deterministic(demo_paths):
    demos = read_demonstrations(demo_paths)
    a = learn_skill(demos, n_goal_states=3, random_state=3)[1]
    b = learn_skill(demos, n_goal_states=3, random_state=3)[1]
    np.testing.assert_array_equal(a.trajectory_poses, b.trajectory_poses)


def test_cli_learn_writes_skill(demo_paths, tmp_path, capsys):
    out = tmp_path / "skill.json"
    assert main(["learn", *map(str, demo_paths), "--out", str(out), "--goal-states", "3"]) == 0
    assert load_skill(out).task == "close-box-1"
    printed = capsys.readouterr().out
    assert "5 action states" in printed and "generated keyframe trajectory" in printed
    assert (tmp_path / "skill.learn.mcap").exists()


def test_bad_inputs_name_the_file(demo_paths, tmp_path):
    with pytest.raises(InputError, match="no demonstration logs"):
        read_demonstrations([])
    other = tmp_path / "drawer.mcap"
    write_demo(other, seed=9, task="open-drawer")
    with pytest.raises(InputError, match=r"different tasks.*drawer\.mcap.*open-drawer"):
        read_demonstrations([*demo_paths, other])
    short = tmp_path / "short.mcap"
    write_demo(short, seed=5, n_keyframes=1)
    demos = read_demonstrations([*demo_paths, short])
    with pytest.raises(InputError, match=r"short\.mcap.*at least 2"):
        learn_skill(demos, n_goal_states=3)
    with pytest.raises(InputError, match="no such demonstration log"):
        read_demonstrations([tmp_path / "missing.mcap"])
