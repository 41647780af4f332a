"""kflog replay --in-sim: logs recorded from the simulation, re-executed and compared."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kflog.app.cli import main
from kflog.constants import Topic
from kflog.log import LogReader, LogWriter
from kflog.sim.env import PandaTaskEnv
from kflog.sim.teachers import PAPER_PERTURBATIONS, expert_keyframes, perturb
from replay.reexecute import demonstration_segment, path_distance, reexecute
from schemas import (
    EndEffectorPose,
    Keyframe,
    Pose,
    Rollout,
    SessionInfo,
    SubgoalPair,
)

TASK = "close-box-1"


def record(path: Path, *, seed: int, logged_poses=None, kind="demonstration") -> np.ndarray:
    """Execute the expert's keyframes in the sim and log them like a recording would.

    ``logged_poses`` replaces the keyframes written to the log (the stream stays the
    executed one), to fake a log that does not match what happened.
    """
    poses, labels = expert_keyframes(TASK, np.random.default_rng(seed))
    with PandaTaskEnv(TASK) as env:
        env.reset(seed=seed)
        ex = env.execute(poses, capture_clouds=False, capture_keyframe_clouds=False)
    info = SessionInfo(kind=kind, task=TASK, object_name="box", seed=seed, software_version="test")
    logged = poses if logged_poses is None else logged_poses
    with LogWriter(path, session=info, threaded=False, fsync=False) as w:
        for t, p, gt in zip(ex.t_ns, ex.ee_pose, ex.ground_truth, strict=True):
            w.write(Topic.EE_POSE, EndEffectorPose(pose=Pose.from_array(p)), int(t))
            w.write(Topic.GROUND_TRUTH, gt, int(t))
        for i, j in enumerate(ex.keyframe_sample):
            kf = Keyframe(index=i, pose=Pose.from_array(logged[i]), label=labels[i])
            w.write(Topic.KEYFRAME, kf, int(ex.t_ns[j]))
        if kind == "improve":
            w.write(
                Topic.ROLLOUT,
                Rollout(
                    episode=0,
                    rollout_index=0,
                    subgoal=SubgoalPair(start_state=0, end_state=1),
                    updated_state=1,
                    parameters=poses[1].tolist(),
                    commanded_poses=[Pose.from_array(p) for p in poses],
                    return_value=1.0,
                    sampler="bo-pi2",
                    start_time_ns=int(ex.t_ns[0]),
                    end_time_ns=int(ex.t_ns[-1]),
                ),
                int(ex.t_ns[-1]),
            )
    return poses


def test_path_distance_by_hand():
    path = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    points = np.array([[0.5, 0.2, 0.0], [2.0, 0.5, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.5, 0.3]])
    np.testing.assert_allclose(path_distance(points, path), [0.2, 1.0, 1.0, 0.3])
    np.testing.assert_allclose(path_distance(points[:1], path[:1]), [np.hypot(0.5, 0.2)])


def test_recorded_demonstration_replays(tmp_path):
    from kflog.record import record_demonstration

    path = tmp_path / "demo.mcap"
    with PandaTaskEnv(TASK) as env:
        record_demonstration(env, path, teacher="expert", seed=3, demo_index=0)
    seg = demonstration_segment(LogReader(path))
    assert seg.task == TASK and seg.seed == 3 and seg.poses.shape[1] == 7
    report = reexecute(seg)
    assert abs(len(report.replayed_ee) - len(seg.logged_ee)) <= len(seg.poses)
    assert report.path_dev_m.max() < 0.002
    assert report.keyframe_dev_m.max() < 0.002
    assert report.segment.logged_truth.success is True
    assert report.outcome_matches is True
    assert "MATCHES" in report.format()


def test_same_seed_replays_exactly(tmp_path):
    path = tmp_path / "demo.mcap"
    record(path, seed=3)
    report = reexecute(demonstration_segment(LogReader(path)))
    assert report.position_dev_m.max() < 1e-9


def test_tampered_log_deviates_and_outcome_differs(tmp_path):
    poses, _ = expert_keyframes(TASK, np.random.default_rng(4))
    bad = perturb(poses, PAPER_PERTURBATIONS[TASK])
    path = tmp_path / "tampered.mcap"
    record(path, seed=4, logged_poses=bad)
    report = reexecute(demonstration_segment(LogReader(path)))
    offset = max(np.linalg.norm(o) for _, o in PAPER_PERTURBATIONS[TASK])
    assert report.path_dev_m.max() > 0.5 * offset
    assert report.outcome_matches is False
    assert main(["replay", str(path), "--in-sim", "--check"]) == 3


def test_a_repair_log_without_its_setup_is_refused_with_the_reason(tmp_path, capsys):
    # an improve log from a kflog that did not record what a replay needs: refused, not
    # replayed by guesswork
    path = tmp_path / "improve.mcap"
    record(path, seed=5, kind="improve")
    assert main(["replay", str(path), "--in-sim", "--episode", "0", "--rollout", "0"]) == 1
    err = capsys.readouterr().err
    assert str(path) in err and "/repair/setup" in err and "re-run kflog improve" in err
