"""No output is overwritten without --overwrite; outputs appear under their final name only
when complete; files written through mkstemp get the mode any other output gets."""

from __future__ import annotations

import os
import stat
import warnings

import numpy as np
import pytest

import schemas as s
from kflog._files import default_mode, write_text
from kflog.app.cli import main as cli_main
from kflog.constants import Topic
from kflog.errors import InputError
from kflog.log import LogReader, LogWriter
from kflog.record import demo_filename
from kflog.skill import Skill, demo_ref, load_skill, save_skill
from learners import quaternion as quat
from learners.dbn import KeyframeDBN
from learners.features import GoalFeatureModel, GridDescriptor

_REC = ["record", "--task", "close-box-1", "--demos", "1", "--seed", "3", "--width", "40",
        "--height", "30"]
_NAME = demo_filename("close-box-1", "expert", 3, 0)


def _ee(x: float) -> s.EndEffectorPose:
    return s.EndEffectorPose(pose=s.Pose(position=[x, 0, 0], orientation=[0, 0, 0, 1]))


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.fixture
def umask():
    """Set the process umask for one test (restored afterwards)."""
    old = os.umask(0o022)
    yield lambda m: os.umask(m)
    os.umask(old)


def test_log_appears_under_its_name_only_when_closed(tmp_path):
    path = tmp_path / "run.mcap"
    w = LogWriter(path, fsync=False)
    w.write(Topic.EE_POSE, _ee(1.0), 1)
    assert w.partial_path == tmp_path / "run.mcap.partial"
    assert w.partial_path.exists() and not path.exists()
    w.close()
    assert path.exists() and not w.partial_path.exists() and w.published
    assert LogReader(path).finalised


def test_log_writer_refuses_an_existing_log_unless_overwrite(tmp_path):
    path = tmp_path / "run.mcap"
    with LogWriter(path, fsync=False) as w:
        w.write(Topic.EE_POSE, _ee(1.0), 1)
    before = path.read_bytes()
    with pytest.raises(InputError) as err:
        LogWriter(path)
    assert str(path) in str(err.value) and "--overwrite" in str(err.value)
    assert path.read_bytes() == before and not (tmp_path / "run.mcap.partial").exists()
    with LogWriter(path, fsync=False, overwrite=True) as w:
        w.write(Topic.EE_POSE, _ee(2.0), 1)
    assert [m.message.pose.position[0] for m in LogReader(path).messages()] == [2.0]


def test_log_writer_refuses_a_partial_left_by_a_crash(tmp_path):
    path = tmp_path / "run.mcap"
    w = LogWriter(path, fsync=False)
    w.write(Topic.EE_POSE, _ee(1.0), 1)
    w.close(complete=False)  # what a signal leaves: finalised, still .partial
    with pytest.raises(InputError, match="kflog recover") as err:
        LogWriter(path)
    assert str(w.partial_path) in str(err.value)


def test_log_and_mkstemp_outputs_get_the_same_mode(tmp_path, umask):
    for mask in (0o022, 0o027):
        umask(mask)
        log, text = tmp_path / f"{mask:o}.mcap", tmp_path / f"{mask:o}.json"
        with LogWriter(log, fsync=False):
            pass
        write_text(text, "{}")
        assert default_mode() == 0o666 & ~mask
        assert _mode(log) == _mode(text) == 0o666 & ~mask  # 0644, 0640: not mkstemp's 0600


def test_write_text_refuses_an_existing_file_unless_overwrite(tmp_path):
    path = tmp_path / "skill.json"
    path.write_text("mine")
    with pytest.raises(InputError, match="--overwrite"):
        write_text(path, "new", what="skill file")
    assert path.read_text() == "mine" and os.listdir(tmp_path) == ["skill.json"]
    write_text(path, "new", overwrite=True)
    assert path.read_text() == "new"


def test_record_refuses_a_folder_holding_this_recording(tmp_path, capsys):
    for earlier in (_NAME, f"{_NAME}.partial", f"rejected/{_NAME}"):
        out = tmp_path / earlier.replace("/", "_")
        (out / earlier).parent.mkdir(parents=True)
        (out / earlier).write_bytes(b"an earlier recording")
        assert cli_main([*_REC, "--out", str(out)]) == 1
        err = capsys.readouterr().err
        assert str(out / earlier) in err and "--overwrite" in err
        assert (out / earlier).read_bytes() == b"an earlier recording"


def test_record_overwrite_replaces_the_earlier_log(tmp_path, capsys):
    (tmp_path / _NAME).write_bytes(b"an earlier recording")
    assert cli_main([*_REC, "--out", str(tmp_path), "--overwrite"]) == 0
    r = LogReader(tmp_path / _NAME)
    assert r.finalised and r.session.seed == 3 and r.topics[Topic.KEYFRAME].count > 0
    assert sorted(os.listdir(tmp_path)) == [_NAME]


def test_recover_partial_to_its_name(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    w = LogWriter(path, fsync=False)
    for i in range(3):
        w.write(Topic.EE_POSE, _ee(float(i)), i)
    w.close(complete=False)
    path.write_bytes(b"in the way")
    assert cli_main(["recover", str(w.partial_path)]) == 1  # never over an existing log
    assert str(path) in capsys.readouterr().err and path.read_bytes() == b"in the way"
    assert cli_main(["recover", str(w.partial_path), "--overwrite", "--keep-partial"]) == 0
    assert w.partial_path.exists() and len(list(LogReader(path).messages())) == 3
    path.unlink()
    assert cli_main(["recover", str(w.partial_path)]) == 0
    assert not w.partial_path.exists() and LogReader(path).finalised
    assert _mode(path) == default_mode()
    assert cli_main(["recover", str(path)]) == 1  # not a .partial: OUTPUT is needed
    assert "give the output file" in capsys.readouterr().err


def _skill(tmp_path) -> Skill:
    """A small real skill (synthetic demonstrations) for close-box-1."""
    rng = np.random.default_rng(0)
    enc = GridDescriptor(shape=(4, 4, 4), n_height_bins=4)
    poses = np.hstack([np.linspace([0, 0, 0.3], [0.3, 0.0, 0.1], 4),
                       np.tile([1.0, 0, 0, 0], (4, 1))])
    xs, desc = [], []
    for _ in range(3):
        x = poses + rng.normal(0, 0.01, poses.shape)
        x[:, 3:] = quat.normalize(x[:, 3:])
        xs.append(x)
        desc.append(np.stack([enc.encode(rng.random((200, 3)) * [0.2, 0.2, 0.1 + 0.05 * t])
                              for t in range(4)]))
    pca = GoalFeatureModel(n_components=3).fit(np.vstack(desc))
    demos = [(x, pca.transform(d)) for x, d in zip(xs, desc, strict=True)]
    dbn = KeyframeDBN(n_goal_states="auto", goal_state_range=(1, 2), random_state=0).fit(demos)
    f = tmp_path / "demo.bin"
    f.write_bytes(b"demo")
    return Skill(task="close-box-1", dbn=dbn, goal_model=pca, encoder=enc,
                 demos=[demo_ref(f, 4)] * 3, generation_seed=3)


def test_skill_logs_and_learn_outputs_are_never_overwritten(tmp_path, capsys):
    skill_path = tmp_path / "skill.json"
    save_skill(skill_path, _skill(tmp_path))
    assert _mode(skill_path) == default_mode()
    text = skill_path.read_text()
    with pytest.raises(InputError, match="skill file exists"):
        save_skill(skill_path, load_skill(skill_path))
    taken = tmp_path / "taken.mcap"
    taken.write_bytes(b"mine")
    cases = [
        ["execute", str(skill_path), "--log", str(taken)],
        ["improve", "--skill", str(skill_path), "--task", "close-box-1", "--perturb", "none",
         "--method", "bo-pi2", "--out", str(taken)],
        ["learn", str(taken), "--out", str(skill_path)],
    ]
    for argv in cases:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            assert cli_main(argv) == 1, argv
        err = capsys.readouterr().err
        assert "exists" in err and "--overwrite" in err, (argv, err)
    # the learn log is the demonstration itself: refused as such (tests/test_same_file.py)
    assert cli_main(["learn", str(taken), "--out", str(tmp_path / "new.json"),
                     "--learn-log", str(taken)]) == 1
    assert "is the same file as the demonstration log" in capsys.readouterr().err
    assert taken.read_bytes() == b"mine" and skill_path.read_text() == text
    assert not (tmp_path / "new.json").exists()


def test_reading_a_log_that_only_exists_as_partial_points_at_it(tmp_path):
    from kflog.errors import LogFormatError

    path = tmp_path / "run.mcap"
    w = LogWriter(path, fsync=False)
    w.close(complete=False)
    with pytest.raises(LogFormatError, match="interrupted run") as err:
        LogReader(path)
    assert f"kflog recover {w.partial_path}" in str(err.value)


def test_view_save_refuses_an_existing_recording_unless_overwrite(tmp_path, capsys):
    import synthetic_logs

    log = synthetic_logs.write_log(tmp_path / "demo.mcap",
                                   synthetic_logs.demonstration(seed=0, steps_per_segment=3))
    rrd = tmp_path / "demo.rrd"
    rrd.write_bytes(b"a user's recording")
    assert cli_main(["view", str(log), "--save", str(rrd)]) == 1
    assert "demo.rrd: recording exists" in capsys.readouterr().err
    assert rrd.read_bytes() == b"a user's recording"
    assert cli_main(["view", str(log), "--save", str(rrd), "--overwrite"]) == 0
    assert rrd.read_bytes() != b"a user's recording"


def test_import_ros2_refuses_existing_logs_before_reading_any_bag(tmp_path):
    from kflog.ros2 import ImportOptions, import_bags

    out = tmp_path / "out"
    out.mkdir()
    (out / "demo0.mcap").write_bytes(b"an earlier import")
    opts = ImportOptions(task="close-box-1", cloud_topic="/points", keyframe_topic="/joy",
                         object_frame="tag", ee_frame="hand")
    with pytest.raises(InputError, match="demo0.mcap: log exists"):
        import_bags([tmp_path / "demo0", tmp_path / "demo1"], out, opts)
    assert (out / "demo0.mcap").read_bytes() == b"an earlier import"
