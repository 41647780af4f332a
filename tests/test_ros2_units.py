"""The parts of the rosbag2 import: tf buffer, PointCloud2 layouts, keyframe marks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from kflog.errors import InputError
from kflog.ros2.bag import header_stamp_ns, typestore
from kflog.ros2.keyframes import find_marks
from kflog.ros2.pointcloud2 import CLOUD_LAYOUTS, decode, encode, header
from kflog.ros2.tf_buffer import TfBuffer, slerp

TYPES = typestore()
S = 1_000_000_000


def _quat(axis: str, deg: float) -> np.ndarray:
    return Rotation.from_euler(axis, deg, degrees=True).as_quat()


def _chain_buffer() -> TfBuffer:
    """base -> hand (dynamic, 2 stamps) -> tcp (static), base -> cam (static) -> tag (static)."""
    tf = TfBuffer("test.bag")
    tf.add("base", "hand", 10 * S, [0.0, 0.0, 0.5], _quat("z", 0), static=False)
    tf.add("base", "hand", 11 * S, [0.2, 0.0, 0.5], _quat("z", 90), static=False)
    tf.add("hand", "/tcp", 0, [0.0, 0.0, 0.1], _quat("x", 180), static=True)
    tf.add("base", "cam", 0, [1.0, 0.0, 1.0], _quat("y", 45), static=True)
    tf.add("cam", "tag", 0, [0.0, 0.1, 0.8], _quat("x", 30), static=True)
    return tf


def _m(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(q).as_matrix()
    m[:3, 3] = p
    return m


def test_lookup_interpolates_a_chain_linearly_and_by_slerp():
    tf = _chain_buffer()
    assert tf.chain("tag", "tcp") == ["tag", "cam", "base", "hand", "tcp"]
    t = np.array([10 * S, 10 * S + S // 4, 10 * S + S // 2, 11 * S])
    got = tf.lookup("tag", "tcp", t)
    s = np.array([0.0, 0.25, 0.5, 1.0])
    hand_q = Slerp([0, 1], Rotation.from_quat([_quat("z", 0), _quat("z", 90)]))(s).as_quat()
    base_cam, cam_tag = _m([1, 0, 1], _quat("y", 45)), _m([0, 0.1, 0.8], _quat("x", 30))
    hand_tcp = _m([0, 0, 0.1], _quat("x", 180))
    for i in range(len(t)):
        base_hand = _m([0.2 * s[i], 0, 0.5], hand_q[i])
        want = np.linalg.inv(base_cam @ cam_tag) @ base_hand @ hand_tcp
        np.testing.assert_allclose(got[i], want, atol=1e-12)
    np.testing.assert_allclose(tf.lookup("tcp", "tag", 10 * S), np.linalg.inv(got[0]),
                               atol=1e-12)
    assert tf.span("tag", "tcp") == (10 * S, 11 * S) and tf.span("tag", "cam") is None
    assert tf.root("tcp") == "base" and tf.is_static("tcp") and not tf.is_static("hand")


def test_lookup_refuses_to_extrapolate_beyond_the_tolerance():
    tf = _chain_buffer()
    with pytest.raises(InputError, match=r"test.bag: /tf: no transform base -> hand at t = "
                       r"9000000000 ns; the bag has it from 10000000000 to 11000000000 ns"):
        tf.lookup("base", "tcp", 9 * S)
    held = TfBuffer("b", tolerance_ns=S // 2)
    held.add("a", "b", 10 * S, [1.0, 0, 0], _quat("z", 0), static=False)
    held.add("a", "b", 11 * S, [2.0, 0, 0], _quat("z", 0), static=False)
    assert held.lookup("a", "b", 11 * S + S // 4)[0, 3] == pytest.approx(2.0)
    with pytest.raises(InputError, match="no transform a -> b"):
        held.lookup("a", "b", 12 * S)


def test_tf_errors_name_the_frames():
    tf = _chain_buffer()
    with pytest.raises(InputError, match=r"frame 'fr3_hand' is not in /tf or /tf_static; known "
                       r"frames: base, cam, hand, tag, tcp"):
        tf.lookup("base", "fr3_hand", 10 * S)
    tf.add("world", "other", 0, [0, 0, 0], _quat("z", 0), static=True)
    with pytest.raises(InputError, match=r"'tag' and 'other' are not connected .* below 'base', "
                       r"'other' below 'world'"):
        tf.lookup("tag", "other", 10 * S)
    with pytest.raises(InputError, match=r"frame 'tag' has two parents, 'cam' and 'base'"):
        tf.add("base", "tag", 0, [0, 0, 0], _quat("z", 0), static=True)
    with pytest.raises(InputError, match="on both /tf and /tf_static"):
        tf.add("base", "hand", 0, [0, 0, 0], _quat("z", 0), static=True)


def test_slerp_takes_the_short_way_and_matches_scipy():
    q0, q1 = _quat("y", 10), -_quat("y", 170)  # the same as +170 deg, stored flipped
    got = slerp(np.stack([q0] * 3), np.stack([q1] * 3), np.array([0.0, 0.5, 1.0]))
    want = Slerp([0, 1], Rotation.from_quat([q0, q1]))([0.0, 0.5, 1.0])
    assert np.allclose(np.abs(np.sum(got * want.as_quat(), axis=1)), 1.0)


def _cloud(fields: list[tuple[str, int, int]], step: int, rows: np.ndarray, width: int,
           height: int = 1, row_pad: int = 0) -> object:
    pf = TYPES.types["sensor_msgs/msg/PointField"]
    data = np.concatenate([np.concatenate([r, np.zeros(row_pad, np.uint8)])
                           for r in rows.reshape(height, -1)])
    return TYPES.types["sensor_msgs/msg/PointCloud2"](
        header=header(TYPES, 5 * S + 7, "cam"), height=height, width=width,
        fields=[pf(name=n, offset=o, datatype=d, count=1) for n, o, d in fields],
        is_bigendian=False, point_step=step, row_step=step * width + row_pad, data=data,
        is_dense=False)


def test_decode_reads_separate_rgb_bytes_row_padding_and_float64():
    n = 6
    rec = np.zeros(n, dtype=np.dtype({"names": ["x", "y", "z", "r", "g", "b"],
                                      "formats": ["<f8", "<f8", "<f8", "u1", "u1", "u1"],
                                      "offsets": [0, 8, 16, 24, 25, 26], "itemsize": 32}))
    pts = np.arange(n * 3, dtype=float).reshape(n, 3) / 10
    pts[4] = np.nan
    for i, c in enumerate("xyz"):
        rec[c] = pts[:, i]
    rec["r"], rec["g"], rec["b"] = 10, 20, 30
    msg = _cloud([("x", 0, 8), ("y", 8, 8), ("z", 16, 8), ("r", 24, 2), ("g", 25, 2),
                  ("b", 26, 2)], 32, np.frombuffer(rec.tobytes(), np.uint8), width=3, height=2,
                 row_pad=5)
    c = decode(msg, "bag: /points")
    assert (c.width, c.height, c.n_dropped, c.frame_id, c.stamp_ns) == (3, 2, 1, "cam",
                                                                        5 * S + 7)
    np.testing.assert_allclose(c.points, pts[np.isfinite(pts).all(1)])
    assert (c.colors == [10, 20, 30, 255]).all()


@pytest.mark.parametrize("layout", sorted(CLOUD_LAYOUTS))
def test_every_export_layout_decodes_back(layout):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(12, 3)).astype(np.float32)
    pts[3] = np.nan
    colors = rng.integers(0, 256, size=(12, 4)).astype(np.uint8)
    msg = encode(TYPES, pts, colors, layout=CLOUD_LAYOUTS[layout], frame_id="cam", stamp=S,
                 width=4, height=3)
    raw = TYPES.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2")
    assert header_stamp_ns(raw) == S
    c = decode(TYPES.deserialize_cdr(raw, "sensor_msgs/msg/PointCloud2"), "t")
    ok = np.isfinite(pts).all(1)
    np.testing.assert_array_equal(c.points, pts[ok])
    if "rgb" in layout:
        np.testing.assert_array_equal(c.colors[:, :3], colors[ok, :3])
        assert (c.colors[:, 3] == (colors[ok, 3] if layout == "xyzrgba" else 255)).all()
    else:
        assert c.colors is None


def test_decode_errors_name_the_field_and_value():
    pts = np.zeros((4, 3), np.float32)
    msg = encode(TYPES, pts, None, layout=CLOUD_LAYOUTS["xyz"], frame_id="cam", stamp=S)
    pf = TYPES.types["sensor_msgs/msg/PointField"]
    bad = type(msg)(**{**msg.__dict__, "fields": [pf(name="x", offset=0, datatype=7, count=1),
                                                   pf(name="y", offset=4, datatype=7, count=1)]})
    with pytest.raises(InputError, match=r"bag: /pts: the cloud has no z field\(s\); its fields "
                       r"are x \(FLOAT32\), y \(FLOAT32\)"):
        decode(bad, "bag: /pts")
    short = type(msg)(**{**msg.__dict__, "data": msg.data[:20]})
    with pytest.raises(InputError, match=r"declares 1 x 4 points of 12 bytes .* holds 20 bytes"):
        decode(short, "bag: /pts")
    wide = type(msg)(**{**msg.__dict__, "point_step": 10})
    with pytest.raises(InputError, match=r"field 'z' \(offset 8, 4 bytes\) does not fit in "
                       r"point_step 10"):
        decode(wide, "bag: /pts")
    be = encode(TYPES, pts, None, layout=CLOUD_LAYOUTS["xyz"], frame_id="cam", stamp=S,
                big_endian=True)
    with pytest.raises(InputError, match="big-endian"):
        decode(be, "bag: /pts")


def _joy(t: int, buttons: list[int]) -> tuple[int, object]:
    return t + 1000, TYPES.types["sensor_msgs/msg/Joy"](
        header=header(TYPES, t, "joy"), axes=np.zeros(2, np.float32),
        buttons=np.asarray(buttons, np.int32))


def test_joy_marks_presses_of_one_button_only():
    msgs = [_joy(1 * S, [0, 0]), _joy(2 * S, [0, 1]), _joy(3 * S, [0, 1]),  # held: one press
            _joy(4 * S, [1, 0]), _joy(5 * S, [1, 1]), _joy(6 * S, [0, 0]), _joy(7 * S, [0, 1])]
    m = find_marks(msgs, "sensor_msgs/msg/Joy", button=1, where="b: /joy")
    np.testing.assert_array_equal(m.times_ns, [2 * S, 5 * S, 7 * S])
    assert (m.clock, m.poses, m.n_messages) == ("header", None, 7)


def test_bool_and_unstamped_marks():
    b = TYPES.types["std_msgs/msg/Bool"]
    m = find_marks([(1 * S, b(data=True)), (2 * S, b(data=False)), (3 * S, b(data=True))],
                   "std_msgs/msg/Bool", button=None, where="b: /kf")
    np.testing.assert_array_equal(m.times_ns, [1 * S, 3 * S])
    assert m.clock == "receive"
    unstamped = find_marks([_joy(0, [1])], "sensor_msgs/msg/Joy", button=0, where="b")
    np.testing.assert_array_equal(unstamped.times_ns, [1000])  # receive time
    assert unstamped.clock == "receive"
    with pytest.raises(InputError, match="--keyframe-button 0 needs a sensor_msgs/msg/Joy"):
        find_marks([], "std_msgs/msg/Bool", button=0, where="b: /kf")


def test_version_1_session_reads_without_origin_and_source(tmp_path):
    import json

    from mcap.writer import Writer as McapWriter

    import schemas as s
    from kflog.constants import SESSION_METADATA, Topic
    from kflog.log import SCHEMA_VERSION_KEY, LogReader, file_descriptor_set, message_class

    class SessionInfo(s.KflogMessage):  # version 1: before time_origin_ns and source
        schema_name = "kflog.SessionInfo"
        kind: str = "demonstration"
        task: str
        object_name: str
        teacher: str = ""
        robot: str = "franka_panda_sim"
        seed: int = 0
        software_version: str
        frames: s.FrameNames = s.FrameNames()
        demo_index: int | None = None
        notes: str = ""

    assert list(SessionInfo.model_fields) == list(s.SessionInfo.model_fields)[:-2]
    old = SessionInfo(task="close-box-1", object_name="box1", software_version="0.0.9")
    path = tmp_path / "v1.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start()
        w.add_metadata(SESSION_METADATA, {"json": old.model_dump_json(),
                                          SCHEMA_VERSION_KEY: "1"})
        sid = w.register_schema("kflog.SessionInfo", "protobuf",
                                file_descriptor_set(SessionInfo).SerializeToString())
        cid = w.register_channel(Topic.SESSION, "protobuf", sid, {SCHEMA_VERSION_KEY: "1"})
        pb = message_class(SessionInfo)(**json.loads(old.model_dump_json(exclude={"frames"})))
        w.add_message(cid, 0, pb.SerializeToString(), 0)
        w.finish()
    r = LogReader(path)
    assert r.session.task == "close-box-1" and r.session.software_version == "0.0.9"
    assert r.session.time_origin_ns == 0 and r.session.source is None
    (m,) = [m.message for m in r.messages(Topic.SESSION)]
    assert m.time_origin_ns == 0 and m.source is None and m.object_name == "box1"


def test_export_camera_is_the_simulated_cameras_model():
    from kflog.ros2 import scene
    from kflog.sim import CameraConfig

    cam = CameraConfig()
    assert scene.FOV_V_DEG == cam.fov_v_deg
    assert scene.CAMERA_RANGE == (cam.min_range, cam.max_range)


def test_subsample_keeps_slow_streams_and_thins_fast_ones_to_10_hz():
    from kflog.ros2.importer import subsample

    jittered = np.array([0, 99, 201, 299, 400]) * 1_000_000  # 10 Hz with jitter: all kept
    np.testing.assert_array_equal(subsample(jittered), np.arange(5))
    fast = np.arange(0, 2 * S + 1, S // 100)  # 100 Hz for 2 s
    kept = fast[subsample(fast)]
    assert len(kept) == 21 and kept[0] == 0 and kept[-1] == 2 * S
    assert np.all(np.diff(kept) == S // 10)
    assert len(subsample(np.array([5]))) == 1 and len(subsample(np.array([], int))) == 0


def test_bag_transforms_keep_bag_names_static_at_0_and_link_world_to_the_base():
    from kflog.ros2.importer import bag_transforms

    tf = TfBuffer("test.bag")
    tf.add("map", "base", 0, [1.0, 0.0, 0.0], _quat("z", 90), static=True, topic="/tf_static")
    for k in range(101):  # 100 Hz for 1 s, the first stamp 0.2 s before the log's time 0
        tf.add("base", "hand", 9 * S + 8 * S // 10 + k * S // 100, [0.01 * k, 0, 0.5],
               _quat("z", k), static=False)
    tf.add("base", "camera", 0, [0.0, 0.0, 1.0], _quat("y", 45), static=True,
           topic="/tf_static")
    tf.add("camera", "object", 10 * S, [0.0, 0.0, 0.7], _quat("x", 0), static=False)
    tf.add("hand", "pose_topic (PoseStamped)", 10 * S, [0, 0, 0], _quat("x", 0),
           static=False, topic="/ee_pose")
    rows = bag_transforms(tf, "base", 10 * S, 10 * S)
    edges: dict[tuple[str, str], list[int]] = {}
    for t, m in rows:
        edges.setdefault((m.parent_frame_id, m.child_frame_id), []).append(t)
    # kflog's frame names (camera, object) get the prefix; the PoseStamped edge is left out
    assert set(edges) == {("map", "base"), ("base", "hand"), ("base", "ros2/camera"),
                          ("ros2/camera", "ros2/object"), ("world", "map")}
    assert edges[("map", "base")] == [0] and edges[("base", "ros2/camera")] == [0]
    hand = edges[("base", "hand")]
    assert hand[0] == 0 and hand[-1] == 8 * S // 10 and np.all(np.diff(hand) == S // 10)
    assert edges[("ros2/camera", "ros2/object")] == [0]
    # world -> map places the base frame at kflog's world
    link = next(m for _, m in rows if m.child_frame_id == "map")
    want = np.linalg.inv(_m(np.array([1.0, 0.0, 0.0]), _quat("z", 90)))
    np.testing.assert_allclose(_m(np.array(link.translation), np.array(link.rotation)), want,
                               atol=1e-12)
    # a bag whose base frame is its root called "world" is kflog's world: no link
    tf2 = TfBuffer("test.bag")
    tf2.add("world", "hand", 10 * S, [0, 0, 0.5], _quat("z", 0), static=False)
    assert [(m.parent_frame_id, m.child_frame_id) for _, m in bag_transforms(
        tf2, "world", 10 * S, 10 * S)] == [("world", "hand")]


def test_validation_errors_are_described_once_for_skills_and_configs(tmp_path):
    import pydantic

    from kflog.errors import describe_validation_error
    from kflog.ros2.config import ImportConfig, load_config

    with pytest.raises(pydantic.ValidationError) as info:
        ImportConfig.model_validate({"crop_min": [0, 1], "max_cloud_gap_s": -1})
    text = describe_validation_error(info.value, "rig.yaml")
    assert text.splitlines() == [
        "rig.yaml: field crop_min: List should have at least 3 items after validation, not 2",
        "rig.yaml: field max_cloud_gap_s: Input should be greater than 0 (got -1)"]
    bad = tmp_path / "many.json"
    bad.write_text('{"a": 1, "b": 2, "c": 3, "d": 4, "e": 5, "f": 6, "g": 7}')
    with pytest.raises(InputError) as info:
        load_config(bad)
    lines = str(info.value).splitlines()
    assert len(lines) == 6 and lines[0] == f"{bad}: field a: Extra inputs are not permitted " \
        "(got 1)" and lines[-1] == "... and 2 more error(s)"
