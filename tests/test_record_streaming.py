"""`kflog record` streams each demonstration to disk while it is simulated.

A SIGKILL mid-demonstration at 640x480 leaves ``NAME.mcap.partial`` holding everything
written up to about a second before the kill; ``kflog recover`` turns it into
``NAME.mcap``. A streamed recording holds the messages the after-the-fact writer
(:func:`kflog.record.write_demonstration`) writes for the same demonstration.
"""

from __future__ import annotations

import hashlib
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import pytest
from mcap.reader import make_reader

from kflog.app.cli import main as cli_main
from kflog.constants import Topic
from kflog.log import LogReader, LogWriter
from kflog.record import demo_filename, record_demonstrations, write_demonstration
from kflog.record.demonstrations import _demonstrate
from kflog.record.frames import robot_links, scene_frames
from kflog.robot import robot_joint_names
from kflog.sim.camera import CameraConfig
from kflog.sim.env import PandaTaskEnv

# The real CLI in a child process; every LogWriter.write that returned is noted (wall
# time, topic, log time) in a side file, line-buffered so a SIGKILL keeps it.
_CHILD = textwrap.dedent(
    """
    import sys, time
    from kflog.log import writer
    side = open(sys.argv[1], "w", buffering=1)
    write = writer.LogWriter.write
    def noted(self, topic, message, log_time_ns):
        write(self, topic, message, log_time_ns)
        side.write(f"{time.time():.4f} {topic} {log_time_ns}\\n")
    writer.LogWriter.write = noted
    from kflog.app.cli import main
    sys.exit(main(sys.argv[2:]))
    """
)
#: Most wall time a SIGKILL may cost (README: "a crash loses at most the last second").
_MAX_LOSS_S = 1.0


def _noted(side: Path) -> list[tuple[float, str, int]]:
    rows = []
    for line in side.read_text().splitlines():
        parts = line.split()
        if len(parts) == 3:  # a line cut by the kill is ignored
            rows.append((float(parts[0]), parts[1], int(parts[2])))
    return rows


def test_sigkill_mid_demonstration_at_640x480_loses_at_most_a_second(tmp_path, capsys):
    out, side = tmp_path / "big", tmp_path / "side.txt"
    args = ["record", "--task", "close-box-1", "--teacher", "expert", "--demos", "1",
            "--seed", "11", "--width", "640", "--height", "480", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(side), *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # until the robot has been moving a while
            clouds = [r for r in _noted(side) if r[1] == Topic.OBJECT_CLOUD] if side.exists() \
                else []
            if len(clouds) >= 3:
                break
            assert proc.poll() is None, "kflog record ended before the kill"
            time.sleep(0.1)
        time.sleep(2.5)
        assert proc.poll() is None, "kflog record ended before the kill"
        killed_at = time.time()
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(30)
    name = out / demo_filename("close-box-1", "expert", 11, 0)
    partial = Path(f"{name}.partial")
    assert partial.exists() and not name.exists()  # a crashed log is never a finished one
    written = [r for r in _noted(side) if r[0] <= killed_at]

    assert cli_main(["recover", str(partial)]) == 0
    report = capsys.readouterr().out
    assert f"removed {partial}" in report
    assert name.exists() and not partial.exists()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the recovered log is complete and indexed
        r = LogReader(name)
    assert r.finalised and r.session is not None and r.session.seed == 11
    on_disk = {(m.topic, m.log_time_ns) for m in r.messages()}
    lost = [w for w in written if (w[1], w[2]) not in on_disk]
    # what was lost is the tail: everything before the first lost message is there
    if lost:
        first = written.index(lost[0])
        assert lost == written[first:]
        assert killed_at - lost[0][0] <= _MAX_LOSS_S, (
            f"{len(lost)} messages written {killed_at - lost[0][0]:.2f} s before the kill lost")
    n_clouds = sum(1 for w in written if w[1] == Topic.OBJECT_CLOUD)
    kept = sum(1 for t, _ in on_disk if t == Topic.OBJECT_CLOUD)
    # the kill came mid-demonstration, and only the last flush interval (0.25 s, one or
    # two 640x480 samples on an idle machine) may be missing; the time bound is above
    assert n_clouds >= 3 and kept >= n_clouds - 3 and kept >= 1
    ee = [m.log_time_ns for m in r.messages(Topic.EE_POSE)]
    assert ee == [100_000_000 * i for i in range(len(ee))]  # gap-free from t = 0


def _raw(path: Path) -> list[tuple[str, int, str]]:
    with open(path, "rb") as fh:
        return [(c.topic, m.log_time, hashlib.sha1(m.data).hexdigest())
                for _, c, m in make_reader(fh).iter_messages(log_time_order=False)]


_CLOUDS = (Topic.OBJECT_CLOUD, Topic.KEYFRAME_CLOUD)


def test_streamed_log_holds_the_messages_of_the_after_the_fact_writer(tmp_path):
    cam = CameraConfig(width=80, height=60)
    (r,) = record_demonstrations("close-box-1", "expert", 1, 4, tmp_path / "a", camera=cam,
                                 images_hz=None)  # the after-the-fact writer has no images
    assert not list((tmp_path / "a").glob("*.partial"))
    streamed = LogReader(r.path)
    # the same demonstration, simulated then written after the fact (the old route)
    with PandaTaskEnv("close-box-1", camera=cam) as env:
        ex, labels, _, t0 = _demonstrate(env, "expert", 4, 0)
        batch = tmp_path / "b.mcap"
        _, camera, hand_offset = scene_frames(env)
        write_demonstration(batch, streamed.session, env.object_pose_world, ex, labels, t0,
                            camera_pose_world=camera, hand_offset=hand_offset,
                            links=robot_links(env, hand_offset),
                            joint_names=robot_joint_names(env))
    a, b = _raw(r.path), _raw(batch)
    # per sample: tool pose, hand frame, ground truth, cloud, joint states and the 9
    # movable links (7 arm joints, 2 fingers); per keyframe: the keyframe, its cloud and
    # its Foxglove marker;
    # the session, the world -> object, world -> camera frames, and at t = 0 the arm's
    # base and its 2 fixed links (panda_link8, panda_grasptarget)
    assert len(a) == len(b) == len(ex.t_ns) * 14 + 3 * len(ex.commanded) + 3 + 3
    # identical bytes on every topic but the clouds (open3d's RANSAC is not seeded: a
    # cloud can differ by a point between two runs of the same seed)
    assert sorted(x for x in a if x[0] not in _CLOUDS) == sorted(
        x for x in b if x[0] not in _CLOUDS)
    assert sorted(x[:2] for x in a) == sorted(x[:2] for x in b)
    # streamed: each keyframe is on disk right after the sample it was reached at
    order = [x[0] for x in a]
    for i in (i for i, t in enumerate(order) if t == Topic.KEYFRAME):
        assert order[i - 1] == Topic.OBJECT_CLOUD and order[i + 1] == Topic.KEYFRAME_CLOUD
    assert order.index(Topic.KEYFRAME) < len(order) - 3 * len(ex.commanded)


def test_a_demonstration_that_raises_stays_partial(tmp_path, monkeypatch):
    cam = CameraConfig(width=32, height=24)
    import kflog.record as rec

    calls = []

    class Boom(Exception):
        pass

    real = rec.DemoStream.sample

    def sample(self, *a):
        real(self, *a)
        calls.append(1)
        if len(calls) == 5:
            raise Boom  # e.g. the simulator failing mid-demonstration

    monkeypatch.setattr(rec.DemoStream, "sample", sample)
    with pytest.raises(Boom):
        record_demonstrations("close-box-1", "expert", 1, 0, tmp_path, camera=cam)
    name = tmp_path / demo_filename("close-box-1", "expert", 0, 0)
    assert not name.exists()
    r = LogReader(f"{name}.partial")  # finalised, under its temporary name
    assert r.finalised and r.topics[Topic.EE_POSE].count == 5


@pytest.mark.parametrize("threaded", [True, False])
def test_flush_puts_everything_written_on_disk_now(tmp_path, threaded):
    import shutil

    import schemas as s

    path, snap = tmp_path / "log.mcap", tmp_path / "snapshot.mcap"
    with LogWriter(path, flush_interval_s=3600, threaded=threaded, fsync=False) as w:
        for i in range(3):
            w.write(Topic.EE_POSE, s.EndEffectorPose(pose=s.Pose(
                position=[float(i), 0, 0], orientation=[0, 0, 0, 1])), i)
        w.flush()  # no timer flush for an hour: only flush() can have written them
        shutil.copyfile(w.partial_path, snap)  # what a crash right now would leave
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = LogReader(snap)
    assert not r.finalised and [m.log_time_ns for m in r.messages()] == [0, 1, 2]
