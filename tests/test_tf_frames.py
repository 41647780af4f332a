"""Every kind of kflog log carries /tf, so Foxglove can place every message.

The logs (demonstration, learn, execute, improve) are written small by the real pipeline
(all but the execute log once per run: conftest.py's ``small_repairs``) and decoded with
plain ``mcap`` + ``mcap_protobuf``, not kflog's reader.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from kflog.sim import TCP_OFFSET
from kflog.sim.camera import CameraConfig

CAMERA = CameraConfig(width=40, height=30)


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory, small_repairs) -> dict[str, Path]:
    """A demonstration, learn, execute and improve log of close-box-1 at 40 x 30 (the
    recording, skill, learn log and bo-pi2 repair made once per run: ``small_repairs`` of
    conftest.py; three demonstrations, 3 goal states, one episode of two rollouts)."""
    from kflog.execution.execute import execute_skill

    d = tmp_path_factory.mktemp("tf")
    execute_skill(small_repairs["skill"], seed=0, width=CAMERA.width, height=CAMERA.height,
                  log_path=d / "execute.mcap")
    return {"demonstration": small_repairs["demos"][0], "learn": small_repairs["learn"],
            "execute": d / "execute.mcap", "improve": small_repairs["bo-pi2"]}


def decode(path: Path) -> list[tuple[str, int, object]]:
    """(topic, log time, protobuf message) of every message, by plain mcap."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(ch.topic, m.log_time, pb) for _, ch, m, pb in reader.iter_decoded_messages()]


def root_of(frame: str, parent: dict[str, str]) -> str:
    seen = {frame}
    while frame in parent:
        frame = parent[frame]
        assert frame not in seen, f"/tf has a cycle through {frame}"
        seen.add(frame)
    return frame


@pytest.mark.parametrize("kind", ["demonstration", "learn", "execute", "improve"])
def test_every_frame_id_resolves_through_tf_to_one_root(logs, kind):
    messages = decode(logs[kind])
    parent: dict[str, str] = {}
    used: dict[str, set[str]] = defaultdict(set)
    for topic, _, pb in messages:
        if topic == "/tf":
            assert pb.DESCRIPTOR.full_name == "foxglove.FrameTransform"
            parent.setdefault(pb.child_frame_id, pb.parent_frame_id)
        elif "frame_id" in pb.DESCRIPTOR.fields_by_name:
            used[pb.frame_id].add(topic)
    assert "object" in used, f"{kind}: no message in the object frame ({sorted(used)})"
    roots = {f: root_of(f, parent) for f in set(used) | set(parent)}
    assert set(roots.values()) == {"world"}, f"{kind}: frames end at {roots}"
    assert "object" in parent  # not just an unresolved name that happens to be a root


def _transforms(path: Path) -> dict[tuple[str, str], list[tuple[int, object]]]:
    out: dict[tuple[str, str], list[tuple[int, object]]] = defaultdict(list)
    for topic, t, pb in decode(path):
        if topic == "/tf":
            out[(pb.parent_frame_id, pb.child_frame_id)].append((t, pb))
    return out


def _xyz(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def test_learn_log_places_the_object_where_the_demonstrations_did(logs):
    demo = _transforms(logs["demonstration"])[("world", "object")][0][1]
    learn = _transforms(logs["learn"])[("world", "object")][0][1]
    np.testing.assert_allclose(_xyz(learn.translation), _xyz(demo.translation))
    assert np.linalg.norm(_xyz(demo.translation)) > 0.1  # the box is not at the origin


def test_improve_log_has_the_camera_and_the_hand(logs):
    tfs = _transforms(logs["improve"])
    assert len(tfs[("world", "camera")]) == 1
    hands = tfs[("object", "panda_hand")]
    ee = [(t, pb) for topic, t, pb in decode(logs["improve"]) if topic == "/robot/ee_pose"]
    assert len(hands) == len(ee) > 10  # one hand transform per end-effector sample
    for (th, h), (te, e) in zip(hands[:: len(hands) // 5], ee[:: len(ee) // 5], strict=True):
        assert th == te
        # the tool centre point is TCP_OFFSET along the hand's z axis
        q = h.rotation
        z = np.array([2 * (q.x * q.z + q.w * q.y), 2 * (q.y * q.z - q.w * q.x),
                      1 - 2 * (q.x**2 + q.y**2)])
        tcp = _xyz(h.translation) + TCP_OFFSET * z
        np.testing.assert_allclose(tcp, _xyz(e.pose.position), atol=1e-6)
    # the camera looks at the object from where the task puts it (about a metre away)
    cam = _xyz(tfs[("world", "camera")][0][1].translation)
    obj = _xyz(tfs[("world", "object")][0][1].translation)
    assert 0.3 < np.linalg.norm(cam - obj) < 3.0


def _matrix(tr, q) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    m[:3, 3] = _xyz(tr)
    return m


@pytest.mark.parametrize("kind", ["demonstration", "execute", "improve"])
def test_joint_states_at_every_sample_and_links_that_reach_the_hand(logs, kind):
    from kflog.sim.world import JOINT_NAMES
    from kflog.urdf import RobotModel, panda_urdf

    messages = decode(logs[kind])
    ee = [t for topic, t, _ in messages if topic == "/robot/ee_pose"]
    joints = [(t, pb) for topic, t, pb in messages if topic == "/robot/joint_states"]
    assert [t for t, _ in joints] == ee and len(ee) > 10  # one per 10 Hz sample
    assert all(list(pb.names) == list(JOINT_NAMES) for _, pb in joints)
    assert all(len(pb.velocities) == len(pb.efforts) == 9 for _, pb in joints)
    # the arm moves: its joints change over the execution
    q = np.array([list(pb.positions) for _, pb in joints])
    assert np.ptp(q[:, :7], axis=0).max() > 0.1
    # each frame has one parent, and the link chain world -> panda_link0 -> ... -> panda_link8
    # composed with the URDF's fixed hand joint is where the end-effector stream puts the
    # hand (object -> panda_hand)
    parents: dict[str, set[str]] = defaultdict(set)
    latest: dict[str, tuple[str, np.ndarray]] = {}
    hand = next(j for j in RobotModel.from_urdf(panda_urdf()).joints if j.child == "panda_hand")
    checked = 0
    by_time: dict[int, list] = defaultdict(list)
    for topic, t, pb in messages:
        if topic == "/tf":
            by_time[t].append(pb)
    for t in sorted(by_time):
        for pb in by_time[t]:
            parents[pb.child_frame_id].add(pb.parent_frame_id)
            latest[pb.child_frame_id] = (pb.parent_frame_id, _matrix(pb.translation, pb.rotation))

        def world(frame: str) -> np.ndarray:
            m = np.eye(4)
            while frame != "world":
                parent, tf = latest[frame]
                m, frame = tf @ m, parent
            return m

        if "panda_link7" in latest and "panda_hand" in latest and t > 0:
            a, b = world("panda_link8") @ hand.transform(0.0), world("panda_hand")
            np.testing.assert_allclose(a, b, atol=1e-5)
            checked += 1
    assert checked >= len(ee) - 1  # every sample (but one at t = 0, before the links)
    assert all(len(p) == 1 for p in parents.values()), {
        c: p for c, p in parents.items() if len(p) > 1}
    assert parents["panda_link0"] == {"world"} and parents["panda_link3"] == {"panda_link2"}


@pytest.mark.parametrize("kind", ["demonstration", "execute"])
def test_keyframes_as_foxglove_markers(logs, kind):
    messages = decode(logs[kind])
    keyframes = [(t, pb) for topic, t, pb in messages if topic == "/demo/keyframe"]
    markers = [(t, pb) for topic, t, pb in messages if topic == "/demo/keyframe_markers"]
    assert len(markers) == len(keyframes) >= 3
    for (tk, kf), (tm, m) in zip(keyframes, markers, strict=True):
        assert tk == tm and m.DESCRIPTOR.full_name == "foxglove.SceneUpdate"
        (e,) = m.entities
        assert e.frame_id == "object" and e.id == f"keyframe {kf.index}" and e.frame_locked
        (sphere,) = e.spheres
        np.testing.assert_allclose(_xyz(sphere.pose.position), list(kf.pose.position))
        (text,) = e.texts
        assert text.text == f"kf {kf.index + 1}" + (f" {kf.label}" if kf.label else "")
