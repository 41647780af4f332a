"""Watch a session live: the view's mapping applied to each message as LogWriter writes it.

``kflog record/execute/improve --live [TARGET]`` attach a :class:`LiveSink` to every
:class:`kflog.log.LogWriter` the command creates (``kflog.log.observe_writers``). The
writer calls the sink after each write; the sink only puts the message in a bounded queue
(a full queue drops the message and counts it), and a daemon thread feeds the queue into
one :class:`replay.log_to_rerun.SessionMapper` per log, the same mapping ``kflog view``
uses, so a live session and ``kflog view LOG`` show the same entities and blueprint. The
log on disk stays the source of truth: nothing here can block or fail a write.

Rows of a live session also carry the ``wall_time`` timeline (when the message was
written, to within one batch of the sink's thread).
"""

from __future__ import annotations

import queue
import threading
import time
import uuid
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import rerun as rr

from kflog.errors import InputError
from kflog.log import LogWriter
from replay import _paths
from replay.blueprint import build_blueprint
from replay.log_to_rerun import RunSummary, SessionMapper
from replay.view import ViewerServer, serve_web, spawn_viewer
from schemas import KflogMessage, PointCloud

#: Application id of kflog's recordings (the same as ``kflog view``'s).
APPLICATION_ID = "kflog"
#: Target names accepted besides Rerun URLs and ``.rrd`` paths.
SPAWN, SERVE = "spawn", "serve"
_URL_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")
_BATCH = 5000  # at most this many messages mapped between two flushes of the mappers


@dataclass
class LiveStats:
    """What a live session streamed.

    Attributes
    ----------
    sent : Counter
        Run label -> messages mapped to Rerun.
    dropped : Counter
        Run label -> messages dropped because the queue was full (still in the log).
    errors : int
        Messages the mapping failed on (shown in the log's view, not live).
    summaries : list of RunSummary
        One per log, in the order the logs were opened.
    mapping_cpu_s : float
        CPU time the sink's thread spent mapping and logging (not the writer's).
    """

    sent: Counter = field(default_factory=Counter)
    dropped: Counter = field(default_factory=Counter)
    errors: int = 0
    mapping_cpu_s: float = 0.0
    summaries: list[RunSummary] = field(default_factory=list)

    def format(self) -> str:
        """One line: messages streamed and dropped."""
        return (
            f"live: {sum(self.sent.values())} messages streamed from {len(self.summaries)} "
            f"log(s), {sum(self.dropped.values())} dropped (queue full), {self.errors} "
            f"mapping errors, {self.mapping_cpu_s:.2f} s CPU mapping"
        )


def _blueprint_key(summaries: list[RunSummary]) -> tuple:
    """What the blueprint depends on, bar the camera (resent only when the layout changes)."""
    return tuple(
        (s.run, s.kind, s.method, tuple(sorted(k for k, n in s.counts.items() if n)))
        for s in summaries
    )


class _RunObserver:
    """The observer one LogWriter calls: enqueue, never block, never raise."""

    def __init__(self, sink: LiveSink, key: int) -> None:
        self._sink, self._key = sink, key

    def __call__(self, topic: str, message: KflogMessage, log_time_ns: int) -> None:
        self._sink._put(self._key, topic, message, log_time_ns)

    def on_close(self) -> None:
        self._sink._closing.append(self._key)


class LiveSink:
    """Stream the messages of LogWriters to a Rerun recording stream without blocking them.

    Parameters
    ----------
    rec : rr.RecordingStream
        Where to log (viewer, web server, file or memory: see :func:`open_target`).
    label : str or callable, optional
        Run label of a log (entity paths ``/{label}/...``): a string for every log, a
        function of the log's path, or None for the file stem (as ``kflog view`` labels
        a log without rollouts; an improve log is labelled by its method there, which
        ``kflog improve --live`` passes here).
    max_queue : int
        Messages waiting for the mapping thread; more are dropped (and counted).
    max_queue_bytes : int
        Point-cloud bytes waiting; a cloud beyond this is dropped (and counted).
    refresh_s : float
        Seconds between redraws of what offline is drawn at the end (the path of a
        demonstration) and blueprint updates.
    poll_s : float
        The mapping thread wakes this often and maps everything queued in one batch:
        larger batches cost less per message and take the interpreter from the writing
        thread less often; it is also the latency the viewer adds.
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        *,
        label: str | Callable[[Path], str] | None = None,
        max_queue: int = 20_000,
        max_queue_bytes: int = 256 << 20,
        refresh_s: float = 0.5,
        poll_s: float = 0.1,
    ) -> None:
        self.rec = rec
        self._label = label
        self._queue: queue.Queue = queue.Queue(maxsize=max_queue)
        self._max_bytes = max_queue_bytes
        self._bytes = 0  # cloud bytes queued
        self._bytes_lock = threading.Lock()
        self._refresh_s = refresh_s
        self._poll_s = poll_s
        self._closing: list[int] = []
        self._labels: list[str] = []
        self._base_labels: list[str] = []
        self._mappers: dict[int, SessionMapper] = {}
        self._done: dict[int, RunSummary] = {}
        self._lock = threading.Lock()
        self.stats = LiveStats()
        self._stop = threading.Event()
        self._sent_key: tuple | None = None
        self._thread = threading.Thread(target=self._run, name="kflog-live", daemon=True)
        self._thread.start()

    # -- writer side (caller's thread) -------------------------------------------------
    def observer_for(self, writer: LogWriter) -> _RunObserver:
        """The observer of one writer (a factory for ``kflog.log.observe_writers``)."""
        return self.observer(writer.path)

    def observer(self, path: str | Path) -> _RunObserver:
        """An observer for the log at ``path`` (its run label comes from ``label``)."""
        path = Path(path)
        lab = self._label if isinstance(self._label, str) else (
            self._label(path) if callable(self._label) else path.stem
        )
        with self._lock:  # a repeated label gets _1, _2, ... as in ``kflog view``
            key = len(self._labels)
            n = sum(_paths.sanitize(x) == _paths.sanitize(lab) for x in self._base_labels)
            self._base_labels.append(lab)
            self._labels.append(lab if n == 0 else f"{lab}_{n}")
        return _RunObserver(self, key)

    def _put(self, key: int, topic: str, message: KflogMessage, t: int) -> None:
        size = 0
        if isinstance(message, PointCloud):
            size = int(message.points.nbytes)
            with self._bytes_lock:
                full = self._bytes + size > self._max_bytes
                if not full:
                    self._bytes += size
            if full:
                self.stats.dropped[self._labels[key]] += 1
                return
            # the caller may reuse its arrays once write() returned (LogWriter copies)
            message = message.model_copy(deep=True)
        try:
            self._queue.put_nowait((key, topic, t, message, time.time_ns(), size))
        except queue.Full:
            self._release(size)
            self.stats.dropped[self._labels[key]] += 1

    def _release(self, size: int) -> None:
        if size:
            with self._bytes_lock:
                self._bytes -= size

    # -- mapping thread ----------------------------------------------------------------
    def _mapper(self, key: int) -> SessionMapper:
        m = self._mappers.get(key)
        if m is None:
            color = _paths.RUN_COLORS[key % len(_paths.RUN_COLORS)]
            lab = self._labels[key]
            m = self._mappers[key] = SessionMapper(self.rec, run=lab, label=lab, color=color)
        return m

    def _run(self) -> None:
        last_refresh = 0.0
        while True:
            stopping = self._stop.wait(self._poll_s)
            # logs closed before the drain have all their messages in the queue already
            closed = len(self._closing)
            batch = []
            while len(batch) < _BATCH:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            c0 = time.thread_time()
            touched = set()
            for key, topic, t, msg, wall, size in batch:
                self._release(size)
                touched.add(key)
                try:
                    self._mapper(key).add(topic, t, msg, wall_ns=wall)
                    self.stats.sent[self._labels[key]] += 1
                except Exception:  # the view of the log will show it; live goes on
                    self.stats.errors += 1
            for key in touched:
                self._guard(self._mappers[key].flush)
            self.stats.mapping_cpu_s += time.thread_time() - c0
            if len(batch) < _BATCH:  # drained
                self._finish_closed(closed)
            now = time.monotonic()
            if now - last_refresh > self._refresh_s:
                for m in list(self._mappers.values()):
                    self._guard(m.refresh)
                self._guard(self._send_blueprint)
                last_refresh = now
            if not batch and stopping and self._queue.empty():
                break

    def _guard(self, fn: Callable[[], object]) -> None:
        try:
            fn()
        except Exception:
            self.stats.errors += 1

    def _finish_closed(self, n: int | None = None) -> None:
        """Finish the first ``n`` closed logs (all when None)."""
        for _ in range(len(self._closing) if n is None else n):
            key = self._closing.pop(0)
            m = self._mappers.get(key)
            if m is not None and key not in self._done:
                try:
                    self._done[key] = m.finish()
                except Exception:
                    self.stats.errors += 1

    def _summaries(self) -> list[RunSummary]:
        return [
            self._done[k] if k in self._done else self._mappers[k].summary()
            for k in sorted(self._mappers)
        ]

    def _send_blueprint(self, force: bool = False) -> None:
        runs = [s for s in self._summaries() if s.counts]
        if not runs:
            return
        key = _blueprint_key(runs)
        if force or key != self._sent_key:
            self.rec.send_blueprint(build_blueprint(runs), make_active=True)
            self._sent_key = key

    # -- end -------------------------------------------------------------------------
    def close(self, timeout_s: float = 30.0) -> LiveStats:
        """Map what is queued, finish every log, send the final blueprint and flush.

        Returns the statistics; never raises (a vanished viewer only loses the view).
        """
        self._closing.extend(k for k in range(len(self._labels)) if k not in self._closing)
        self._stop.set()
        self._thread.join(timeout_s)
        self._finish_closed()
        self.stats.summaries = self._summaries()
        self._guard(lambda: self._send_blueprint(force=True))
        self._guard(lambda: self.rec.flush(timeout_sec=min(timeout_s, 5.0)))
        return self.stats


def web_address(web_port: int, grpc_uri: str) -> str:
    """The URL that opens the local web viewer connected to ``grpc_uri``.

    >>> web_address(9090, "rerun+http://127.0.0.1:9876/proxy")
    'http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy'
    """
    import urllib.parse

    return f"http://localhost:{web_port}/?url={urllib.parse.quote(grpc_uri, safe='')}"


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass(frozen=True)
class LiveTarget:
    """An opened target: its stream and, for ``serve``, the web viewer's address."""

    rec: rr.RecordingStream
    kind: str
    url: str | None = None
    server: ViewerServer | None = None

    def close(self) -> None:
        """Disconnect (and stop the web viewer's server of ``serve``)."""
        try:
            self.rec.disconnect()
        finally:
            if self.server is not None:
                self.server.close()


def open_target(
    target: str | None,
    *,
    web_port: int | None = None,
    grpc_port: int | None = None,
) -> LiveTarget:
    """Open a live target: a new recording stream connected to where the data goes.

    Parameters
    ----------
    target : str or None
        None or ``spawn``: spawn the native viewer; ``serve``: serve the web viewer (ports
        picked free unless given) and return its URL; ``rerun+http://HOST:PORT/proxy``
        (or ``rerun://``, ``rerun+https://``): connect to a running viewer or a headless
        sink such as ``rerun --save FILE.rrd --port PORT``; ``FILE.rrd``: write a file
        (refused if it exists).

    Raises
    ------
    InputError
        If the target is none of these, or the .rrd file exists.
    """
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4().hex)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    name = SPAWN if target is None else str(target)
    if name == SPAWN:  # the native viewer, listening on 127.0.0.1 (as `kflog view --spawn`)
        spawn_viewer(rec)
        return LiveTarget(rec, SPAWN)
    if name == SERVE:  # `rerun --serve-web` on 127.0.0.1 (as `kflog view --web`)
        server = serve_web(rec, grpc_port=grpc_port or _free_port(),
                           web_port=web_port or _free_port())
        return LiveTarget(rec, SERVE, web_address(server.web_port, server.grpc_uri), server)
    if name.startswith(_URL_SCHEMES):
        if not name.rstrip("/").endswith("/proxy"):
            raise InputError(f"--live {name}: a Rerun URL ends in /proxy, e.g. "
                             "rerun+http://127.0.0.1:9876/proxy")
        rec.connect_grpc(name)
        return LiveTarget(rec, "connect", name)
    if name.endswith(".rrd"):
        path = Path(name)
        if path.exists():
            raise InputError(f"--live {path}: the file exists; remove it or pick another name")
        if not path.parent.is_dir():
            raise InputError(f"--live {path}: the folder {path.parent} does not exist")
        rec.save(path)
        return LiveTarget(rec, "file", str(path))
    raise InputError(
        f"--live {name!r}: not a live target; give nothing (spawn the viewer), 'serve' (web "
        "viewer), a Rerun URL (rerun+http://HOST:PORT/proxy) or a FILE.rrd"
    )

