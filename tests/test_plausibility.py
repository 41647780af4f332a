"""Implausible data is refused where it enters: the schemas, the log reader, the importer.

A transform, pose or cloud point beyond ``schemas.WORKSPACE_BOUND_M`` (100 m) is refused
when a message is built (so no kflog command writes one), when a log is read
(``LogReader``, hence ``kflog info``, ``learn`` and ``view``) and when a bag is imported,
naming the frame, the time and the value, with frame names escaped. Keyframes that
share a stamp are merged with a warning that counts them.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import synthetic_logs
from pydantic import ValidationError

import schemas as s
from kflog.app.cli import main
from kflog.constants import Topic
from kflog.errors import DataWarning, InputError, LogFormatError
from kflog.log import LogReader, LogWriter
from kflog.skill.demos import read_demonstration

#: A frame name a hostile or broken publisher could send: ESC [2J clears a terminal.
EVIL = "hand\x1b[2J"


# -- the schemas ----------------------------------------------------------------------
def test_the_bound_is_100_m_and_applies_to_every_position():
    assert s.WORKSPACE_BOUND_M == 100.0
    ok = s.FrameTransform(parent_frame_id="a", child_frame_id="b", translation=[100, -100, 0],
                          rotation=[0, 0, 0, 1])
    assert ok.translation == [100, -100, 0]
    with pytest.raises(ValidationError) as info:
        s.FrameTransform(parent_frame_id="base", child_frame_id=EVIL, translation=[0, 1e300, 0],
                         rotation=[0, 0, 0, 1])
    text = str(info.value)
    assert "translation of 'hand\\x1b[2J' in 'base': y = 1e+300 m is beyond the workspace " \
           "bound of +-100 m" in text
    assert "\x1b" not in text  # escaped, never raw
    far = s.Pose(position=[0, 0, -100.5], orientation=[0, 0, 0, 1])  # a Pose alone is free
    for build in (lambda: s.EndEffectorPose(pose=far),
                  lambda: s.Keyframe(index=2, pose=far),
                  lambda: s.PointCloud(points=np.zeros((1, 3)), pose=far),
                  lambda: s.Rollout(episode=0, rollout_index=0,
                                    subgoal=s.SubgoalPair(start_state=0, end_state=1),
                                    updated_state=1, parameters=[0.0] * 7,
                                    commanded_poses=[far], return_value=0.0,
                                    normalised_return=0.0, sampler="pi2-es-cov",
                                    start_time_ns=0, end_time_ns=0)):
        with pytest.raises(ValidationError, match=r"z = -100\.5 m is beyond the workspace"):
            build()


def test_cloud_points_are_checked_and_invalid_pixels_are_not():
    pts = np.zeros((4, 3), dtype=np.float32)
    pts[2, 1] = 250.0
    with pytest.raises(ValidationError, match=r"cloud in frame 'camera': point 2 y = 250 m"):
        s.PointCloud(frame_id="camera", points=pts)
    organised = np.full((4, 3), np.nan, dtype=np.float32)
    organised[0] = [0.1, 0.2, 0.3]
    assert s.PointCloud(points=organised, width=2, height=2).points.shape == (4, 3)
    interleaved = np.zeros((3, 16), dtype=np.uint8)  # a view of decoded cloud bytes
    view = interleaved[:, :12].view(np.float32)
    view[1, 0] = -1e6
    with pytest.raises(ValidationError, match=r"point 1 x = -1e\+06 m"):
        s.PointCloud(points=view)


# -- reading a log ------------------------------------------------------------------------
def _demo_triples() -> list:
    """A synthetic demonstration with a cloud at each keyframe (readable by ``learn``)."""
    rng = np.random.default_rng(0)
    triples = synthetic_logs.demonstration(seed=0)
    kf_times = [t for topic, t, _ in triples if topic == Topic.KEYFRAME]
    triples += [(Topic.KEYFRAME_CLOUD, t, s.PointCloud(
        frame_id="object", points=synthetic_logs.box_cloud(0.5, rng))) for t in kf_times]
    return triples


def _write(path: Path, triples: list, extra: list) -> Path:
    """A real log as an older or foreign writer could leave it: ``extra`` holds messages
    built without validation (``model_construct``), which kflog's writer encodes as is."""
    session = next(m for _, _, m in triples if isinstance(m, s.SessionInfo))
    rows = [r for r in triples if not isinstance(r[2], s.SessionInfo)] + extra
    with LogWriter(path, session=session, threaded=False, fsync=False) as w:
        for topic, t, msg in sorted(rows, key=lambda r: r[1]):
            w.write(topic, msg, t)
    return path


def _far_ee() -> s.EndEffectorPose:
    pose = s.Pose.model_construct(position=[1.5e299, 0.0, 0.2], orientation=[0.0, 0.0, 0.0, 1.0])
    return s.EndEffectorPose.model_construct(frame_id="object", pose=pose)


def _far_tf() -> s.FrameTransform:
    return s.FrameTransform.model_construct(parent_frame_id="object", child_frame_id=EVIL,
                                            translation=[1e300, 0.0, 0.0],
                                            rotation=[0.0, 0.0, 0.0, 1.0])


def test_reader_info_learn_and_view_refuse_an_implausible_log(tmp_path, capsys):
    bad = _write(tmp_path / "bad.mcap", _demo_triples(),
                 [(Topic.EE_POSE, 1_550_000_000, _far_ee()), (Topic.TF, 1_650_000_000, _far_tf())])
    good = synthetic_logs.write_log(tmp_path / "good.mcap", _demo_triples())

    with pytest.raises(LogFormatError) as info:
        list(LogReader(bad).messages())
    text = str(info.value)
    assert "message on '/robot/ee_pose' at log time 1550000000 ns (foxglove.PoseInFrame) is " \
           "refused: end-effector pose in frame 'object': x = 1.5e+299 m is beyond the " \
           "workspace bound of +-100 m (schemas.WORKSPACE_BOUND_M)" in text

    assert main(["info", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "1.5e+299 m is beyond the workspace bound" in err
    assert "translation of 'hand\\x1b[2J' in 'object': x = 1e+300 m" in err
    assert "\x1b" not in err
    assert main(["info", str(good)]) == 0
    capsys.readouterr()

    assert main(["learn", str(bad), str(good), "--out", str(tmp_path / "skill.json")]) == 1
    err = capsys.readouterr().err
    assert f"{bad}: cannot read the demonstration" in err and "1.5e+299 m" in err
    assert not (tmp_path / "skill.json").exists()

    assert main(["view", str(bad), "--save", str(tmp_path / "bad.rrd")]) == 1
    assert "1.5e+299 m is beyond the workspace bound" in capsys.readouterr().err


def test_keyframes_sharing_a_log_time_are_counted_and_warned(tmp_path):
    triples = _demo_triples()
    t_kf = sorted(t for topic, t, _ in triples if topic == Topic.KEYFRAME)
    # keyframes 1 and 2 written at keyframe 1's time (a recorder with a stuck clock)
    moved = [(topic, t_kf[1] if (topic in (Topic.KEYFRAME, Topic.KEYFRAME_CLOUD)
                                 and t == t_kf[2]) else t, m) for topic, t, m in triples]
    log = synthetic_logs.write_log(tmp_path / "dup.mcap", moved)
    with pytest.warns(DataWarning, match=rf"1 keyframe\(s\) share the log time of another "
                                         rf"\({t_kf[1]} ns \(2 keyframes\)\)"):
        demo = read_demonstration(log)
    assert demo.duplicate_keyframes == 1 and len(demo.poses) == len(t_kf) - 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)  # none for a clean log
        assert read_demonstration(synthetic_logs.write_log(
            tmp_path / "ok.mcap", _demo_triples())).duplicate_keyframes == 0


# -- importing a bag ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def demo_log(tmp_path_factory) -> Path:
    from kflog.record import record_demonstrations
    from kflog.sim import learning_camera

    out = tmp_path_factory.mktemp("demo")
    (r,) = record_demonstrations("close-box-1", "expert", 1, 0, out, camera=learning_camera())
    return r.path


def _bag(demo_log: Path, out: Path, change) -> Path:
    """Export ``demo_log`` as a bag (the exporter's own messages), ``change``-d first."""
    from kflog.ros2.bag import typestore
    from kflog.ros2.exporter import BagLayout, _messages, _read_log, _write_bag

    layout = BagLayout()
    msgs = _messages(_read_log(demo_log), layout, 1_704_067_200 * 10**9)
    change(msgs, layout, typestore())
    _write_bag(out, "mcap", msgs, layout.latency_ns)
    return out


def _import(bag: Path, out: Path):
    from kflog.ros2 import BagLayout, ImportOptions, import_bag

    lay = BagLayout()
    opts = ImportOptions(task="close-box-1", cloud_topic=lay.cloud_topic,
                         keyframe_topic=lay.keyframe_topic, object_frame=lay.object_frame,
                         ee_frame=lay.ee_frame)
    return import_bag(bag, out, opts)


def _nth(msgs: list, topic: str, k: int) -> int:
    return [i for i, m in enumerate(msgs) if m[1] == topic][k]


@pytest.mark.slow
def test_import_refuses_a_far_transform_with_frame_time_and_value(demo_log, tmp_path):
    def far_tf(msgs, layout, types):
        i = _nth(msgs, "/tf", 20)
        ts = msgs[i][3].transforms[0]
        ts.transform.translation.x = 1e300
        ts.child_frame_id = "fr3_hand\x07"  # and a bell in its name

    bag = _bag(demo_log, tmp_path / "far_tf", far_tf)
    with pytest.raises(InputError) as info:
        _import(bag, tmp_path / "far_tf.mcap")
    text = str(info.value)
    assert f"{bag}: /tf: transform 'fr3_link0' -> 'fr3_hand\\x07' at " in text
    assert " ns: translation x = 1e+300 m is beyond the workspace bound of +-100 m" in text
    assert "\x07" not in text
    assert not (tmp_path / "far_tf.mcap").exists()


@pytest.mark.slow
def test_import_refuses_far_keyframe_poses_and_cloud_points(demo_log, tmp_path):
    def far_keyframe(msgs, layout, types):
        msgs[_nth(msgs, layout.keyframe_topic, 2)][3].pose.position.z = -5000.0

    bag = _bag(demo_log, tmp_path / "far_kf", far_keyframe)
    with pytest.raises(InputError, match=r"/keyframe: the PoseStamped at \d+ ns in frame "
                                         r"'fr3_link0': position z = -5000 m is beyond"):
        _import(bag, tmp_path / "far_kf.mcap")

    def far_point(msgs, layout, types):
        from kflog.ros2.pointcloud2 import CLOUD_LAYOUTS, decode, encode

        for k in range(len([m for m in msgs if m[1] == layout.cloud_topic])):
            i = _nth(msgs, layout.cloud_topic, k)
            stamp, topic, msgtype, msg = msgs[i]
            c = decode(msg, "test")
            pts = c.points.copy()
            pts[0] = [700.0, 0.0, 1.0]  # a stray return 700 m away, in every cloud
            msgs[i] = (stamp, topic, msgtype, encode(
                types, pts, c.colors, layout=CLOUD_LAYOUTS[layout.cloud_layout],
                frame_id=msg.header.frame_id, stamp=stamp))

    bag = _bag(demo_log, tmp_path / "far_pt", far_point)
    with pytest.raises(InputError, match=r"camera/depth/color/points: the cloud at t = \d+ ns "
                                         r"\(.* s into the bag\) in frame "
                                         r"'camera_color_optical_frame': point 0 x = 700 m"):
        _import(bag, tmp_path / "far_pt.mcap")


@pytest.mark.slow
def test_import_warns_and_counts_keyframes_and_transforms_that_share_a_stamp(
        demo_log, tmp_path, capsys):
    def one_stamp(msgs, layout, types):
        kf = [i for i, m in enumerate(msgs) if m[1] == layout.keyframe_topic]
        s0 = msgs[kf[1]][0]
        for i in kf[:5]:  # five keyframes, one stamp
            stamp, topic, msgtype, msg = msgs[i]
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(s0, 10**9)
            msgs[i] = (s0, topic, msgtype, msg)
        i = _nth(msgs, "/tf", 10)  # and one /tf sample sent twice, the second one moved
        stamp, topic, msgtype, msg = msgs[i]
        twin = types.deserialize_cdr(types.serialize_cdr(msg, msgtype), msgtype)
        twin.transforms[0].transform.translation.x += 0.01
        msgs.append((stamp, topic, msgtype, twin))

    bag = _bag(demo_log, tmp_path / "dup", one_stamp)
    with pytest.warns(DataWarning) as caught:
        r = _import(bag, tmp_path / "dup.mcap")
    assert r.duplicate_keyframes == 4 and len(r.poses) == 1
    assert r.duplicate_transforms >= 1  # exact repeats are counted, not warned about
    said = [str(w.message) for w in caught]
    assert any("/keyframe: 5 keyframe marks but 1 distinct stamp(s): 4 mark(s) repeat the "
               "stamp of another (t = " in m for m in said), said
    assert any("1 transform(s) 'fr3_link0' -> 'fr3_hand' repeat the stamp of an earlier one"
               in m and "1 with another value" in m for m in said), said
    assert list(r.warnings) == said

    # the CLI prints them once, as warnings, and still imports the bag
    from kflog.ros2 import BagLayout

    lay = BagLayout()
    assert main(["import", "ros2", str(bag), "--out", str(tmp_path / "cli"), "--task",
                 "close-box-1", "--cloud-topic", lay.cloud_topic, "--keyframe-topic",
                 lay.keyframe_topic, "--ee-frame", lay.ee_frame, "--object-frame",
                 lay.object_frame]) == 0
    err = capsys.readouterr().err
    assert err.count("kflog import: warning: ") == 2 and "DataWarning" not in err
