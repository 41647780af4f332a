"""The camera's images in demonstration logs: at every keyframe and at a low rate, in the
camera's optical frame, back-projecting onto the recorded clouds; off with --images off;
shown in Rerun as a pinhole with its images. Real logs written in tmp_path."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from kflog.app.cli import main
from kflog.constants import Topic
from kflog.log import LogReader
from replay.rrd_read import read_rrd
from replay.view import log_files, new_stream

ARGS = ["record", "--task", "close-box-1", "--demos", "1", "--seed", "3", "--width", "32",
        "--height", "24", "--noise", "0.0015"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("images")
    assert main([*ARGS, "--out", str(d / "on")]) == 0
    assert main([*ARGS, "--out", str(d / "off"), "--images", "off"]) == 0
    return {k: next((d / k).glob("*.mcap")) for k in ("on", "off")}


def _matrix(tf) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(tf.rotation).as_matrix()
    m[:3, 3] = tf.translation
    return m


def test_images_at_every_keyframe_and_at_two_hertz(logs):
    r = LogReader(logs["on"])
    rgb = [(m.log_time_ns, m.message) for m in r.messages(Topic.CAMERA_RGB)]
    depth = [(m.log_time_ns, m.message) for m in r.messages(Topic.CAMERA_DEPTH)]
    kf = [m.log_time_ns for m in r.messages(Topic.KEYFRAME)]
    times = [t for t, _ in rgb]
    assert times == [t for t, _ in depth] and set(kf) <= set(times)
    between = [t for t in times if t not in kf]
    assert between[0] == 0 and np.all(np.diff(between) >= 500_000_000)
    duration = max(m.log_time_ns for m in r.messages(Topic.EE_POSE))
    assert len(between) >= duration / 1e9 * 2 * 0.6  # ~2 Hz between the keyframes
    png = Image.open(io.BytesIO(rgb[0][1].data))
    assert png.format == "PNG" and png.size == (32, 24) and png.mode == "RGB"
    assert np.asarray(png).std() > 5  # a picture, not a blank
    d = depth[0][1]
    assert (d.width, d.height, d.image_encoding, d.step) == (32, 24, "16UC1", 64)
    mm = d.to_array()
    assert mm.dtype == np.uint16 and 400 < np.median(mm[mm > 0]) < 4000  # 0.4-4 m
    (cal,) = [m.message for m in r.messages(Topic.CAMERA_CALIBRATION)]
    assert (cal.width, cal.height, cal.frame_id) == (32, 24, "camera_optical")


def test_depth_back_projects_onto_the_recorded_keyframe_cloud(logs):
    r = LogReader(logs["on"])
    tfs = {(m.message.parent_frame_id, m.message.child_frame_id): _matrix(m.message)
           for m in r.messages(Topic.TF) if m.log_time_ns == 0}
    world_optical = tfs[("world", "camera")] @ tfs[("camera", "camera_optical")]
    world_object = tfs[("world", "object")]
    (cal,) = [m.message for m in r.messages(Topic.CAMERA_CALIBRATION)]
    k = np.asarray(cal.K).reshape(3, 3)
    depth = {m.log_time_ns: m.message.to_array() for m in r.messages(Topic.CAMERA_DEPTH)}
    checked = 0
    for m in r.messages(Topic.KEYFRAME_CLOUD):
        mm = depth[m.log_time_ns].astype(float)
        v, u = np.nonzero(mm > 0)
        z = mm[v, u] / 1000.0
        cam = np.stack([(u - k[0, 2]) * z / k[0, 0], (v - k[1, 2]) * z / k[1, 1], z], axis=1)
        world = cam @ world_optical[:3, :3].T + world_optical[:3, 3]
        cloud = m.message.points.astype(float) @ world_object[:3, :3].T + world_object[:3, 3]
        dist, _ = cKDTree(world).query(cloud)
        assert np.median(dist) < 1e-3 and dist.max() < 5e-3  # mm rounding of the depth
        checked += 1
    assert checked == 5


def test_images_off_and_images_change_nothing_else(logs):
    on, off = LogReader(logs["on"]), LogReader(logs["off"])
    assert not {Topic.CAMERA_RGB, Topic.CAMERA_DEPTH, Topic.CAMERA_CALIBRATION} & set(off.topics)
    # the same demonstration with the same depth noise: recording images draws nothing
    # from the noise generator and steps nothing
    for topic in (Topic.EE_POSE, Topic.JOINT_STATES, Topic.GROUND_TRUTH, Topic.KEYFRAME):
        a = [(m.log_time_ns, m.message) for m in on.messages(topic)]
        b = [(m.log_time_ns, m.message) for m in off.messages(topic)]
        assert a == b and a, topic
    a = [m.message.points for m in on.messages(Topic.OBJECT_CLOUD)]
    b = [m.message.points for m in off.messages(Topic.OBJECT_CLOUD)]
    same = sum(x.shape == y.shape for x, y in zip(a, b, strict=True))
    assert len(a) == len(b) and same >= 0.9 * len(a)  # open3d's RANSAC is not seeded


def test_rerun_shows_the_images_under_a_pinhole(logs, tmp_path):
    rec = new_stream()
    rec.save(tmp_path / "v.rrd")
    (v,) = log_files(rec, [logs["on"]])
    rec.flush()
    rec.disconnect()
    rrd, s = read_rrd(tmp_path / "v.rrd"), v.summary
    (cam,) = s.cameras
    assert cam == f"/{s.run}/world/camera/camera_optical/image"
    pinhole = rrd[cam].static
    assert pinhole["Pinhole:resolution"] == [[32.0, 24.0]]
    n = LogReader(logs["on"]).topics[Topic.CAMERA_RGB].count
    assert len(rrd[f"{cam}/rgb"].rows) == n and rrd[f"{cam}/rgb"].rows[0]["EncodedImage:blob"]
    assert len(rrd[f"{cam}/depth"].rows) == n
    # the optical frame hangs below the camera, a half turn about x
    (row,) = rrd[f"/{s.run}/world/camera/camera_optical"].rows
    np.testing.assert_allclose(row["Transform3D:quaternion"][0], [1, 0, 0, 0], atol=1e-6)
