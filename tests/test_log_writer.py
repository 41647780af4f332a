"""LogWriter: errors leave earlier data intact, periodic flushes, signals, SIGKILL recovery."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings

import numpy as np
import pytest
from pydantic import ValidationError

import schemas as s
from kflog.app.cli import main as cli_main
from kflog.constants import Topic
from kflog.errors import InputError, TopicSchemaError
from kflog.log import LogReader, LogWriter, RecoveredLogWarning


def _poses(reader: LogReader) -> list[float]:
    return [m.message.pose.position[0] for m in reader.messages(Topic.EE_POSE)]


@pytest.mark.parametrize("threaded", [True, False])
def test_wrong_type_on_topic_names_both_and_keeps_earlier_data(tmp_path, session, threaded):
    path = tmp_path / "log.mcap"
    with LogWriter(path, session=session, threaded=threaded) as w:
        w.write(Topic.EE_POSE, s.EndEffectorPose(pose=_pose(1.0)), 10)
        kf = s.Keyframe(index=0, pose=_pose())
        with pytest.raises(TopicSchemaError, match=r"/robot/ee_pose.*EndEffectorPose.*Keyframe"):
            w.write(Topic.EE_POSE, kf, 20)
        w.write(Topic.EE_POSE, s.EndEffectorPose(pose=_pose(2.0)), 30)
    r = LogReader(path)
    assert _poses(r) == [1.0, 2.0]
    assert r.session == session and r.finalised


def _pose(x=0.0, y=0.0, z=0.0, q=(0.0, 0.0, 0.0, 1.0)):
    return s.Pose(position=[x, y, z], orientation=list(q))


def _ee(x):
    return s.EndEffectorPose(pose=_pose(x))


def _update(new_mean):
    m = s.Matrix.from_array(np.eye(2))
    return s.PolicyUpdate(
        episode=0, subgoal=s.SubgoalPair(start_state=0, end_state=1), updated_state=1,
        old_mean=[0.0, 0.0], new_mean=new_mean, old_covariance=m, new_covariance=m,
        weights=[1.0], returns=[1.0], rollout_indices=[0],
    )


@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: _ee(float("nan")), r"position\.0[\s\S]*nan"),
        (lambda: s.EndEffectorPose(pose=_pose(q=(0, 0, 0, 0.9))), r"orientation[\s\S]*norm 0\.9"),
        (lambda: s.EndEffectorPose(pose=s.Pose(position=[0, 0], orientation=[0, 0, 0, 1])),
         r"position[\s\S]*at least 3"),
        (lambda: _update([0.0]), r"new_mean has 1 values but old_mean has 2"),
        (lambda: s.StepReward(episode=0, rollout=0, step=0, reward=float("inf")), "reward"),
    ],
)
def test_invalid_message_raises_clearly_and_earlier_data_stays_readable(tmp_path, build, match):
    path = tmp_path / "log.mcap"
    with LogWriter(path) as w:
        w.write(Topic.EE_POSE, _ee(1.0), 10)
        with pytest.raises(ValidationError, match=match):
            w.write(Topic.EE_POSE, build(), 20)
        w.write(Topic.POLICY_UPDATE, _update([1.0, 2.0]), 30)
    r = LogReader(path)
    assert _poses(r) == [1.0]
    assert [m.message.new_mean for m in r.messages(Topic.POLICY_UPDATE)] == [[1.0, 2.0]]


def test_non_kflog_objects_bad_times_and_closed_writer_are_rejected(tmp_path):
    path = tmp_path / "log.mcap"
    w = LogWriter(path)
    w.write(Topic.EE_POSE, s.EndEffectorPose(pose=_pose(1.0)), 10)
    with pytest.raises(InputError, match="dict.*schemas.REGISTRY"):
        w.write(Topic.EE_POSE, {"pose": 1}, 20)
    with pytest.raises(InputError, match="Pose.*schemas.REGISTRY"):
        w.write(Topic.EE_POSE, _pose(), 20)
    huge = s.Keyframe(index=2**70, pose=_pose())
    with pytest.raises(InputError, match=r"field index = 1180591620717411303424"):
        w.write(Topic.KEYFRAME, huge, 20)
    for bad in (-1, 2**64, 1.5, True):
        with pytest.raises(InputError, match="log_time_ns"):
            w.write(Topic.EE_POSE, s.EndEffectorPose(pose=_pose()), bad)
    w.close()
    w.close()  # idempotent
    with pytest.raises(InputError, match="closed"):
        w.write(Topic.EE_POSE, s.EndEffectorPose(pose=_pose()), 30)
    assert _poses(LogReader(path)) == [1.0]


def test_open_writer_flushes_within_the_interval(tmp_path):
    path, snap = tmp_path / "log.mcap", tmp_path / "snapshot.mcap"
    with LogWriter(path, flush_interval_s=0.1, fsync=False) as w:
        for i in range(5):
            w.write(Topic.EE_POSE, s.EndEffectorPose(pose=_pose(float(i))), i)
        t0 = time.monotonic()
        while True:  # no further writes: only the timer can flush
            shutil.copyfile(w.partial_path, snap)  # what a crash right now would leave
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RecoveredLogWarning)
                r = LogReader(snap)
            if r.recovered_messages == 5 or time.monotonic() - t0 > 5:
                break
            time.sleep(0.05)
    assert time.monotonic() - t0 < 1.0  # within the interval (plus scheduling slack)
    assert not r.finalised and _poses(r) == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_signal_handlers_installed_and_restored(tmp_path):
    before = signal.getsignal(signal.SIGTERM)
    with LogWriter(tmp_path / "log.mcap"):
        assert signal.getsignal(signal.SIGTERM) is not before
    assert signal.getsignal(signal.SIGTERM) is before


_CHILD = textwrap.dedent(
    """
    import sys, time
    import schemas as s
    from kflog.log import LogWriter
    pose = lambda x: s.EndEffectorPose(pose=s.Pose(position=[x, 0, 0], orientation=[0, 0, 0, 1]))
    mode, path = sys.argv[1], sys.argv[2]
    w = LogWriter(path, flush_interval_s=0.1, fsync=False)
    i = 0
    while True:
        w.write("/robot/ee_pose", pose(i / 1000), i)  # x in mm: within the workspace
        if i == 49:
            time.sleep(1.0)           # >> one flush interval: 0..49 are on disk
            print("flushed", i, flush=True)
        i += 1
        if i > 50:
            time.sleep(0.001)
    """
)


def _start_child(tmp_path, mode):
    path = tmp_path / f"{mode}.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD, mode, str(path)], stdout=subprocess.PIPE, text=True
    )
    line = proc.stdout.readline()
    proc.stdout.close()
    assert line.startswith("flushed 49"), line
    return proc, path


def test_sigkill_mid_recording_then_recover_keeps_everything_flushed(tmp_path, capsys):
    proc, path = _start_child(tmp_path, "kill")
    time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    assert not path.exists()  # a crashed log keeps its temporary name
    out = tmp_path / "recovered.mcap"
    assert cli_main(["recover", f"{path}.partial", "--out", str(out)]) == 0
    assert "saved" in capsys.readouterr().out
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = LogReader(out)
    xs = _poses(r)
    assert r.finalised and len(xs) >= 50
    assert xs == [i / 1000 for i in range(len(xs))]  # a gap-free prefix


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_finalise_the_file(tmp_path, sig):
    proc, path = _start_child(tmp_path, sig.name)
    proc.send_signal(sig)
    assert proc.wait(10) != 0
    assert not path.exists()  # finalised, but an interrupted log keeps its .partial name
    r = LogReader(f"{path}.partial")
    assert r.finalised and len(_poses(r)) >= 50


def test_session_written_as_a_message_also_becomes_metadata(tmp_path, session):
    path = tmp_path / "log.mcap"
    with LogWriter(path) as w:
        w.write(Topic.SESSION, session, 0)
    r = LogReader(path)
    assert r.session == session and r.topics[Topic.SESSION].count == 1
    with LogWriter(path, session=session, overwrite=True) as w:
        w.write(Topic.SESSION, session, 0)  # the constructor already wrote it
    assert LogReader(path).topics[Topic.SESSION].count == 1


def test_one_writer_shared_by_threads(tmp_path):
    import threading

    path = tmp_path / "log.mcap"
    with LogWriter(path, fsync=False) as w:

        def work(k):
            for i in range(200):
                w.write(f"/t/{k}", _ee(i / 1000), i)
                w.write("/shared", _ee(float(k)), i)

        threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    counts = {t: i.count for t, i in LogReader(path).topics.items()}
    assert counts == {"/shared": 800, **{f"/t/{k}": 200 for k in range(4)}}


def test_signal_finalises_then_chains_to_the_previous_handler(tmp_path):
    import os

    calls = []
    prev = signal.signal(signal.SIGTERM, lambda signum, frame: calls.append(signum))
    try:
        path = tmp_path / "log.mcap"
        w = LogWriter(path, fsync=False)
        w.write(Topic.EE_POSE, _ee(1.0), 1)
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(100):  # the handler runs on the main thread between bytecodes
            if calls:
                break
            time.sleep(0.01)
        assert calls == [signal.SIGTERM] and w.closed and not path.exists()
        partial = w.partial_path
        assert LogReader(partial).finalised and _poses(LogReader(partial)) == [1.0]
        assert signal.getsignal(signal.SIGTERM) is not None
    finally:
        signal.signal(signal.SIGTERM, prev)


def test_writer_left_open_is_finalised_at_interpreter_exit(tmp_path):
    path = tmp_path / "open.mcap"
    code = (
        "import sys, schemas as s; from kflog.log import LogWriter\n"
        "w = LogWriter(sys.argv[1])\n"
        "w.write('/k', s.Keyframe(index=0, pose=s.Pose(position=[0, 0, 0],"
        " orientation=[0, 0, 0, 1])), 5)\n"
    )
    subprocess.run([sys.executable, "-c", code, str(path)], check=True, timeout=60)
    r = LogReader(path)
    assert r.finalised and r.topics["/k"].count == 1
