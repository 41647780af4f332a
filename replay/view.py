"""Open kflog logs and log them to one Rerun recording; pick the output (file, web, viewer)."""

from __future__ import annotations

import ipaddress
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from kflog.constants import Topic
from kflog.log import LogReader, TopicInfo
from replay import _paths
from replay.blueprint import build_blueprint
from replay.log_to_rerun import RunSummary, log_session

APPLICATION_ID = "kflog"


@dataclass(frozen=True)
class ViewedLog:
    """One log shown in the viewer: its summary and the channels kflog could not decode."""

    path: Path
    summary: RunSummary
    foreign: tuple[TopicInfo, ...]


def new_stream(recording_id: str | None = None) -> rr.RecordingStream:
    """A fresh recording stream (no global state), timelines limited to kflog's own four."""
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id or uuid.uuid4().hex)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    return rec


def _method(reader: LogReader) -> str | None:
    for m in reader.messages(Topic.ROLLOUT):
        return str(m.message.sampler)
    return None


def run_labels(paths: Sequence[Path], methods: Sequence[str | None]) -> list[str]:
    """Label per log: its method when that is unique among the logs, else the file stem.

    >>> run_labels([Path("a.mcap"), Path("b.mcap")], ["bo-pi2", "pi2-es-cov"])
    ['bo-pi2', 'pi2-es-cov']
    >>> run_labels([Path("a.mcap"), Path("b.mcap")], ["bo-pi2", "bo-pi2"])
    ['a', 'b']
    """
    labels = []
    for p, m in zip(paths, methods, strict=True):
        unique = m is not None and sum(x == m for x in methods) == 1
        labels.append(m if unique else p.stem)
    seen: dict[str, int] = {}
    out = []
    for lab in labels:
        n = seen.get(_paths.sanitize(lab), 0)
        seen[_paths.sanitize(lab)] = n + 1
        out.append(lab if n == 0 else f"{lab}_{n}")
    return out


def _foreign_text(viewed: Sequence[ViewedLog]) -> str:
    lines = [
        "# Channels kflog could not decode",
        "",
        "Files with no kflog channel at all go through Rerun's own MCAP importer, which",
        "decodes Foxglove and ROS 2 schemas (entities named after the topics, timeline",
        "`message_log_time`). Channels of mixed files are only listed here; convert them",
        "with `rerun mcap convert FILE -o FILE.rrd`.",
        "",
        "| log | topic | schema | encoding | messages |",
        "|---|---|---|---|---|",
    ]
    for v in viewed:
        for f in v.foreign:
            lines.append(
                f"| {v.path.name} | {f.topic} | {f.schema_name or '-'} | {f.encoding} | {f.count} |"
            )
    return "\n".join(lines)


def log_files(
    rec: rr.RecordingStream,
    paths: Sequence[str | Path],
    *,
    progress: Callable[[str], None] | None = None,
) -> list[ViewedLog]:
    """Log every file to ``rec``, then send the blueprint built from what was logged.

    Parameters
    ----------
    rec : rr.RecordingStream
        Target stream; its sink is already set by the caller.
    paths : sequence of path
        kflog logs (demonstration, learn, improve) or foreign MCAP files.
    progress : callable, optional
        Called with one line per file as it is logged.

    Returns
    -------
    list of ViewedLog
    """
    paths = [Path(p) for p in paths]
    readers = [LogReader(p) for p in paths]
    labels = run_labels(paths, [_method(r) for r in readers])
    viewed = []
    for i, (path, reader, label) in enumerate(zip(paths, readers, labels, strict=True)):
        if progress:
            progress(f"[{i + 1}/{len(paths)}] {path} ({reader.size / 1e6:.1f} MB) as '{label}'")
        messages = ((m.topic, m.log_time_ns, m.message) for m in reader.messages())
        color = _paths.RUN_COLORS[i % len(_paths.RUN_COLORS)]
        summary = log_session(rec, messages, run=label, label=label, color=color)
        viewed.append(ViewedLog(path, summary, tuple(reader.foreign_channels)))
    foreign = sorted({f.topic for v in viewed for f in v.foreign})
    for v in viewed:
        if v.foreign and not v.summary.counts:
            # nothing kflog could decode: let Rerun's MCAP importer decode what it knows
            rec.log_file_from_path(v.path)
    if foreign:
        rec.log(
            _paths.FOREIGN,
            rr.TextDocument(_foreign_text(viewed), media_type="text/markdown"),
            static=True,
        )
    rec.send_blueprint(build_blueprint([v.summary for v in viewed], foreign_topics=foreign))
    return viewed


#: Where the viewer's servers listen unless told otherwise (``kflog view --bind``).
DEFAULT_BIND = "127.0.0.1"
#: Run argv[2:] with the parent-death signal set: the server dies with kflog (Linux).
_DIE_WITH_PARENT = (
    "import ctypes, os, signal, sys\n"
    "ctypes.CDLL(None).prctl(1, int(signal.SIGTERM), 0, 0, 0)\n"
    "os.getppid() == int(sys.argv[1]) or sys.exit(1)\n"
    "os.execv(sys.argv[2], sys.argv[2:])\n"
)


def is_loopback(host: str) -> bool:
    """True when every address ``host`` names is a loopback one (reachable from here only).

    >>> is_loopback("127.0.0.1"), is_loopback("::1"), is_loopback("0.0.0.0")
    (True, True, False)
    """
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0]).is_loopback for i in infos)


def connect_host(bind: str) -> str:
    """The address a client on this machine uses to reach a server bound to ``bind``."""
    return {"0.0.0.0": "127.0.0.1", "::": "::1", "": "127.0.0.1"}.get(bind, bind)


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


def _rerun_env() -> dict[str, str]:
    """Environment of a rerun process: an app only (no analytics prompt), plain log text."""
    return {**os.environ, "RERUN_APP_ONLY": "true", "NO_COLOR": "1"}


def rerun_executable() -> str:
    """Path of the ``rerun`` binary of the installed rerun-sdk (else ``rerun`` on PATH)."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / "rerun"
        if exe.is_file():
            return str(exe)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("the rerun binary (rerun-sdk's rerun_cli) is not installed")
    return found


def _wait_listening(host: str, ports: Sequence[int], proc: subprocess.Popen | None, log: Path,
                    timeout: float) -> None:
    deadline = time.monotonic() + timeout
    for port in ports:
        while True:
            try:
                socket.create_connection((host, port), timeout=0.5).close()
                break
            except OSError:
                if proc is not None and proc.poll() is not None:
                    tail = log.read_text(errors="replace").strip().splitlines()[-1:] or [""]
                    raise RuntimeError(f"rerun exited ({proc.returncode}) before listening on "
                                       f"{host}:{port}: {tail[0]}") from None
                if time.monotonic() > deadline:
                    raise RuntimeError(f"rerun is not listening on {host}:{port} after "
                                       f"{timeout:.0f} s (see {log})") from None
                time.sleep(0.05)


@dataclass
class ViewerServer:
    """A ``rerun --serve-web`` process serving one recording: gRPC and the web viewer.

    Attributes
    ----------
    grpc_uri : str
        ``rerun+http://HOST:PORT/proxy``, the address the viewer reads the data from.
    web_port : int
        Port of the web viewer (HTTP).
    host : str
        The address a local client connects to.
    """

    process: subprocess.Popen
    grpc_uri: str
    web_port: int
    host: str
    log: Path

    def close(self, timeout: float = 10.0) -> None:
        """Stop the server process."""
        proc = self.process
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.log.unlink(missing_ok=True)


def serve_web(
    rec: rr.RecordingStream,
    *,
    bind: str = DEFAULT_BIND,
    grpc_port: int = 9876,
    web_port: int = 9090,
    timeout: float = 60.0,
) -> ViewerServer:
    """Serve ``rec`` with Rerun's web viewer, both servers listening on ``bind`` only.

    rerun-sdk 0.41's ``serve_grpc`` and ``serve_web_viewer`` have no bind address (they
    listen on 0.0.0.0), so the ``rerun`` binary of the same package is started instead
    (``rerun --serve-web --bind ADDR``) and ``rec`` streams to it. The process dies with
    this one (Linux: the parent-death signal); call :meth:`ViewerServer.close` to stop it.

    Parameters
    ----------
    rec : rr.RecordingStream
    bind : str
        Listening address of both servers (default 127.0.0.1).
    grpc_port, web_port : int
        The gRPC (data) and HTTP (web viewer) ports.
    timeout : float
        Seconds to wait for the servers.

    Returns
    -------
    ViewerServer
    """
    args = [rerun_executable(), "--serve-web", "--bind", bind, "--port", str(grpc_port),
            "--web-viewer-port", str(web_port)]
    if sys.platform.startswith("linux"):
        args = [sys.executable, "-c", _DIE_WITH_PARENT, str(os.getpid()), *args]
    fd, name = tempfile.mkstemp(prefix="kflog-rerun-", suffix=".log")
    log = Path(name)
    with os.fdopen(fd, "w") as fh:
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=fh, stderr=fh,
                                env=_rerun_env())
    host = connect_host(bind)
    server = ViewerServer(proc, f"rerun+http://{_url_host(host)}:{grpc_port}/proxy", web_port,
                          host, log)
    try:
        _wait_listening(host, [grpc_port, web_port], proc, log, timeout)
        rec.connect_grpc(server.grpc_uri)
    except BaseException:
        server.close()
        raise
    return server


def spawn_viewer(rec: rr.RecordingStream, *, bind: str = DEFAULT_BIND, port: int = 9876,
                 timeout: float = 60.0) -> None:
    """Start the native Rerun viewer listening on ``bind``:``port`` (or reuse one) and connect.

    Like ``RecordingStream.spawn``, which has no bind address (its viewer listens on
    0.0.0.0); the viewer outlives this process, as Rerun's own does.
    """
    host = connect_host(bind)
    try:
        socket.create_connection((host, port), timeout=0.5).close()
        proc = None  # a viewer already listens there: log to it
    except OSError:
        fd, name = tempfile.mkstemp(prefix="kflog-rerun-viewer-", suffix=".log")
        with os.fdopen(fd, "w") as fh:
            proc = subprocess.Popen(
                [rerun_executable(), "--bind", bind, "--port", str(port), "--expect-data-soon"],
                stdin=subprocess.DEVNULL, stdout=fh, stderr=fh, start_new_session=True,
                env=_rerun_env())
        _wait_listening(host, [port], proc, Path(name), timeout)
        Path(name).unlink()  # the viewer keeps writing to its open file, now nameless
    rec.connect_grpc(f"rerun+http://{_url_host(host)}:{port}/proxy")
