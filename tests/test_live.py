"""--live: each message mapped to Rerun as LogWriter writes it, the same as `kflog view`."""

from __future__ import annotations

import socket
import subprocess
import time
from pathlib import Path

import psutil
import pytest
import synthetic_logs

from kflog.app.cli import main
from kflog.log import LogReader, LogWriter, observe_writers
from replay.blueprint import choose_layout
from replay.live import LiveSink, open_target
from replay.rrd_read import read_rrd
from replay.view import log_files, new_stream, rerun_executable
from schemas import PointCloud, SessionInfo

SESSIONS = {
    "demo": (lambda: synthetic_logs.demonstration(seed=0), None),
    "bo": (lambda: synthetic_logs.improve(seed=0, sampler="bo-pi2"), "bo-pi2"),
}


def _write(path: Path, triples: list, sink: LiveSink | None, stop_after: int | None = None,
           between=None) -> int:
    """Write ``triples`` in log-time order with a threaded LogWriter; return the count."""
    session = next(m for _, _, m in triples if isinstance(m, SessionInfo))
    factory = sink.observer_for if sink is not None else (lambda w: None)
    n = 1
    with observe_writers(factory), LogWriter(path, session=session, fsync=False) as w:
        for topic, t, msg in sorted(triples, key=lambda x: x[1]):
            if isinstance(msg, SessionInfo):
                continue
            w.write(topic, msg, t)
            n += 1
            if between is not None and n == stop_after:
                between()
    return n


def _view(log: Path, out: Path):
    rec = new_stream()
    rec.save(out)
    viewed = log_files(rec, [log])
    rec.flush()
    rec.disconnect()
    return viewed[0].summary, read_rrd(out)


@pytest.mark.parametrize("name", sorted(SESSIONS))
def test_live_session_holds_what_view_shows(tmp_path: Path, name: str) -> None:
    make, label = SESSIONS[name]
    triples = make()
    target = open_target(str(tmp_path / "live.rrd"))
    sink = LiveSink(target.rec, label=label)
    log = tmp_path / f"{name}.mcap"
    written = _write(log, triples, sink)
    stats = sink.close()
    target.close()
    assert sum(stats.sent.values()) == written and not stats.dropped and stats.errors == 0

    summary, viewed = _view(log, tmp_path / "view.rrd")
    live = read_rrd(tmp_path / "live.rrd")
    # same run, same counts, same layout (the blueprint is a function of the summary)
    assert stats.summaries == [summary]
    assert choose_layout(stats.summaries) == choose_layout([summary])
    # same entities, the same number of rows on each, the same sim times
    assert sorted(live) == sorted(viewed)
    for entity, rows in viewed.items():
        assert len(live[entity].rows) == len(rows.rows), entity
        assert sorted(r["sim_time"] for r in live[entity].rows if "sim_time" in r) == sorted(
            r["sim_time"] for r in rows.rows if "sim_time" in r
        ), entity
    # a live session also carries the wall clock; the view of the log does not
    ee = f"/{summary.run}/world/object/ee"
    walls = [r["wall_time"] for r in live[ee].rows]
    assert walls and all(w > 1.6e18 for w in walls)
    assert all("wall_time" not in r for r in viewed[ee].rows)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_viewer_going_away_mid_run_fails_nothing(tmp_path: Path) -> None:
    port = _free_port()
    rerun = Path(rerun_executable())  # the binary itself: the .venv/bin wrapper leaves it orphaned
    proc = subprocess.Popen(
        [str(rerun), "--save", str(tmp_path / "sink.rrd"), "--port", str(port), "--bind",
         "127.0.0.1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        target = open_target(f"rerun+http://127.0.0.1:{port}/proxy")
        sink = target.sink()
        triples = synthetic_logs.improve(seed=0, sampler="bo-pi2")
        log = tmp_path / "bo.mcap"

        def viewer_closes() -> None:
            # let some data reach it: on a loaded machine that takes more than a moment
            sink_file, until = tmp_path / "sink.rrd", time.monotonic() + 15
            while time.monotonic() < until and not (
                    sink_file.exists() and sink_file.stat().st_size > 0):
                time.sleep(0.1)
            time.sleep(0.3)
            proc.kill()
            proc.wait(10)

        t0 = time.monotonic()
        written = _write(log, triples, sink, stop_after=len(triples) // 2, between=viewer_closes)
        t_closing = time.monotonic()
        stats = sink.close(timeout_s=10)
        target.close()
        assert time.monotonic() - t_closing <= 2.0  # a dead viewer is not waited for
        assert time.monotonic() - t0 < 45
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    # the log is complete: every message is there, whatever happened to the viewer
    assert sum(1 for _ in LogReader(log).messages()) == written == len(triples)
    assert (tmp_path / "sink.rrd").stat().st_size > 0  # the viewer got the first part
    # every message is either streamed, dropped or counted as never delivered
    sent, undelivered = sum(stats.sent.values()), sum(stats.undelivered.values())
    assert sent + sum(stats.dropped.values()) + undelivered == written
    assert sent > 0 and undelivered >= written - len(triples) // 2  # the second half at least
    assert "stopped answering" in stats.unreachable
    assert f"{undelivered} never reached the viewer" in stats.format()


def test_full_queue_drops_and_counts_but_the_log_keeps_everything(tmp_path: Path) -> None:
    triples = synthetic_logs.demonstration(seed=0)
    target = open_target(str(tmp_path / "live.rrd"))
    sink = LiveSink(target.rec, max_queue_bytes=0)  # no room for any cloud
    log = tmp_path / "demo.mcap"
    _write(log, triples, sink)
    stats = sink.close()
    target.close()
    n_clouds = sum(isinstance(m, PointCloud) for _, _, m in triples)
    assert n_clouds > 0 and stats.dropped == {"demo": n_clouds}
    logged = [m.message for m in LogReader(log).messages()]
    assert sum(isinstance(m, PointCloud) for m in logged) == n_clouds
    assert stats.summaries[0].counts.get("PointCloud", 0) == 0
    assert "camera_object_cloud" not in " ".join(read_rrd(tmp_path / "live.rrd"))


def test_an_observer_that_raises_never_breaks_writing(tmp_path: Path) -> None:
    seen: list[str] = []

    def bad(topic: str, message: object, t: int) -> None:
        raise RuntimeError("viewer exploded")

    triples = synthetic_logs.demonstration(seed=0)
    session = next(m for _, _, m in triples if isinstance(m, SessionInfo))
    log = tmp_path / "demo.mcap"
    with LogWriter(log, session=session, fsync=False,
                   observers=[bad, lambda topic, m, t: seen.append(topic)]) as w:
        for topic, t, msg in sorted(triples, key=lambda x: x[1]):
            if not isinstance(msg, SessionInfo):
                w.write(topic, msg, t)
    assert w.observer_errors == 1  # dropped after its first failure
    assert len(seen) == len(triples) == sum(1 for _ in LogReader(log).messages())


def test_live_targets_are_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    existing = tmp_path / "x.rrd"
    existing.write_bytes(b"mine")
    for bad, what in (("nonsense", "not a live target"), (str(existing), "exists"),
                      ("rerun+http://127.0.0.1:1/", "/proxy")):
        code = main(["record", "--task", "close-box-1", "--demos", "1", "--out",
                     str(tmp_path / "d"), "--live", bad])
        assert code == 1
        assert what in capsys.readouterr().err
    assert existing.read_bytes() == b"mine"
    assert not (tmp_path / "d").exists() or not any((tmp_path / "d").iterdir())


def test_record_live_streams_the_demonstration(tmp_path: Path) -> None:
    live = tmp_path / "live.rrd"
    code = main(["record", "--task", "close-box-1", "--demos", "1", "--seed", "0", "--out",
                 str(tmp_path / "demos"), "--width", "80", "--height", "60", "--live", str(live)])
    assert code == 0
    (log,) = sorted((tmp_path / "demos").glob("*.mcap"))
    _, viewed = _view(log, tmp_path / "view.rrd")
    streamed = read_rrd(live)
    assert sorted(streamed) == sorted(viewed)
    assert {e: len(r.rows) for e, r in streamed.items()} == {
        e: len(r.rows) for e, r in viewed.items()
    }
    assert any("keyframes/points" in e and r.rows for e, r in streamed.items())
    # kflog replay --live: the log at once, the re-execution as run `replayed` at its end
    replayed = tmp_path / "replayed.rrd"
    assert main(["replay", str(log), "--in-sim", "--live", str(replayed)]) == 0
    shown = read_rrd(replayed)
    assert set(viewed) <= set(shown)
    ee = [r for e, r in shown.items() if e.startswith("/replayed/") and e.endswith("/ee")]
    assert len(ee) == 1 and len(ee[0].rows) > 10


@pytest.mark.slow
def test_a_real_repair_streamed_live_holds_what_view_shows(tmp_path: Path, sim_skill) -> None:
    """`kflog.repair.session` with the sink attached: the real order of writes (rollouts after
    their stream, failures after the assessment)."""
    from kflog.repair.session import improve
    from kflog.sim.teachers import PAPER_PERTURBATIONS

    task = "close-box-1"
    skill = sim_skill(task, seed=0, n_demos=4)  # learn_sim_skill's, learned once (conftest)
    target = open_target(str(tmp_path / "live.rrd"))
    sink = LiveSink(target.rec, label="bo-pi2")
    log = tmp_path / "bo_pi2.mcap"
    with observe_writers(sink.observer_for):
        improve(skill, task, dict(PAPER_PERTURBATIONS[task]), "bo-pi2", seed=0, out=str(log),
                settings={"rollouts_per_episode": 2}, max_episodes=1, show_progress=False)
    stats = sink.close()
    target.close()
    summary, viewed = _view(log, tmp_path / "view.rrd")
    live = read_rrd(tmp_path / "live.rrd")
    assert stats.summaries == [summary] and summary.counts.get("Rollout", 0) >= 2
    assert sorted(live) == sorted(viewed)
    assert {e: len(r.rows) for e, r in live.items()} == {e: len(r.rows) for e, r in viewed.items()}


def test_serve_target_serves_the_web_viewer_on_loopback(tmp_path: Path) -> None:
    import urllib.request

    target = open_target("serve")
    try:
        assert target.url is not None and "127.0.0.1" in target.url
        sink = LiveSink(target.rec)
        _write(tmp_path / "demo.mcap", synthetic_logs.demonstration(seed=0), sink)
        stats = sink.close()
        assert sum(stats.sent.values()) > 0 and not stats.dropped
        port = int(target.url.split("localhost:")[1].split("/")[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=20) as r:
            assert r.status == 200
        proc = psutil.Process(target.server.process.pid)
        listening = [c for p in (proc, *proc.children(recursive=True))
                     for c in p.net_connections() if c.status == psutil.CONN_LISTEN]
        assert len(listening) >= 2  # gRPC and the web viewer
        assert all(c.laddr.ip in ("127.0.0.1", "::1") for c in listening)
    finally:
        target.close()
    assert target.server.process.poll() is not None
