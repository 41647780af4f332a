"""`kflog import ros2` / `kflog export ros2` on real rosbag2 bags written by rosbags in tmp_path.

The oracle: demonstrations recorded in simulation, exported as bags with a real rig's
topics (tf chains, PointCloud2 with a table plane, PoseStamped, Joy, ...), imported back
and compared with the original logs; a skill learned from the imported logs is executed
in the simulation.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kflog.app.cli import main
from kflog.app.pipeline import learn_skill_from_logs
from kflog.constants import Topic
from kflog.errors import InputError
from kflog.execution.execute import execute_skill
from kflog.log import LogReader
from kflog.ros2 import (
    BagLayout,
    ImportConfig,
    ImportOptions,
    export_log,
    import_bag,
    import_bags,
    load_config,
)
from kflog.ros2.bag import Bag
from kflog.ros2.exporter import DEFAULT_EPOCH_NS
from kflog.ros2.pointcloud2 import decode
from kflog.ros2.tf_buffer import TfBuffer, read_tf
from kflog.sim import PandaTaskEnv, learning_camera
from kflog.skill import load_skill
from kflog.skill.demos import read_demonstration
from replay.rrd_read import read_rrd

pytestmark = pytest.mark.slow

TASK = "close-box-1"
S = 1_000_000_000
#: A second rig: older Panda names, a Kinect-style optical frame and another tag.
PANDA = BagLayout(base_frame="panda_link0", hand_frame="panda_hand", ee_frame="panda_hand_tcp",
                  camera_frame="camera_link", optical_frame="camera_depth_optical_frame",
                  object_frame="tag36h11:3", cloud_topic="/camera/depth_registered/points",
                  ee_topic="/panda/current_pose", keyframe_topic="/joy", keyframes="joy",
                  joy_button=3, cloud_layout="xyzrgb-padded", organised=True,
                  camera_width=80, camera_height=60)


@pytest.fixture(scope="module")
def demos(recorded_demos) -> list[Path]:
    """Six expert demonstrations of close-box-1 at the learning camera (80 x 60), seed 0
    (recorded once per test run, conftest.py; read only)."""
    return recorded_demos(TASK, 0)


@pytest.fixture(scope="module")
def sim_eps() -> float:
    """The clustering radius the simulation segments 80 x 60 clouds with."""
    with PandaTaskEnv(TASK, camera=learning_camera()) as env:
        return env.segmentation.cluster_eps


def _opts(layout: BagLayout, **kw: object) -> ImportOptions:
    args = dict(task=TASK, cloud_topic=layout.cloud_topic, keyframe_topic=layout.keyframe_topic,
                object_frame=layout.object_frame, ee_frame=layout.ee_frame,
                keyframe_button=layout.joy_button if layout.keyframes == "joy" else None)
    args.update(kw)
    return ImportOptions(**args)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (deg) between quaternion rows of a and b, shape (n,)."""
    return np.degrees((Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude())


def _measured(log: Path, times: np.ndarray) -> np.ndarray:
    """The original log's measured EE poses (n, 7) at the given log times."""
    ee = {m.log_time_ns: m.message.pose.to_array() for m in LogReader(log).messages(
        Topic.EE_POSE)}
    return np.stack([ee[int(t)] for t in times])


def _errors(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Max position error (mm) and max orientation error (deg) between pose rows."""
    return (float(np.linalg.norm(a[:, :3] - b[:, :3], axis=1).max() * 1000),
            float(_angle_deg(a[:, 3:], b[:, 3:]).max()))


def test_round_trip_keeps_keyframes_clouds_times_and_learns_a_working_skill(
        demos, sim_eps, tmp_path):
    layout = BagLayout(camera_width=80, camera_height=60)
    bags = [export_log(d, tmp_path / f"bag{i}", layout=layout).bag for i, d in enumerate(demos)]
    cfg = ImportConfig(segmentation={"cluster_eps": sim_eps})
    results = import_bags(bags, tmp_path / "imported", _opts(layout, config=cfg))
    assert all(not isinstance(r, Exception) for r in results), results
    for demo, r in zip(demos, results, strict=True):
        orig, new = read_demonstration(demo), read_demonstration(r.log)
        assert r.log == tmp_path / "imported" / f"{r.bag.name}.mcap"
        pos_mm, ang_deg = _errors(orig.poses, new.poses)
        assert pos_mm < 1.0 and ang_deg < 0.5, (pos_mm, ang_deg)
        # the source's epoch times: time_origin + log time is the bag's stamp of the keyframe
        session = LogReader(r.log).session
        np.testing.assert_array_equal(session.time_origin_ns + new.times_ns,
                                      DEFAULT_EPOCH_NS + orig.times_ns)
        np.testing.assert_array_equal(r.times_ns, DEFAULT_EPOCH_NS + orig.times_ns)
        # re-segmenting the exported scene (object + table plane) gives the object back
        for a, b in zip(orig.clouds, new.clouds, strict=True):
            assert a.shape == b.shape
            np.testing.assert_allclose(np.sort(a, axis=0), np.sort(b, axis=0), atol=1e-5)
    assert pos_mm < 1e-6 and ang_deg < 1e-6  # measured: exact to float rounding
    skill_path = tmp_path / "skill.json"
    learn_skill_from_logs([r.log for r in results], out=skill_path,
                          learn_log=tmp_path / "skill.learn.mcap")
    run = execute_skill(load_skill(skill_path), seed=0)
    assert run.task_success and run.progress > 0.95
    # the learn log says which robot recorded the demonstrations
    robot = LogReader(results[0].log).session.robot
    assert robot != "franka_panda_sim"
    assert LogReader(tmp_path / "skill.learn.mcap").session.robot == robot


def test_imported_log_keeps_provenance_tf_and_streams(demos, tmp_path):
    layout = BagLayout()
    bag = export_log(demos[0], tmp_path / "bag", layout=layout).bag
    r = import_bag(bag, tmp_path / "demo.mcap", _opts(layout), demo_index=3)
    reader = LogReader(r.log)
    s, src = reader.session, reader.session.source
    assert s.kind == "demonstration" and s.task == TASK and s.object_name == "box1"
    assert s.demo_index == 3 and s.frames.end_effector == "fr3_hand_tcp"
    assert (src.path, src.storage, src.cloud_topic, src.keyframe_topic) == (
        str(bag.resolve()), "mcap", layout.cloud_topic, "/keyframe")
    assert (src.base_frame, src.object_frame, src.ee_frame, src.cloud_frame) == (
        "fr3_link0", "tag36h11:0", "fr3_hand_tcp", "camera_color_optical_frame")
    assert (src.keyframe_type, src.keyframe_time, src.keyframe_pose, src.object_pose) == (
        "geometry_msgs/msg/PoseStamped", "header", "message", "tf")
    assert s.time_origin_ns == DEFAULT_EPOCH_NS and "2024-01-01T00:00:00" in s.notes
    # /tf: world -> object is the recording's, world -> camera the task's camera position
    tfs = {m.message.child_frame_id: m.message for m in reader.messages(Topic.TF)}
    orig_tf = next(iter(LogReader(demos[0]).messages(Topic.TF))).message
    np.testing.assert_allclose(tfs["object"].translation, orig_tf.translation, atol=1e-9)
    cam = np.asarray(tfs["camera"].translation) - np.asarray(orig_tf.translation)
    np.testing.assert_allclose(cam, [0.4, -0.65, 0.45], atol=1e-9)
    # the 10 Hz EE stream is the original's measured one
    counts = {t: i.count for t, i in reader.topics.items()}
    orig_ee = list(LogReader(demos[0]).messages(Topic.EE_POSE))
    assert counts[Topic.EE_POSE] == len(orig_ee) and counts[Topic.KEYFRAME] == 5
    new_ee = np.stack([m.message.pose.to_array() for m in reader.messages(Topic.EE_POSE)])
    pos_mm, ang_deg = _errors(np.stack([m.message.pose.to_array() for m in orig_ee]), new_ee)
    assert pos_mm < 1e-6 and ang_deg < 1e-6
    assert counts[Topic.OBJECT_CLOUD] >= 10  # 2 Hz over ~6 s
    assert read_demonstration(r.log).clouds[0].shape[0] > 100


def _log_tf(log: Path) -> tuple[TfBuffer, dict[tuple[str, str], list[int]]]:
    """The imported log's /tf as a buffer (edges written once at t = 0 are static), and
    the log times of each (parent, child)."""
    times: dict[tuple[str, str], list[int]] = {}
    rows = []
    for m in LogReader(log).messages(Topic.TF):
        tf = m.message
        times.setdefault((tf.parent_frame_id, tf.child_frame_id), []).append(m.log_time_ns)
        rows.append((m.log_time_ns, tf))
    buf = TfBuffer(str(log))
    for t, tf in rows:
        static = times[(tf.parent_frame_id, tf.child_frame_id)] == [0]
        buf.add(tf.parent_frame_id, tf.child_frame_id, t, np.asarray(tf.translation),
                np.asarray(tf.rotation), static=static)
    return buf, times


def test_imported_log_keeps_the_bags_tf_and_views_and_learns(demos, tmp_path, capsys):
    layout = BagLayout()
    bag = export_log(demos[0], tmp_path / "bag", layout=layout).bag
    with Bag(bag) as b:
        n_tf = sum(1 for _ in b.messages(["/tf"]))
    r = import_bag(bag, tmp_path / "demo.mcap", _opts(layout))
    tf, times = _log_tf(r.log)
    # kflog's own two transforms, the bag's five edges with their names, and the link
    # world -> fr3_link0 (kflog's world is the base frame)
    assert set(times) == {
        ("world", "object"), ("world", "camera"), ("world", "fr3_link0"),
        ("fr3_hand", "fr3_hand_tcp"), ("fr3_link0", "camera_link"),
        ("camera_link", "camera_color_optical_frame"), ("fr3_link0", "fr3_hand"),
        ("camera_color_optical_frame", "tag36h11:0")}
    for static in [("world", "object"), ("world", "camera"), ("world", "fr3_link0"),
                   ("fr3_hand", "fr3_hand_tcp"), ("fr3_link0", "camera_link")]:
        assert times[static] == [0]
    # the bag publishes /tf at 10 Hz, so every dynamic sample is kept, at its stamp
    origin = LogReader(r.log).session.time_origin_ns
    with Bag(bag) as b:
        stamps = [int(ts.header.stamp.sec) * S + ts.header.stamp.nanosec
                  for _, _, msg in b.messages(["/tf"]) for ts in msg.transforms
                  if ts.child_frame_id == "fr3_hand"]
    assert times[("fr3_link0", "fr3_hand")] == [s - origin for s in stamps]
    assert len(stamps) == n_tf
    # the bag's chain in the log gives the EE poses at the keyframes, and world -> object
    demo = read_demonstration(r.log)
    ee = tf.lookup("tag36h11:0", "fr3_hand_tcp", demo.times_ns)
    got = np.concatenate([ee[:, :3, 3], Rotation.from_matrix(ee[:, :3, :3]).as_quat()], 1)
    assert max(_errors(_measured(r.log, demo.times_ns), got)) < 1e-6
    np.testing.assert_allclose(tf.lookup("world", "tag36h11:0", int(demo.times_ns[0])),
                               tf.lookup("world", "object", 0), atol=1e-9)
    # kflog view shows the bag's frames nested in 3D; kflog learn reads the log
    rrd_path = tmp_path / "view.rrd"
    assert main(["view", str(r.log), "--out", str(rrd_path)]) == 0
    rrd = read_rrd(rrd_path)
    hand = rrd["/demo/world/fr3_link0/fr3_hand"]
    assert len(hand.series("Transform3D:translation", "sim_time")) == len(stamps)
    assert "/demo/world/fr3_link0/camera_link/camera_color_optical_frame/tag36h11_0" in rrd
    assert "/demo/world/object/demo_keyframe_cloud" in rrd
    assert main(["learn", str(r.log), "--out", str(tmp_path / "skill.json")]) == 0
    capsys.readouterr()


def test_provenance_records_the_absolute_bag_path(bag, tmp_path, monkeypatch):
    monkeypatch.chdir(bag.parent)
    r = import_bag(Path(bag.name), tmp_path / "demo.mcap", _opts(BagLayout()))
    assert LogReader(r.log).session.source.path == str(bag.resolve())


def test_sqlite3_bags_and_single_storage_files(demos, tmp_path):
    layout = BagLayout()
    orig = read_demonstration(demos[1]).poses
    db = export_log(demos[1], tmp_path / "db", storage="sqlite3", layout=layout)
    mc = export_log(demos[1], tmp_path / "mc", storage="mcap", layout=layout)
    assert db.storage_file.suffix == ".db3" and mc.storage_file.suffix == ".mcap"
    for i, source in enumerate([db.bag, db.storage_file, mc.storage_file]):
        r = import_bag(source, tmp_path / f"out{i}.mcap", _opts(layout))
        assert LogReader(r.log).session.source.storage == ("sqlite3" if i < 2 else "mcap")
        assert max(_errors(orig, r.poses)) < 1e-6


def test_pose_stamped_ee_topic_with_header_keyframes(demos, tmp_path):
    layout = BagLayout(keyframes="header")
    bag = export_log(demos[0], tmp_path / "bag", layout=layout).bag
    # no tf is needed for the EE: its PoseStamped is in the base frame, the tag on /tf
    r = import_bag(bag, tmp_path / "demo.mcap",
                   _opts(layout, ee_frame=None, ee_topic=layout.ee_topic))
    src = LogReader(r.log).session.source
    assert (src.ee_topic, src.keyframe_pose, src.keyframe_time) == (layout.ee_topic, "ee",
                                                                    "header")
    # a Header keyframe takes the EE's pose at its stamp: the measured pose of the log
    orig = read_demonstration(demos[0])
    pos_mm, ang_deg = _errors(_measured(demos[0], orig.times_ns), r.poses)
    assert pos_mm < 1.0 and ang_deg < 0.5, (pos_mm, ang_deg)


def test_another_rig_tf_chain_joy_button_and_organised_rgb_cloud_with_nans(demos, tmp_path):
    bag = export_log(demos[2], tmp_path / "panda", layout=PANDA).bag
    with Bag(bag) as b:
        assert b.topics["/joy"] == "sensor_msgs/msg/Joy"
        _, _, msg = next(b.messages([PANDA.cloud_topic]))
        cloud = decode(msg, "test")
    assert (msg.height, msg.width, msg.point_step) == (60, 80, 32) and not msg.is_dense
    assert cloud.n_dropped > 0 and cloud.colors is not None
    assert len(cloud.points) + cloud.n_dropped == 80 * 60
    # no --base-frame: the root of the object's tree (panda_link0) becomes kflog's world
    r = import_bag(bag, tmp_path / "panda.mcap", _opts(PANDA))
    reader = LogReader(r.log)
    src = reader.session.source
    assert (src.base_frame, src.keyframe_button, src.keyframe_pose) == ("panda_link0", 3, "ee")
    chain = ["tag36h11:3", "camera_depth_optical_frame", "camera_link", "panda_link0",
             "panda_hand", "panda_hand_tcp"]
    with Bag(bag) as b:
        assert read_tf(b).chain("tag36h11:3", "panda_hand_tcp") == chain
    orig = read_demonstration(demos[2])
    pos_mm, ang_deg = _errors(_measured(demos[2], orig.times_ns), r.poses)
    assert pos_mm < 1.0 and ang_deg < 0.5, (pos_mm, ang_deg)
    assert len(r.poses) == len(orig.poses)  # one keyframe per press, none per release
    kf_cloud = next(iter(reader.messages(Topic.KEYFRAME_CLOUD))).message
    assert kf_cloud.colors is not None and np.isfinite(kf_cloud.points).all()
    tf = {m.message.child_frame_id: m.message for m in reader.messages(Topic.TF)}
    assert tf["object"].translation == pytest.approx([0.55, 0.0, 0.0], abs=1e-9)


def test_empty_keyframe_messages_use_the_receive_time(demos, tmp_path):
    layout = BagLayout(keyframes="empty", latency_ns=3_000_000)
    bag = export_log(demos[0], tmp_path / "bag", layout=layout).bag
    r = import_bag(bag, tmp_path / "demo.mcap", _opts(layout))
    assert LogReader(r.log).session.source.keyframe_time == "receive"
    orig = read_demonstration(demos[0])
    np.testing.assert_array_equal(r.times_ns, DEFAULT_EPOCH_NS + orig.times_ns + 3_000_000)
    # 3 ms later the arm is holding the keyframe: still within 1 mm of the measured pose
    pos_mm, ang_deg = _errors(_measured(demos[0], orig.times_ns), r.poses)
    assert pos_mm < 1.0 and ang_deg < 0.5


# ---------------------------------------------------------------------------- errors
@pytest.fixture(scope="module")
def bag(demos, tmp_path_factory) -> Path:
    """One exported bag with the default layout."""
    return export_log(demos[0], tmp_path_factory.mktemp("bag") / "demo0").bag


def _fails(bag: Path, tmp_path: Path, *parts: str, **kw: object) -> str:
    with pytest.raises(InputError) as info:
        import_bag(bag, tmp_path / "x.mcap", _opts(BagLayout(), **kw))
    text = str(info.value)
    for p in parts:
        assert p in text, text
    assert not (tmp_path / "x.mcap").exists()
    return text


def test_missing_topic_lists_the_bags_topics(bag, tmp_path):
    _fails(bag, tmp_path, str(bag), "--cloud-topic '/points2' is not in the bag",
           "/camera/camera/depth/color/points (sensor_msgs/msg/PointCloud2)",
           "/tf (tf2_msgs/msg/TFMessage)", cloud_topic="/points2")
    _fails(bag, tmp_path, "--ee-topic '/tf' is tf2_msgs/msg/TFMessage; expected "
           "geometry_msgs/msg/PoseStamped", ee_topic="/tf")


def test_tf_as_keyframe_topic_is_refused_naming_the_flag(bag, tmp_path):
    for topic in ("/tf", "/tf_static"):
        _fails(bag, tmp_path, f"--keyframe-topic {topic!r}: {topic} carries transforms",
               keyframe_topic=topic)


def test_truncated_bag_and_kflog_log_say_what_is_wrong(demos, bag, tmp_path):
    whole = (bag / f"{bag.name}.mcap").read_bytes()
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(whole[:len(whole) // 2])
    _fails(cut, tmp_path, f"{cut} looks truncated (the recording was not closed",
           f"mcap recover {cut} -o recovered.mcap")
    # a bag folder whose storage file was cut: the error names the file
    folder = tmp_path / "killed_folder"
    folder.mkdir()
    (folder / "metadata.yaml").write_bytes((bag / "metadata.yaml").read_bytes())
    (folder / f"{bag.name}.mcap").write_bytes(whole[:len(whole) // 2])
    _fails(folder, tmp_path, f"{folder / bag.name}.mcap looks truncated")
    # a killed recording whose metadata.yaml was never written
    (folder / "metadata.yaml").unlink()
    _fails(folder, tmp_path, f"{folder}: the bag folder has {bag.name}.mcap but no "
           f"metadata.yaml", f"ros2 bag reindex {folder}")
    _fails(demos[0], tmp_path, f"{demos[0]} is a kflog log, not a ROS 2 bag")
    other = tmp_path / "other.mcap"
    other.write_bytes(b"not an mcap file at all")
    _fails(other, tmp_path, f"{other} is not an MCAP file")


def test_unknown_frame_lists_the_known_frames(bag, tmp_path):
    text = _fails(bag, tmp_path, str(bag), "frame 'panda_hand_tcp' is not in /tf or /tf_static",
                  "known frames: ", ee_frame="panda_hand_tcp")
    for f in ("fr3_link0", "fr3_hand", "fr3_hand_tcp", "camera_color_optical_frame",
              "tag36h11:0"):
        assert f in text


def test_no_transform_at_a_keyframe_time(demos, tmp_path):
    # Empty keyframes are placed at their receive time, here 10 s after every stamp
    layout = BagLayout(keyframes="empty", latency_ns=10 * 10**9)
    bag = export_log(demos[0], tmp_path / "late", layout=layout).bag
    _fails(bag, tmp_path, str(bag), "/tf: no transform camera_color_optical_frame -> tag36h11:0 "
           "at t = 1704067212500000000 ns",
           "the bag has it from ", "(keyframe 1 at t = ", "s into the bag)")


def test_big_endian_cloud_is_refused(demos, tmp_path):
    layout = BagLayout(big_endian=True)
    bag = export_log(demos[0], tmp_path / "be", layout=layout).bag
    _fails(bag, tmp_path, str(bag), layout.cloud_topic, "big-endian (is_bigendian = true)")


def test_no_keyframes(demos, tmp_path):
    layout = replace(PANDA, organised=False)
    bag = export_log(demos[0], tmp_path / "joy", layout=layout).bag
    _fails(bag, tmp_path, str(bag), "no keyframes on /joy (sensor_msgs/msg/Joy)",
           "10 message(s), button 5 never goes from 0 to 1", **_kw(layout, keyframe_button=5))
    _fails(bag, tmp_path, "--keyframe-button 9 but the Joy messages have 8 buttons",
           **_kw(layout, keyframe_button=9))
    _fails(bag, tmp_path, "is sensor_msgs/msg/Joy; say which button",
           **_kw(layout, keyframe_button=None))


def _kw(layout: BagLayout, **kw: object) -> dict:
    out = dict(cloud_topic=layout.cloud_topic, keyframe_topic=layout.keyframe_topic,
               object_frame=layout.object_frame, ee_frame=layout.ee_frame)
    out.update(kw)
    return out


def test_empty_cloud_after_segmentation_names_the_crop_box(bag, tmp_path):
    far = ImportConfig(crop_min=[2.0, 2.0, 0.0], crop_max=[2.5, 2.5, 0.5])
    _fails(bag, tmp_path, str(bag), "/camera/camera/depth/color/points", "(keyframe 1)",
           "is empty after segmentation", "0 in the crop box [2.0, 2.0, 0.0]", config=far)


def test_bad_config_names_file_field_and_value(bag, tmp_path):
    bad = tmp_path / "import.yaml"
    bad.write_text("crop_min: [0.1, 0.2]\nsegmentation: {cluster_eps: -1}\n")
    with pytest.raises(InputError) as info:
        load_config(bad)
    text = str(info.value)
    assert f"{bad}: field crop_min: List should have at least 3 items" in text
    assert f"{bad}: field segmentation.cluster_eps: Input should be greater than 0" in text
    (tmp_path / "typo.json").write_text(json.dumps({"crop_mni": [0, 0, 0]}))
    with pytest.raises(InputError, match=r"typo.json: field crop_mni: Extra inputs"):
        load_config(tmp_path / "typo.json")
    (tmp_path / "broken.yaml").write_text("crop_min: [0.1,\n")
    with pytest.raises(InputError, match=r"broken.yaml: not a valid config file"):
        load_config(tmp_path / "broken.yaml")
    with pytest.raises(InputError, match=r"'my-task' is not one of kflog's .* crop_min and "
                       r"crop_max"):
        import_bag(bag, tmp_path / "x.mcap", _opts(BagLayout(), task="my-task"))


def test_config_object_pose_and_crop_box_for_a_task_kflog_does_not_know(demos, tmp_path):
    # the tag on /tf_static from the base: the config gives the same fixed pose instead
    layout = BagLayout(object_parent="base", object_frame="box")
    bag = export_log(demos[0], tmp_path / "bag", layout=layout).bag
    _fails(bag, tmp_path, "gives 'box' a fixed pose but /tf also has it",
           config=ImportConfig(object_pose={"position": [0.55, 0, 0],
                                            "orientation": [0, 0, 0, 1]}),
           object_frame="box", base_frame="fr3_link0")
    cfg = tmp_path / "rig.yaml"
    cfg.write_text("crop_min: [-0.14, -0.16, -0.02]\ncrop_max: [0.26, 0.16, 0.32]\n"
                   "object_pose: {frame: fr3_link0, position: [0.55, 0, 0], "
                   "orientation: [0, 0, 0, 1]}\nobject_name: shoebox\n")
    r = import_bag(bag, tmp_path / "lab.mcap", _opts(
        layout, task="lab-close-lid", object_frame="shoebox_frame", config=load_config(cfg),
        config_path=str(cfg)))
    s = LogReader(r.log).session
    assert (s.task, s.object_name, s.source.object_pose, s.source.config) == (
        "lab-close-lid", "shoebox", "config", str(cfg))
    assert max(_errors(read_demonstration(demos[0]).poses, r.poses)) < 1e-6


def test_cli_reports_a_bad_bag_and_imports_the_others(bag, tmp_path, capsys):
    other = tmp_path / "not_a_bag"
    other.mkdir()
    args = ["import", "ros2", str(other), str(bag), "--out", str(tmp_path / "imp"), "--task",
            TASK, *BagLayout().import_args()]
    assert main(args) == 1
    out, err = capsys.readouterr()
    assert f"{other}: a folder without metadata.yaml is no rosbag2 bag" in err
    assert "1/2 bags imported" in out and (tmp_path / "imp" / "demo0.mcap").is_file()
    assert len(read_demonstration(tmp_path / "imp" / "demo0.mcap").poses) == 5


def test_cli_export_then_import(demos, tmp_path, capsys):
    out = tmp_path / "bag"
    assert main(["export", "ros2", str(demos[0]), "--out", str(out), "--storage", "sqlite3",
                 "--keyframes", "joy", "--joy-button", "2", "--organised"]) == 0
    text = capsys.readouterr().out
    assert "/tf_static" in text and "--keyframe-button 2" in text
    line = text.strip().splitlines()[-1].split()
    assert line[:4] == ["kflog", "import", "ros2", str(out)]
    line[line.index("--out") + 1] = str(tmp_path / "imp")
    assert main(line[1:]) == 0
    assert "1/1 bags imported" in capsys.readouterr().out
    assert main(["export", "ros2", str(demos[0]), "--out", str(out)]) == 1
    assert "exists" in capsys.readouterr().err


def test_cli_export_with_another_rigs_names_then_the_printed_import(demos, tmp_path, capsys):
    out = tmp_path / "rig"
    names = ["--ee-frame", "ur_tool0", "--object-frame", "box_marker", "--base-frame",
             "ur_base_link", "--cloud-topic", "/zed/points", "--keyframe-topic", "/mark"]
    assert main(["export", "ros2", str(demos[0]), "--out", str(out), *names]) == 0
    text = capsys.readouterr().out
    line = text.strip().splitlines()[-1].split()
    for flag, value in zip(names[::2], names[1::2], strict=True):
        assert line[line.index(flag) + 1] == value
    with Bag(out) as b:
        assert {"/zed/points", "/mark", "/tf", "/tf_static"} <= set(b.topics)
        assert read_tf(b).chain("box_marker", "ur_tool0")[-1] == "ur_tool0"
    line[line.index("--out") + 1] = str(tmp_path / "imp")
    assert main(line[1:]) == 0
    assert "1/1 bags imported" in capsys.readouterr().out
    log = tmp_path / "imp" / "rig.mcap"
    src = LogReader(log).session.source
    assert (src.ee_frame, src.object_frame, src.base_frame, src.cloud_topic,
            src.keyframe_topic) == ("ur_tool0", "box_marker", "ur_base_link", "/zed/points",
                                    "/mark")
    assert max(_errors(read_demonstration(demos[0]).poses,
                       read_demonstration(log).poses)) < 1e-6
    # names that cannot make one tf tree are refused
    assert main(["export", "ros2", str(demos[0]), "--out", str(tmp_path / "bad"),
                 "--ee-frame", "fr3_link0"]) == 1
    assert "the base and ee frames are both 'fr3_link0'" in capsys.readouterr().err
    assert main(["export", "ros2", str(demos[0]), "--out", str(tmp_path / "bad"),
                 "--keyframe-topic", "/tf"]) == 1
    assert "the keyframe and tf topics are both '/tf'" in capsys.readouterr().err


@pytest.mark.parametrize("cmd", [["import", "ros2"], ["export", "ros2"]])
def test_cli_help_has_runnable_examples(cmd, capsys):
    with pytest.raises(SystemExit):
        main([*cmd, "--help"])
    out = capsys.readouterr().out
    assert "kflog export ros2 demos/close-box-1_expert_s0_d00.mcap --out bags/demo0" in out


def test_self_filter_boxes_cut_the_arm_out_at_each_clouds_stamp(bag, tmp_path):
    plain = import_bag(bag, tmp_path / "plain.mcap", _opts(BagLayout()))
    box = {"frame": "fr3_hand_tcp", "lower": [-0.05] * 3, "upper": [0.05] * 3}
    cut = import_bag(bag, tmp_path / "cut.mcap", _opts(
        BagLayout(), config=ImportConfig(self_filter=[box])))
    # the tool is within 5 cm of the box (or its open lid) at every keyframe but the retreat
    assert cut.cloud_points[-1] == plain.cloud_points[-1]
    assert all(c < p for c, p in zip(cut.cloud_points[:4], plain.cloud_points[:4], strict=True))
    demo = read_demonstration(cut.log)
    ee = _measured(cut.log, demo.times_ns)
    for pose, cloud in zip(ee, demo.clouds, strict=True):
        local = (cloud - pose[:3]) @ Rotation.from_quat(pose[3:]).as_matrix()
        assert not np.all(np.abs(local) < 0.05 - 1e-6, axis=1).any()


def test_joint_states_round_trip_through_a_bag(demos, tmp_path, capsys):
    orig = [(m.log_time_ns, m.message) for m in LogReader(demos[0]).messages(Topic.JOINT_STATES)]
    assert len(orig) > 20
    assert main(["export", "ros2", str(demos[0]), "--out", str(tmp_path / "bag")]) == 0
    with Bag(tmp_path / "bag") as b:
        assert b.topics["/joint_states"] == "sensor_msgs/msg/JointState"
        ros = [m for _, _, m in b.messages(["/joint_states"])]
    assert len(ros) == len(orig) and list(ros[0].name) == orig[0][1].names
    np.testing.assert_array_equal(ros[5].position, orig[5][1].positions)
    layout = BagLayout()
    assert main(["import", "ros2", str(tmp_path / "bag"), "--out", str(tmp_path / "in"),
                 "--task", TASK, *layout.import_args(), "--joint-states-topic",
                 "/joint_states"]) == 0
    (log,) = (tmp_path / "in").glob("*.mcap")
    back = [(m.log_time_ns, m.message) for m in LogReader(log).messages(Topic.JOINT_STATES)]
    assert back == orig  # same times (header stamps), names, positions, velocities, efforts
    # a bag recorded faster than 10 Hz is thinned to about 10 Hz, at its own stamps
    fast = [(t, js) for t0, js in orig[:10] for t in (t0, t0 + 25_000_000, t0 + 50_000_000)]
    imp = import_bag(tmp_path / "bag", tmp_path / "x.mcap",
                     _opts(layout, joint_states_topic="/joint_states"))
    assert len(list(LogReader(imp.log).messages(Topic.JOINT_STATES))) == len(orig)
    from kflog.ros2.importer import subsample

    kept = subsample(np.array([t for t, _ in fast], dtype=np.int64))
    assert len(kept) == 10 + 1 and np.all(np.diff(np.array([fast[i][0] for i in kept])) > 0)
    # a missing topic is refused, naming the flag
    with pytest.raises(InputError, match="--joint-states-topic"):
        import_bag(tmp_path / "bag", tmp_path / "y.mcap", _opts(layout, joint_states_topic="/js"))
    capsys.readouterr()
