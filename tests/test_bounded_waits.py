"""Waits on things outside kflog are bounded.

``kflog experiment --backend ray --ray-address`` with no Ray head there fails within
30 s with a clear error and leaves its results folder as it was; ``--live`` with no
viewer there, or with one that dies, adds at most 2 s to a run and says how many
messages the viewer never got.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import synthetic_logs

from kflog.app.cli import main
from kflog.errors import InputError
from kflog.log import LogReader, LogWriter, observe_writers
from replay.live import MAX_ADDED_S, open_target
from replay.view import rerun_executable
from schemas import SessionInfo

TINY = ["--tasks", "close-box-1", "--seeds", "1", "--demos", "2", "--max-episodes", "1",
        "--no-rrd"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def silent_server() -> Iterator[int]:
    """A port on 127.0.0.1 that accepts connections and never says anything."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    srv.settimeout(0.1)
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])
            except OSError:
                continue

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    try:
        yield srv.getsockname()[1]
    finally:
        stop.set()
        thread.join(5)
        for c in held:
            c.close()
        srv.close()


def _listing(d: Path) -> dict[str, bytes]:
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*"))
            if p.is_file()}


# -- Ray ------------------------------------------------------------------------------
def test_experiment_with_no_ray_head_fails_fast_and_leaves_out_as_it_was(tmp_path):
    pytest.importorskip("ray")
    port = _free_port()  # nothing listens there
    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "notes.txt").write_text("mine\n")
    for out in (tmp_path / "new", kept):
        before = _listing(out) if out.exists() else None
        t0 = time.monotonic()
        r = subprocess.run(
            [sys.executable, "-m", "kflog", "experiment", "--backend", "ray", "--ray-address",
             f"127.0.0.1:{port}", *TINY, "--out", str(out)],
            capture_output=True, text=True, timeout=120)
        took = time.monotonic() - t0
        assert took < 30, f"took {took:.1f} s"
        assert r.returncode == 1, r.stderr[-2000:]
        assert f"--ray-address 127.0.0.1:{port}: no Ray head there" in r.stderr
        assert "Connection refused" in r.stderr
        if before is None:
            assert not out.exists()  # no lock, no config.json, no wall_times.json
        else:
            assert _listing(out) == before


@pytest.mark.slow
def test_ray_address_that_is_not_a_ray_head_fails_within_30_s(silent_server):
    pytest.importorskip("ray")
    from kflog.app.experiment.runner import check_ray_address

    t0 = time.monotonic()
    with pytest.raises(InputError, match="accepts connections but no Ray GCS answered"):
        check_ray_address(f"127.0.0.1:{silent_server}")
    assert time.monotonic() - t0 < 30


@pytest.mark.parametrize("bad", ["127.0.0.1", "127.0.0.1:0", "host:port", ":6379"])
def test_malformed_ray_address_is_refused_at_once(bad):
    from kflog.app.experiment.runner import check_ray_address

    with pytest.raises(InputError, match="expected HOST:PORT"):
        check_ray_address(bad)


# -- --live ---------------------------------------------------------------------------
def _write_synthetic(path: Path, factory) -> int:
    triples = synthetic_logs.demonstration(seed=0)
    session = next(m for _, _, m in triples if isinstance(m, SessionInfo))
    n = 1
    with observe_writers(factory), LogWriter(path, session=session, fsync=False) as w:
        for topic, t, msg in sorted(triples, key=lambda x: x[1]):
            if not isinstance(msg, SessionInfo):
                w.write(topic, msg, t)
                n += 1
    return n


def test_unreachable_live_target_adds_nothing_and_counts_every_message(tmp_path):
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    t0 = time.monotonic()
    target = open_target(url)
    opened = time.monotonic() - t0
    assert not target.reachable
    sink = target.sink()
    written = _write_synthetic(tmp_path / "a.mcap", sink.observer_for)
    t1 = time.monotonic()
    stats = sink.close()
    target.close()
    assert opened + (time.monotonic() - t1) <= MAX_ADDED_S  # rerun alone: 5 s + 5 s
    assert sum(stats.sent.values()) == 0 and sum(stats.undelivered.values()) == written
    assert f"{written} never reached the viewer (nothing accepts connections at " \
           "127.0.0.1:" in stats.format()


def test_live_target_that_accepts_but_never_answers_is_bounded_at_close(tmp_path,
                                                                        silent_server):
    """Something else on the port: rerun's connect waits its fixed 5 s (rerun-sdk 0.41),
    but the end of the run waits at most ``MAX_ADDED_S``, and nothing counts as sent."""
    target = open_target(f"rerun+http://127.0.0.1:{silent_server}/proxy")
    sink = target.sink()
    written = _write_synthetic(tmp_path / "a.mcap", sink.observer_for)
    t1 = time.monotonic()
    stats = sink.close()
    target.close()
    assert time.monotonic() - t1 <= MAX_ADDED_S
    assert sum(stats.sent.values()) + sum(stats.undelivered.values()) == written
    assert sum(stats.undelivered.values()) > 0 and stats.unreachable


def test_record_live_to_nothing_says_what_the_viewer_missed(tmp_path, capsys):
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    assert main(["record", "--task", "close-box-1", "--demos", "2", "--seed", "0", "--width",
                 "32", "--height", "24", "--out", str(tmp_path / "d"), "--live", url]) == 0
    err = capsys.readouterr().err
    logs = sorted((tmp_path / "d").glob("*.mcap"))
    n = sum(sum(1 for _ in LogReader(p).messages()) for p in logs)
    assert len(logs) == 2 and n > 0
    assert f"nothing accepts connections at {url}" in err
    assert f"live: 0 messages streamed from 2 log(s), 0 dropped (queue full), {n} never " \
           "reached the viewer" in err


# A child process (rerun's exit hook is changed for a frozen viewer, so not in pytest's):
# stream a synthetic repair log live to the viewer at argv[1], SIGSTOP the viewer (pid
# argv[2]) a third of the way through, and print what closing cost as JSON.
_FROZEN_CHILD = textwrap.dedent(
    """
    import json, os, signal, sys, time
    from pathlib import Path
    import numpy as np
    import synthetic_logs
    from kflog.log import LogWriter, observe_writers
    from replay.live import open_target
    from schemas import PointCloud, SessionInfo
    url, viewer, out = sys.argv[1], int(sys.argv[2]), Path(sys.argv[3])
    triples = sorted(synthetic_logs.improve(seed=0, sampler="bo-pi2"), key=lambda x: x[1])
    session = next(m for _, _, m in triples if isinstance(m, SessionInfo))
    target = open_target(url)
    sink = target.sink()
    n = 1
    with observe_writers(sink.observer_for), LogWriter(out, session=session, fsync=False) as w:
        for topic, t, msg in triples:
            if isinstance(msg, SessionInfo):
                continue
            w.write(topic, msg, t)
            n += 1
            if n == len(triples) // 3:
                time.sleep(0.3)  # the viewer has the first part
                os.kill(viewer, signal.SIGSTOP)
            time.sleep(0.001)
        rng = np.random.default_rng(0)
        for i in range(40):  # more than the sockets' buffers hold: ~1 MB each
            cloud = PointCloud(points=rng.normal(size=(80_000, 3)).astype(np.float32))
            w.write("/camera/object_cloud", cloud, triples[-1][1] + i)
            n += 1
            time.sleep(0.02)
    t0 = time.monotonic()
    stats = sink.close()
    target.close()
    print(json.dumps({"closing_s": time.monotonic() - t0, "written": n,
                      "sent": sum(stats.sent.values()), "dropped": sum(stats.dropped.values()),
                      "undelivered": sum(stats.undelivered.values()),
                      "why": stats.unreachable, "summary": stats.format()}), flush=True)
    """
)


@pytest.mark.slow
def test_a_frozen_viewer_costs_at_most_2_s_and_the_process_still_exits(tmp_path):
    port = _free_port()
    viewer = subprocess.Popen(
        [rerun_executable(), "--save", str(tmp_path / "sink.rrd"), "--port", str(port),
         "--bind", "127.0.0.1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(
            [str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")])}
        child = subprocess.run(
            [sys.executable, "-c", _FROZEN_CHILD, f"rerun+http://127.0.0.1:{port}/proxy",
             str(viewer.pid), str(tmp_path / "bo.mcap")],
            capture_output=True, text=True, timeout=60, env=env)  # rerun alone: for ever
    finally:
        viewer.send_signal(signal.SIGCONT)
        viewer.kill()
        viewer.wait(10)
    assert child.returncode == 0, child.stderr[-2000:]
    r = json.loads(child.stdout.strip().splitlines()[-1])
    assert r["closing_s"] <= MAX_ADDED_S, r
    assert r["sent"] + r["dropped"] + r["undelivered"] == r["written"], r
    assert r["sent"] > 0 and r["undelivered"] > 0, r
    assert "stopped taking data" in r["why"]
    assert f"{r['undelivered']} never reached the viewer" in r["summary"]
    assert sum(1 for _ in LogReader(tmp_path / "bo.mcap").messages()) == r["written"]
