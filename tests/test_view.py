"""kflog view: real logs written with LogWriter, logged to an .rrd, read back and checked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import synthetic_logs

from kflog.app.cli import main
from replay.blueprint import Layout, build_blueprint, choose_layout
from replay.rrd_read import read_rrd
from replay.view import log_files, new_stream
from schemas import PointCloud, Rollout, SubgoalFailure


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, list]]:
    d = tmp_path_factory.mktemp("logs")
    sessions = {
        "demo": synthetic_logs.demonstration(seed=0),
        "bo": synthetic_logs.improve(seed=0, sampler="bo-pi2"),
        "es": synthetic_logs.improve(seed=1, sampler="pi2-es-cov", gain=0.5),
    }
    return {k: (synthetic_logs.write_log(d / f"{k}.mcap", v), v) for k, v in sessions.items()}


def view_to_rrd(paths: list[Path], out: Path) -> dict:
    rec = new_stream()
    rec.save(out)
    viewed = log_files(rec, paths)
    rec.flush()
    rec.disconnect()
    return {"viewed": viewed, "rrd": read_rrd(out)}


def test_demo_cloud_keyframes_and_path(logs, tmp_path):
    path, triples = logs["demo"]
    got = view_to_rrd([path], tmp_path / "demo.rrd")
    rrd = got["rrd"]
    run = got["viewed"][0].summary.run
    clouds = [m for _, _, m in sorted(triples, key=lambda x: x[1]) if isinstance(m, PointCloud)]
    cloud = rrd[f"/{run}/world/object/camera_object_cloud"]
    counts = [len(v) for _, v in cloud.series("Points3D:positions", "sim_time")]
    assert counts == [c.points.shape[0] for c in clouds]
    last = np.asarray(cloud.last("Points3D:positions", "sim_time"))
    np.testing.assert_allclose(last, clouds[-1].points, atol=1e-6)
    keyframes = [m for _, _, m in triples if type(m).__name__ == "Keyframe"]
    for kf in keyframes:
        tr = rrd[f"/{run}/world/object/keyframes/{kf.index}"].last(
            "Transform3D:translation", "keyframe"
        )
        np.testing.assert_allclose(tr[0], kf.pose.position, atol=1e-6)
    # the object frame follows /tf
    obj = rrd[f"/{run}/world/object"].last("Transform3D:translation", "sim_time")
    np.testing.assert_allclose(obj[0], [0.5, 0.0, 0.0])
    assert f"/{run}/world/object/ee_path" in rrd
    assert choose_layout([got["viewed"][0].summary]) is Layout.DEMONSTRATION


def test_returns_failures_and_events(logs, tmp_path):
    path, triples = logs["bo"]
    got = view_to_rrd([path], tmp_path / "bo.rrd")
    rrd = got["rrd"]
    s = got["viewed"][0].summary
    assert s.label == "bo-pi2" and s.method == "bo-pi2" and s.kind == "improve"
    rollouts = sorted(
        (m for _, _, m in triples if isinstance(m, Rollout)), key=lambda r: r.start_time_ns
    )
    series = rrd[f"/returns/{s.run}/rollout"].series("Scalars:scalars", "rollout")
    assert [t for t, _ in series] == list(range(len(rollouts)))
    np.testing.assert_allclose([v[0] for _, v in series], [r.normalised_return for r in rollouts])
    # failed states: per episode, the start and end states of the logged failures
    failures = [m for _, _, m in triples if isinstance(m, SubgoalFailure)]
    expected = {}
    for f in failures:
        expected.setdefault(f.episode, set()).update({f.subgoal.start_state, f.subgoal.end_state})
    rows = rrd[f"{s.object_entity}/dbn/failed_states"].series("Points3D:class_ids", "episode")
    assert {ep: set(ids) for ep, ids in rows} == expected
    emissions = rrd[f"{s.object_entity}/dbn/action_emissions"]
    assert len(emissions.last("Ellipsoids3D:centers", "episode")) == 5
    text = [t for r in rrd[f"/{s.run}/events"].rows for t in r["TextLog:text"]]
    assert sum("FAILED" in t for t in text) == len(failures)
    assert sum("update a3" in t for t in text) == 4
    assert choose_layout([s]) is Layout.REPAIR


def test_comparison_two_methods_on_one_plot(logs, tmp_path):
    paths = [logs["bo"][0], logs["es"][0]]
    got = view_to_rrd(paths, tmp_path / "cmp.rrd")
    summaries = [v.summary for v in got["viewed"]]
    assert [s.label for s in summaries] == ["bo-pi2", "pi2-es-cov"]
    assert choose_layout(summaries) is Layout.COMPARISON
    for s, (_, triples) in zip(summaries, [logs["bo"], logs["es"]], strict=True):
        rows = got["rrd"][f"/returns/{s.run}/episode"].series("Scalars:scalars", "episode")
        logged = sorted(
            (m.episode, m.mean_return)
            for _, _, m in triples
            if type(m).__name__ == "EpisodeSummary"
        )
        assert [e for e, _ in rows] == [e for e, _ in logged] == [0, 1, 2, 3]
        np.testing.assert_allclose([v[0] for _, v in rows], [r for _, r in logged])
    # the blueprint is a pure function of the summaries
    tree = describe(build_blueprint(summaries).root_container)
    assert tree == describe(build_blueprint(summaries).root_container)
    plots = [n for n in flatten(tree) if isinstance(n, tuple) and n[0] == "TimeSeriesView"]
    per_rollout = next(p for p in plots if p[1] == "Return per rollout")
    assert sorted(per_rollout[3]) == sorted(f"/returns/{s.run}/rollout" for s in summaries)


def describe(node) -> tuple:
    """A blueprint container/view as nested tuples without its random ids."""
    if hasattr(node, "origin"):
        contents = node.contents if isinstance(node.contents, list) else [node.contents]
        return (type(node).__name__, node.name, str(node.origin), [str(c) for c in contents])
    return (type(node).__name__, node.name, tuple(describe(c) for c in node.contents))


def flatten(tree: tuple):
    yield tree
    if len(tree) == 3 and isinstance(tree[2], tuple):
        for child in tree[2]:
            yield from flatten(child)


def write_foreign(path: Path, n_points: int) -> None:
    """An MCAP file from another tool: a Foxglove point cloud and a JSON channel."""
    from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud as PbCloud
    from mcap_protobuf.writer import Writer as PbWriter

    pts = np.random.default_rng(0).random((n_points, 3)).astype(np.float32)
    fields = [
        PackedElementField(name=n, offset=4 * k, type=PackedElementField.FLOAT32)
        for k, n in enumerate("xyz")
    ]
    with open(path, "wb") as fh:
        w = PbWriter(fh)
        for i in range(2):
            pc = PbCloud(frame_id="lidar", point_stride=12, data=pts.tobytes(), fields=fields)
            pc.pose.orientation.w = 1.0
            w.write_message(
                topic="/lidar/points", message=pc, log_time=i * 10**8, publish_time=i * 10**8
            )
        w.finish()


def test_cli_view_save_and_foreign(logs, tmp_path, capsys):
    foreign = tmp_path / "foreign.mcap"
    write_foreign(foreign, 50)
    out = tmp_path / "v.rrd"
    assert main(["view", str(logs["demo"][0]), str(foreign), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "not decoded: /lidar/points (foxglove.PointCloud" in printed
    rrd = read_rrd(out)
    assert "/lidar/points" in rrd["/foreign"].static["TextDocument:text"][0]
    # Rerun's MCAP importer decoded the foreign Foxglove cloud
    clouds = [
        r["Points3D:positions"] for r in rrd["/lidar/points"].rows if r.get("Points3D:positions")
    ]
    assert [len(c) for c in clouds] == [50, 50]
    assert "/demo/world/object/camera_object_cloud" in rrd
    assert main(["view", str(tmp_path / "missing.mcap"), "--out", str(out)]) == 1


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_web_serves_the_viewer_from_the_package(logs):
    import subprocess
    import sys
    import urllib.request

    web, grpc = _free_port(), _free_port()
    cmd = [
        sys.executable,
        "-m",
        "kflog",
        "view",
        str(logs["demo"][0]),
        "--web",
        "--web-port",
        str(web),
        "--grpc-port",
        str(grpc),
        "--serve-seconds",
        "30",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = ""
        while not line.startswith("web viewer:"):
            line = proc.stdout.readline()
            assert line, "kflog view --web exited without printing the address"
        url = line.split()[2]
        assert url.startswith(f"http://localhost:{web}/?url=rerun%2Bhttp")
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as r:
            assert "Rerun" in r.read().decode()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        proc.stdout.close()
