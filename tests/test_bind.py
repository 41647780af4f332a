"""Servers listen on 127.0.0.1 by default: the web viewer, its gRPC server, a local Ray node."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import textwrap
import urllib.request
from pathlib import Path

import psutil
import pytest
import synthetic_logs

from kflog.app.cli.cmd_view import check_bind
from replay.view import is_loopback

LOOPBACK = {"127.0.0.1", "::1", "::ffff:127.0.0.1"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(pid: int) -> dict[int, str]:
    """Port -> address of every listening TCP socket of ``pid`` and its descendants."""
    root = psutil.Process(pid)
    found = {}
    for p in [root, *root.children(recursive=True)]:
        try:
            for c in p.net_connections(kind="tcp"):
                if c.status == psutil.CONN_LISTEN:
                    found[c.laddr.port] = c.laddr.ip
        except psutil.Error:
            continue
    return found


def _other_address() -> str | None:
    """An IPv4 address of this machine that is not a loopback one, if there is one."""
    for addrs in psutil.net_if_addrs().values():
        for a in addrs:
            if a.family == socket.AF_INET and not is_loopback(a.address):
                return a.address
    return None


def _demo_log(path: Path) -> Path:
    return synthetic_logs.write_log(path, synthetic_logs.demonstration(seed=0))


def test_the_web_viewer_and_its_grpc_server_listen_on_loopback_only(tmp_path):
    web, grpc = _free_port(), _free_port()
    cmd = [sys.executable, "-m", "kflog", "view", str(_demo_log(tmp_path / "demo.mcap")),
           "--web", "--web-port", str(web), "--grpc-port", str(grpc), "--serve-seconds", "60"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        while not line.startswith("web viewer:"):
            line = proc.stdout.readline()
            assert line, f"kflog view --web exited: {proc.stderr.read()}"
        assert f"http://localhost:{web}/" in line and f"127.0.0.1%3A{grpc}" in line
        listening = _listening(proc.pid)
        assert {web, grpc} <= set(listening), listening
        assert {listening[web], listening[grpc]} <= LOOPBACK, listening
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as r:
            assert "Rerun" in r.read().decode()
        other = _other_address()
        if other is not None:  # the same ports, through the machine's network address
            for port in (web, grpc):
                with pytest.raises(ConnectionRefusedError):
                    socket.create_connection((other, port), timeout=5).close()
        servers = [p for p in psutil.Process(proc.pid).children(recursive=True)]
        assert servers, "the viewer runs in a child process (the rerun binary)"
    finally:
        proc.terminate()  # SIGTERM: kflog dies; its rerun server must die with it
        proc.wait(timeout=20)
        proc.stdout.close()
        proc.stderr.close()
    gone, alive = psutil.wait_procs(servers, timeout=10)
    alive = [p for p in alive if p.status() != psutil.STATUS_ZOMBIE]
    assert not alive, f"rerun servers left running: {alive}"


def test_a_non_loopback_bind_address_warns(capsys):
    for addr in ("127.0.0.1", "::1", "localhost", "127.0.0.2"):
        check_bind(addr)
        assert capsys.readouterr().err == "", addr
    for addr in ("0.0.0.0", "::", "192.0.2.7"):
        check_bind(addr)
        err = capsys.readouterr().err
        assert f"--bind {addr} is not a loopback address" in err, addr
        assert "reachable from the network" in err


def test_kflog_view_binds_the_given_loopback_address(tmp_path):
    """--bind is honoured (a loopback address other than 127.0.0.1 keeps the test local)."""
    web, grpc = _free_port(), _free_port()
    cmd = [sys.executable, "-m", "kflog", "view", str(_demo_log(tmp_path / "demo.mcap")),
           "--web", "--bind", "127.0.0.2", "--web-port", str(web), "--grpc-port", str(grpc),
           "--serve-seconds", "60"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = ""
        while not line.startswith("web viewer:"):
            line = proc.stdout.readline()
            assert line, "kflog view --web --bind 127.0.0.2 exited"
        listening = _listening(proc.pid)
        assert listening.get(web) in {"127.0.0.2", "::ffff:127.0.0.2"}, listening
        assert listening.get(grpc) in {"127.0.0.2", "::ffff:127.0.0.2"}, listening
        assert "127.0.0.2%3A" in line
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        proc.stdout.close()


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one Ray node of the tests' at a time (conftest.py)
def test_a_ray_node_kflog_starts_listens_on_loopback_only_and_dies_with_it():
    pytest.importorskip("ray")
    script = textwrap.dedent("""
        import json, os, time, psutil, ray
        from kflog.app.experiment.runner import start_ray
        assert start_ray(None, 1)
        ray.get(ray.remote(lambda: os.getpid()).remote())  # a worker too
        seen = []
        for p in psutil.Process().children(recursive=True):
            try:
                seen += [[p.name(), c.laddr.ip, c.laddr.port]
                         for c in p.net_connections(kind="tcp") if c.status == "LISTEN"]
            except psutil.Error:
                pass
        print("LISTEN " + json.dumps(seen), flush=True)
        time.sleep(120)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    try:
        line = ""
        while not line.startswith("LISTEN "):
            line = proc.stdout.readline()
            assert line, "the script starting Ray exited"
        node = psutil.Process(proc.pid).children(recursive=True)
    finally:
        proc.kill()  # SIGKILL: no ray.shutdown; the node must go with its driver
        proc.wait()
        proc.stdout.close()
    seen = json.loads(line[len("LISTEN "):])
    names = {name for name, _, _ in seen}
    assert "gcs_server" in names and "raylet" in names, seen
    assert {ip for _, ip, _ in seen} <= LOOPBACK, seen
    _, alive = psutil.wait_procs(node, timeout=15)
    alive = [p for p in alive if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    assert not alive, f"Ray processes outlived the killed driver: {alive}"
