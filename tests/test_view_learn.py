"""kflog view on the pipeline's own logs: `kflog record` demonstrations and a `kflog learn` log."""

from __future__ import annotations

import json

import numpy as np

from kflog.app.cli import main
from kflog.log import LogReader
from kflog.record import record_demonstrations
from kflog.sim.camera import learning_camera
from replay.rrd_read import read_rrd
from schemas import DBNStateEstimate, Keyframe, ModelSnapshot, PointCloud


def test_record_and_learn_logs_in_the_viewer(tmp_path):
    demos = record_demonstrations(
        "close-box-1", "expert", 2, 0, tmp_path / "demos", camera=learning_camera()
    )
    paths = [str(d.path) for d in demos]
    skill = tmp_path / "skill.json"
    assert main(["learn", *paths, "--out", str(skill), "--goal-states", "2"]) == 0
    learn_log = tmp_path / "skill.learn.mcap"
    out = tmp_path / "v.rrd"
    assert main(["view", paths[0], str(learn_log), "--out", str(out)]) == 0
    rrd = read_rrd(out)

    # the demonstration: every cloud with the logged point count
    clouds = [m.message for m in LogReader(paths[0]).messages("/camera/object_cloud")]
    assert all(isinstance(c, PointCloud) for c in clouds)
    run = "close_box_1_expert_s0_d00"
    got = rrd[f"/{run}/world/object/camera_object_cloud"].series("Points3D:positions", "sim_time")
    assert [len(v) for _, v in got] == [int(np.isfinite(c.points).all(1).sum()) for c in clouds]

    # the learn log: one keyframe sub-tree per demonstration, emissions of every state
    messages = [m.message for m in LogReader(learn_log).messages()]
    kfs = [m for m in messages if isinstance(m, Keyframe)]
    base = "/skill_learn/world/object"
    for n, d in enumerate(demos):
        pts = rrd[f"{base}/keyframes/demo{n}/points"].last("Points3D:positions", "sim_time")
        np.testing.assert_allclose(
            pts, [k.pose.position for k in kfs[5 * n : 5 * n + 5]], atol=1e-6
        )
        assert len(pts) == len(d.keyframes)
    snap = next(m for m in messages if isinstance(m, ModelSnapshot))
    n_states = json.loads(snap.skill_json)["dbn"]["n_action_states"]
    ell = rrd[f"{base}/dbn/action_emissions"].last("Ellipsoids3D:class_ids", "sim_time")
    assert ell == list(range(n_states))
    generated = next(m for m in messages if isinstance(m, DBNStateEstimate) and m.expected_goal)
    for name, states in (
        ("expected", generated.expected_goal),
        ("observed", generated.viterbi_goal),
    ):
        (bars,) = rrd[f"/skill_learn/plots/goal_state_bars/{name}"].last(
            "BarChart:values", "sim_time"
        )
        assert bars["buffer"] == [float(g) for g in states]
