"""The Panda, the table and the object in ``kflog view``: URDF entities and joint transforms
in the saved .rrd of a real demonstration log written in tmp_path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kflog.constants import Topic
from kflog.log import LogReader
from kflog.record import record_demonstrations
from kflog.sim.camera import CameraConfig
from kflog.urdf import RobotModel, panda_urdf
from replay.rrd_read import read_rrd
from replay.view import log_files, new_stream

TASK = "close-box-1"


@pytest.fixture(scope="module")
def viewed(tmp_path_factory) -> tuple[Path, dict, object]:
    d = tmp_path_factory.mktemp("robot")
    (r,) = record_demonstrations(TASK, "expert", 1, 0, d, camera=CameraConfig(width=32, height=24))
    rec = new_stream()
    rec.save(d / "v.rrd")
    (v,) = log_files(rec, [r.path])
    rec.flush()
    rec.disconnect()
    return r.path, read_rrd(d / "v.rrd"), v.summary


def _matrix(translation, quaternion) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(quaternion).as_matrix()
    m[:3, 3] = translation
    return m


def test_the_arm_is_drawn_from_its_urdf_in_its_link_frames(viewed):
    _, rrd, s = viewed
    run = s.run
    model = RobotModel.from_urdf(panda_urdf())
    for link in ("panda_link0", "panda_link4", "panda_hand", "panda_leftfinger"):
        ent = rrd[f"/{run}/panda/visual_geometries/{link}/visual_0"]
        assert ent.static["CoordinateFrame:frame"] == [f"{run}/panda/{link}"]
        assert ent.static["Asset3D:blob"]  # the mesh itself, in the recording
    # no collision geometry (the views show the visuals), every link has its visual
    assert not [k for k in rrd if "collision_geometries" in k]
    assert sum(k.startswith(f"/{run}/panda/visual_geometries/") for k in rrd) == 11
    assert len(model.links) == 13  # + panda_link8 and panda_grasptarget, which have none
    base = rrd[f"/{run}/urdf/panda/base"].static
    assert base["Transform3D:parent_frame"] == [f"tf#/{run}/world"]
    assert base["Transform3D:child_frame"] == [f"{run}/panda/panda_link0"]
    assert f"/{run}/panda/visual_geometries/**" in s.models
    # the arm's links are not also logged as /tf entities
    assert not [k for k in rrd if "panda_link" in k and "/world/" in k]


def test_the_joints_move_with_the_logged_joint_states(viewed):
    path, rrd, s = viewed
    joints = [(m.log_time_ns, m.message) for m in LogReader(path).messages(Topic.JOINT_STATES)]
    assert len(joints) > 20
    model = {j.name: j for j in RobotModel.from_urdf(panda_urdf()).joints}
    for name in ("panda_joint1", "panda_joint4", "panda_joint7", "panda_finger_joint2"):
        rows = rrd[f"/{s.run}/urdf/panda/joints/{name}"].rows
        assert [r["sim_time"] for r in rows] == [t for t, _ in joints]
        j = model[name]
        assert rows[0]["Transform3D:parent_frame"] == [f"{s.run}/panda/{j.parent}"]
        assert rows[0]["Transform3D:child_frame"] == [f"{s.run}/panda/{j.child}"]
        k = list(joints[0][1].names).index(name)
        for row, (_, js) in list(zip(rows, joints, strict=True))[::7]:
            got = _matrix(row["Transform3D:translation"][0], row["Transform3D:quaternion"][0])
            np.testing.assert_allclose(got, j.transform(js.positions[k]), atol=1e-5)
    q4 = [js.positions[3] for _, js in joints]
    assert np.ptp(q4) > 0.05  # the elbow moves during the demonstration


def test_the_table_and_the_object_with_its_lid(viewed):
    path, rrd, s = viewed
    run = s.run
    assert rrd[f"/{run}/table/visual_geometries/base/visual_0"].static["Boxes3D:colors"]
    obj = rrd[f"/{run}/urdf/object/base"].static
    assert obj["Transform3D:parent_frame"] == [f"tf#/{run}/world/object"]
    truth = [(m.log_time_ns, m.message) for m in LogReader(path).messages(Topic.GROUND_TRUTH)]
    rows = rrd[f"/{run}/urdf/object/joints/{truth[0][1].joint_names[0]}"].rows
    assert [r["sim_time"] for r in rows] == [t for t, _ in truth]
    angles = []
    for r in rows:
        q = np.asarray(r["Transform3D:quaternion"][0])
        angles.append(2 * np.arccos(np.clip(abs(q[3]), 0, 1)))
    # the lid turns as the demonstration closes the box
    assert abs(angles[0] - angles[-1]) > 0.3
    assert any(m.startswith(f"/{run}/box") for m in s.models)
