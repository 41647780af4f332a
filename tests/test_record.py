"""`kflog record`: one MCAP log per demonstration, read back through the reader."""

from __future__ import annotations

import numpy as np
import pytest

from kflog.app.cli import main
from kflog.constants import Topic
from kflog.log import LogReader
from kflog.record import demo_filename, demo_seed, record_demonstrations
from kflog.sim import CameraConfig, learning_camera

pytestmark = pytest.mark.slow

SMALL = learning_camera()


def _keyframes(path):
    return [m.message for m in LogReader(path).messages(Topic.KEYFRAME)]


def test_recorded_log_reads_back_with_expected_topics_and_counts(tmp_path):
    (r,) = record_demonstrations("open-drawer", "expert", 1, 3, tmp_path, camera=SMALL)
    assert r.path == tmp_path / "open-drawer_expert_s3_d00.mcap" and r.task_success
    reader = LogReader(r.path)
    assert reader.finalised
    assert reader.session.kind == "demonstration" and reader.session.task == "open-drawer"
    assert reader.session.teacher == "expert" and reader.session.demo_index == 0
    counts = {t: info.count for t, info in reader.topics.items()}
    m = len(r.labels)
    # /tf: world -> object, world -> camera, camera -> camera_optical, world -> panda_link0
    # and the 2 fixed links once; object -> panda_hand and the 9 movable links per sample
    n, images = r.n_samples, counts[Topic.CAMERA_RGB]
    assert counts == {Topic.SESSION: 1, Topic.TF: 6 + 10 * n, Topic.EE_POSE: n,
                      Topic.OBJECT_CLOUD: n, Topic.GROUND_TRUTH: n, Topic.JOINT_STATES: n,
                      Topic.KEYFRAME: m, Topic.KEYFRAME_CLOUD: m, Topic.KEYFRAME_MARKERS: m,
                      Topic.CAMERA_RGB: images, Topic.CAMERA_DEPTH: images,
                      Topic.CAMERA_CALIBRATION: 1}
    assert m <= images <= m + n // 5 + 1  # every keyframe, 2 Hz (every 5th sample) between
    kfs = list(reader.messages(Topic.KEYFRAME))
    assert [k.message.index for k in kfs] == list(range(m))
    assert [k.message.label for k in kfs] == r.labels
    assert all(k.message.goal_features == [] and k.message.frame_id == "object" for k in kfs)
    np.testing.assert_allclose([k.message.pose.to_array() for k in kfs], r.keyframes, atol=1e-9)
    # keyframe clouds and ground truth are at the keyframe instants, on the 10 Hz grid
    kf_times = [k.log_time_ns for k in kfs]
    assert [c.log_time_ns for c in reader.messages(Topic.KEYFRAME_CLOUD)] == kf_times
    gt = {g.log_time_ns: g.message for g in reader.messages(Topic.GROUND_TRUTH)}
    assert set(kf_times) <= set(gt) and all(t % 100_000_000 == 0 for t in gt)
    assert gt[max(gt)].success and gt[kf_times[1]].progress < 0.1
    (tf,) = [x.message for x in reader.messages(Topic.TF) if x.message.child_frame_id == "object"]
    assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "object")
    assert tf.translation == pytest.approx([0.7, 0.0, 0.0])
    cloud = next(iter(reader.messages(Topic.OBJECT_CLOUD))).message
    assert cloud.frame_id == "object" and cloud.points.shape[1] == 3 and len(cloud.points) > 50


def test_same_seed_same_keyframes_via_cli(tmp_path, capsys):
    args = ["record", "--task", "close-box-1", "--teacher", "naive", "--demos", "2", "--seed", "7",
            "--width", "64", "--height", "48"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert "2 demonstrations" in capsys.readouterr().out
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    for d in range(2):
        name = demo_filename("close-box-1", "naive", 7, d)
        a, b = _keyframes(tmp_path / "a" / name), _keyframes(tmp_path / "b" / name)
        assert a == b and len(a) >= 4
    assert _keyframes(tmp_path / "a" / demo_filename("close-box-1", "naive", 7, 0)) != \
        _keyframes(tmp_path / "a" / demo_filename("close-box-1", "naive", 7, 1))
    assert demo_seed(7, 0) != demo_seed(7, 1) and demo_seed(7, 0) == demo_seed(7, 0)


def test_cli_rejects_bad_arguments(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:  # argparse: kflog/app/cli/_types.py
        main(["record", "--task", "close-box-1", "--demos", "0", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "argument --demos: must be an integer from 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["record", "--task", "no-such-task"])


def test_redo_failed_repeats_failed_demonstrations_and_keeps_their_logs(tmp_path):
    cam = CameraConfig(width=40, height=30)
    plain = record_demonstrations("open-box-2", "naive", 3, 1, tmp_path / "a", camera=cam)
    assert [r.task_success for r in plain] == [False, True, False]  # naive: 65% succeed
    redo = record_demonstrations("open-box-2", "naive", 3, 1, tmp_path / "b", camera=cam,
                                 redo_failed=5)
    assert len(redo) == 3 and all(r.task_success for r in redo)
    assert redo[1].path.name == plain[1].path.name  # a good demonstration is kept as is
    # the repeats are new demonstration indices; the rejected attempts are kept aside
    assert redo[0].path.name != plain[0].path.name
    rejected = sorted(p.name for p in (tmp_path / "b" / "rejected").iterdir())
    assert plain[0].path.name in rejected and plain[2].path.name in rejected
    kept = sorted(p.name for p in (tmp_path / "b").glob("*.mcap"))
    assert kept == sorted(r.path.name for r in redo)


def test_redo_failed_rejects_a_negative_count(tmp_path):
    from kflog.errors import InputError

    with pytest.raises(InputError, match="--redo-failed"):
        record_demonstrations("open-box-2", "naive", 1, 0, tmp_path, redo_failed=-1)


def _sha(poses: np.ndarray) -> str:
    import hashlib

    return hashlib.sha256(np.ascontiguousarray(poses).tobytes()).hexdigest()


def test_learn_sim_skill_learns_from_the_demonstrations_record_would_record(tmp_path):
    from kflog.record import learn_sim_skill
    from kflog.skill.demos import read_demonstrations

    cam = CameraConfig(width=40, height=30)
    recorded = record_demonstrations("close-box-1", "expert", 2, 5, tmp_path, camera=cam)
    skill = learn_sim_skill("close-box-1", seed=5, n_demos=2, camera=cam)
    # learn_sim_skill references each demonstration by the sha256 of its keyframe poses
    assert [d.file for d in skill.demos] == ["sim:close-box-1/seed5/demo0",
                                             "sim:close-box-1/seed5/demo1"]
    assert [d.sha256 for d in skill.demos] == [_sha(r.keyframes) for r in recorded]
    assert [d.n_keyframes for d in skill.demos] == [len(r.keyframes) for r in recorded]
    logged = read_demonstrations([r.path for r in recorded])
    for d, r in zip(logged, recorded, strict=True):
        np.testing.assert_array_equal(d.poses, r.keyframes)
    assert _sha(recorded[0].keyframes) != _sha(recorded[1].keyframes)


def test_learn_sim_skill_repeats_failed_demonstrations_as_record_does(tmp_path):
    from kflog.record import learn_sim_skill

    cam = CameraConfig(width=40, height=30)
    recorded = record_demonstrations("open-box-2", "naive", 2, 1, tmp_path, camera=cam,
                                     redo_failed=5)
    assert recorded[0].path.name != demo_filename("open-box-2", "naive", 1, 0)  # a repeat
    skill = learn_sim_skill("open-box-2", seed=1, n_demos=2, camera=cam, teacher="naive",
                            redo_failed=5)
    assert [d.sha256 for d in skill.demos] == [_sha(r.keyframes) for r in recorded]
    spare = int(recorded[0].path.stem.rsplit("_d", 1)[1])
    assert [d.file for d in skill.demos] == [f"sim:open-box-2/seed1/demo{spare}",
                                             "sim:open-box-2/seed1/demo1"]
