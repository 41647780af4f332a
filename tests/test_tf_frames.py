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


LAYOUT = Path(__file__).resolve().parents[1] / "foxglove" / "kflog_layout.json"


def _resolve(pb, path: str) -> object:
    """Follow a Foxglove message path (``a.b[0]``, ``{field==value}`` filters) into ``pb``;
    raises when a field is not in the message's schema."""
    import re

    value = pb
    for part in [p for p in path.split(".") if p]:
        m = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", part)
        assert m, f"unreadable path part {part!r}"
        name, index = m.group(1), m.group(2)
        assert name in value.DESCRIPTOR.fields_by_name, (
            f"{value.DESCRIPTOR.full_name} has no field {name!r}")
        value = getattr(value, name)
        if index is not None:
            # goal_belief[3] of a skill with 3 goal states: the panel shows nothing for it,
            # so check the element type on the first one
            value = value[min(int(index), len(value) - 1)] if len(value) else None
    return value


def test_the_foxglove_layout_reads_fields_the_logs_have(logs):
    import json
    import re

    layout = json.loads(LAYOUT.read_text())
    decoded = {k: decode(logs[k]) for k in ("demonstration", "improve")}
    by_topic: dict[str, list] = defaultdict(list)
    for messages in decoded.values():
        for topic, _, pb in messages:
            by_topic[topic].append(pb)
    panels = layout["configById"]
    plots = [c for k, c in panels.items() if k.startswith("Plot!")]
    assert len(plots) >= 3
    checked = 0
    for plot in plots:
        paths = [p["value"] for p in plot["paths"]]
        if plot.get("xAxisVal") == "custom":
            paths.append(plot["xAxisPath"]["value"])
        for value in paths:
            m = re.fullmatch(r"(/[\w/]+)(?:\{(\w+)==(\w+)\})?\.(.+)", value)
            assert m, f"unreadable plot path {value!r}"
            topic, field, want, rest = m.groups()
            assert by_topic[topic], f"{value}: no {topic} in the logs"
            rows = by_topic[topic]
            if field:
                assert field in rows[0].DESCRIPTOR.fields_by_name, value
                rows = [pb for pb in rows if str(getattr(pb, field)).lower() == want.lower()]
                assert rows, f"{value}: no message passes the filter"
            got = [_resolve(pb, rest) for pb in rows]
            assert any(isinstance(v, float | int) and not isinstance(v, bool) for v in got), (
                f"{value}: no numeric value")
            checked += 1
    assert checked >= 10
    three_d = next(c for k, c in panels.items() if k.startswith("3D!"))
    frames = {pb.child_frame_id for _, _, pb in decoded["improve"] if hasattr(pb, "child_frame_id")}
    assert three_d["followTf"] in frames
    for topic in three_d["topics"]:
        assert by_topic[topic], f"3D panel topic {topic} is in no log"
    raw = [c["topicPath"] for k, c in panels.items() if k.startswith("RawMessages!")]
    assert all(by_topic[t] for t in raw)
    # every panel of the tree is configured and every configured panel is placed
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)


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


DEMO_LAYOUT = LAYOUT.parent / "kflog_demo_layout.json"


def test_the_demonstration_layout_reads_what_a_demonstration_log_has(logs, tmp_path):
    import json

    from kflog.urdf import RobotModel, write_panda_urdf

    layout = json.loads(DEMO_LAYOUT.read_text())
    messages = decode(logs["demonstration"])
    by_topic: dict[str, list] = defaultdict(list)
    for topic, _, pb in messages:
        by_topic[topic].append(pb)
    panels = layout["configById"]
    for plot in (c for k, c in panels.items() if k.startswith("Plot!")):
        for p in plot["paths"]:
            topic, _, rest = p["value"].partition(".")
            assert by_topic[topic], f"{p['value']}: no {topic} in the log"
            assert all(isinstance(_resolve(pb, rest), float) for pb in by_topic[topic][:5])
    images = [c["imageMode"] for k, c in panels.items() if k.startswith("Image!")]
    assert {i["imageTopic"] for i in images} == {"/camera/rgb", "/camera/depth"}
    for i in images:
        assert by_topic[i["imageTopic"]] and len(by_topic[i["calibrationTopic"]]) == 1
    three_d = panels["3D!demo"]
    assert all(by_topic[t] for t in three_d["topics"])
    # the URDF layer's robot: the file python -m kflog.urdf writes; Foxglove places each
    # of its links by /tf, so every link with a visual needs a frame there
    urdf = next(v for v in three_d["layers"].values() if v["layerId"] == "foxglove.Urdf")
    assert urdf["sourceType"] == "filePath" and urdf["framePrefix"] == ""
    path = write_panda_urdf(tmp_path / Path(urdf["filePath"]).name)
    text = path.read_text()
    assert "package://" not in text and "file:///" in text
    for url in {u.split('"')[0] for u in text.split('filename="file://')[1:]}:
        assert Path(url).is_file(), url
    frames = {pb.child_frame_id for pb in by_topic["/tf"]} | {pb.parent_frame_id
                                                              for pb in by_topic["/tf"]}
    model = RobotModel.from_urdf(path)
    assert set(model.links) <= frames
    assert three_d["followTf"] in frames
    leaves = []

    def walk(node):
        if isinstance(node, str):
            leaves.append(node)
        else:
            walk(node["first"])
            walk(node["second"])

    walk(layout["layout"])
    assert sorted(leaves) == sorted(panels)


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
