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

A viewer that is not there costs the run at most :data:`MAX_ADDED_S` (2 s): a Rerun URL
(and the native viewer) is checked with a TCP connection first (``connect_grpc`` of
rerun-sdk 0.41 blocks 5 s on an address where nothing listens, and its ``disconnect`` 5 s
more), and the sink's thread checks every :data:`CHECK_S` that the viewer took what was
sent (``rec.flush`` with a timeout: it fails at once when the gRPC connection is
severed). Messages for a viewer that is unreachable, or stopped answering, are not
mapped; they are counted in :attr:`LiveStats.undelivered` and the summary says how many
the viewer never got.
"""

from __future__ import annotations

import queue
import socket
import threading
import time
import urllib.parse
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
from replay.view import DEFAULT_BIND, ViewerServer, connect_host, serve_web, spawn_viewer
from schemas import KflogMessage, PointCloud

#: Application id of kflog's recordings (the same as ``kflog view``'s).
APPLICATION_ID = "kflog"
#: Target names accepted besides Rerun URLs and ``.rrd`` paths.
SPAWN, SERVE = "spawn", "serve"
_URL_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")
_BATCH = 5000  # at most this many messages mapped between two flushes of the mappers
#: Most wall time (s) an unreachable or dying ``--live`` viewer may add to a run.
MAX_ADDED_S = 2.0
#: Longest the TCP check of a viewer may take (s).
CONNECT_TIMEOUT_S = 0.5
#: The sink's thread checks that a remote viewer took what was sent after every batch,
#: at most this often (s); the check waits at most :data:`CHECK_WAIT_S`.
CHECK_S = 0.1
CHECK_WAIT_S = 0.5
#: A remote viewer that took nothing for this long (s) is gone (frozen, or not a viewer).
STALL_S = 2.0
#: Longest the final flush to a remote viewer may wait (s).
FINAL_FLUSH_S = 1.0
#: Longest :meth:`LiveTarget.close` waits for rerun to disconnect from a remote viewer (s).
DISCONNECT_WAIT_S = 0.25


@dataclass
class LiveStats:
    """What a live session streamed.

    Attributes
    ----------
    sent : Counter
        Run label -> messages mapped to Rerun.
    dropped : Counter
        Run label -> messages dropped because the queue was full (still in the log).
    undelivered : Counter
        Run label -> messages the viewer never got (still in the log): every message
        once the viewer was found unreachable, and those sent since it last took
        what was sent (at most one batch, :data:`CHECK_S`, which it may have got).
    unreachable : str
        Why the viewer got nothing more ("" while it answered): "nothing accepts
        connections at URL" or "the viewer stopped answering at HH:MM:SS".
    errors : int
        Messages the mapping failed on (shown in the log's view, not live).
    logs : int
        Logs observed (those the viewer got nothing of included).
    summaries : list of RunSummary
        One per log mapped, in the order the logs were opened.
    mapping_cpu_s : float
        CPU time the sink's thread spent mapping and logging (not the writer's).
    """

    sent: Counter = field(default_factory=Counter)
    dropped: Counter = field(default_factory=Counter)
    undelivered: Counter = field(default_factory=Counter)
    unreachable: str = ""
    logs: int = 0
    errors: int = 0
    mapping_cpu_s: float = 0.0
    summaries: list[RunSummary] = field(default_factory=list)

    def format(self) -> str:
        """One line: messages streamed, dropped and never delivered."""
        lost = ""
        if self.unreachable:
            lost = (f", {sum(self.undelivered.values())} never reached the viewer "
                    f"({self.unreachable}; the log has them)")
        return (
            f"live: {sum(self.sent.values())} messages streamed from "
            f"{max(self.logs, len(self.summaries))} "
            f"log(s), {sum(self.dropped.values())} dropped (queue full){lost}, {self.errors} "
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
    address : (str, int), optional
        Host and port of a remote viewer (:attr:`LiveTarget.address`): after each batch
        (at most every ``check_s``) the mapping thread checks the viewer took it, and
        stops sending (counting in ``stats.undelivered``) once it did not.
    reachable : bool
        False when the viewer was unreachable from the start (:attr:`LiveTarget.reachable`):
        nothing is mapped, every message is counted as undelivered.
    check_s : float
        Least seconds between two checks of ``address``.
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
        address: tuple[str, int] | None = None,
        reachable: bool = True,
        check_s: float = CHECK_S,
    ) -> None:
        self.rec = rec
        self._address = address
        self._check_s = check_s
        self._last_check = time.monotonic()
        self._unconfirmed: Counter = Counter()  # sent since the viewer last answered
        self._stalled_since: float | None = None  # monotonic time of the first timeout
        self._lost = not reachable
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
        if not reachable:
            where = f"{address[0]}:{address[1]}" if address else "the target"
            self.stats.unreachable = f"nothing accepts connections at {where}"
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
        if self._lost:  # the viewer is gone: count, do not even queue
            self.stats.undelivered[self._labels[key]] += 1
            return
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
                if self._lost:
                    self.stats.undelivered[self._labels[key]] += 1
                    continue
                touched.add(key)
                try:
                    self._mapper(key).add(topic, t, msg, wall_ns=wall)
                    self.stats.sent[self._labels[key]] += 1
                    if self._address is not None:
                        self._unconfirmed[self._labels[key]] += 1
                except Exception:  # the view of the log will show it; live goes on
                    self.stats.errors += 1
            for key in touched:
                self._guard(self._mappers[key].flush)
            self.stats.mapping_cpu_s += time.thread_time() - c0
            if touched:
                self._check_viewer()  # did the viewer take this batch?
            if len(batch) < _BATCH:  # drained
                self._finish_closed(closed)
            now = time.monotonic()
            if now - last_refresh > self._refresh_s and not self._lost:
                for m in list(self._mappers.values()):
                    self._guard(m.refresh)
                self._guard(self._send_blueprint)
                last_refresh = now
            if not batch and stopping and self._queue.empty():
                break

    def _check_viewer(self, force: bool = False, timeout_s: float = CHECK_WAIT_S) -> None:
        """After a batch (at most every ``check_s``, or ``force``): did the remote viewer
        take what was sent?

        ``rec.flush`` fails at once when rerun's gRPC connection is severed (the viewer
        died) and times out when the viewer is slow or frozen. The viewer counts as gone
        when the connection is severed, it no longer accepts connections, or it took
        nothing for :data:`STALL_S` (one timeout while the sink is closing, or at the
        final check). Once gone, what was sent since the last good check and all that
        follows is counted as undelivered.
        """
        if self._address is None or self._lost:
            return
        now = time.monotonic()
        if not force and now - self._last_check < self._check_s:
            return
        self._last_check = now
        try:
            self.rec.flush(timeout_sec=timeout_s)
        except Exception:  # noqa: BLE001 - rerun raises RuntimeError; any failure counts
            timed_out = time.monotonic() - now >= 0.9 * timeout_s
            if not timed_out or not viewer_reachable(self._address):
                self._mark_lost("the viewer stopped answering at " + time.strftime("%H:%M:%S"))
                return
            if self._stalled_since is None:
                self._stalled_since = now
            if force or self._stop.is_set() or now - self._stalled_since >= STALL_S:
                self._mark_lost("the viewer stopped taking data at " + time.strftime(
                    "%H:%M:%S", time.localtime(time.time() - (now - self._stalled_since))))
            return  # slow: what is unconfirmed is checked again after the next batch
        self._stalled_since = None
        self._unconfirmed.clear()

    def _mark_lost(self, why: str) -> None:
        self._lost = True
        self.stats.unreachable = why
        for label, n in self._unconfirmed.items():
            self.stats.sent[label] -= n
            self.stats.undelivered[label] += n
        self._unconfirmed.clear()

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

        Returns the statistics; never raises (a vanished viewer only loses the view,
        and costs at most ``CONNECT_TIMEOUT_S + FINAL_FLUSH_S`` here).
        """
        self._closing.extend(k for k in range(len(self._labels)) if k not in self._closing)
        self._stop.set()
        self._thread.join(timeout_s)
        self._finish_closed()
        self.stats.summaries = self._summaries()
        self.stats.logs = len(self._labels)
        if not self._lost:
            self._guard(lambda: self._send_blueprint(force=True))
            if self._address is not None:  # did the viewer get it all? (at most 1 s)
                self._check_viewer(force=True, timeout_s=min(timeout_s, FINAL_FLUSH_S))
            else:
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


def _skip_rerun_shutdown() -> None:
    """Drop rerun's ``atexit`` hook, which waits for every stream's connection (for ever
    for a frozen viewer). kflog closes its own streams; the stuck one is abandoned."""
    import atexit

    hook = getattr(rr, "rerun_shutdown", None)
    if hook is not None:
        atexit.unregister(hook)


def viewer_reachable(address: tuple[str, int], timeout_s: float = CONNECT_TIMEOUT_S) -> bool:
    """True if something accepts a TCP connection at ``address`` within ``timeout_s``."""
    try:
        socket.create_connection(address, timeout=timeout_s).close()
    except OSError:
        return False
    return True


def url_address(url: str) -> tuple[str, int]:
    """Host and port of a Rerun URL (``rerun://`` is HTTPS; default ports 443 / 80).

    >>> url_address("rerun+http://127.0.0.1:9876/proxy")
    ('127.0.0.1', 9876)
    """
    parts = urllib.parse.urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = None
        if parts.netloc.rpartition(":")[2]:
            raise InputError(f"--live {url!r}: the port is not a number in 1..65535") from None
    if not parts.hostname:
        raise InputError(f"--live {url!r}: no host, e.g. rerun+http://127.0.0.1:9876/proxy")
    return parts.hostname, port or (80 if parts.scheme == "rerun+http" else 443)


@dataclass(frozen=True)
class LiveTarget:
    """An opened target: its stream and, for ``serve``, the web viewer's address.

    ``address`` is the remote viewer's host and port (a Rerun URL, the native viewer),
    ``reachable`` False when nothing accepted connections there (the stream is then
    not connected at all: see :class:`LiveSink`).
    """

    rec: rr.RecordingStream
    kind: str
    url: str | None = None
    server: ViewerServer | None = None
    address: tuple[str, int] | None = None
    reachable: bool = True

    def sink(self, **kwargs: object) -> LiveSink:
        """A :class:`LiveSink` on this target that checks the remote viewer, if any."""
        return LiveSink(self.rec, address=self.address, reachable=self.reachable,
                        **kwargs)  # type: ignore[arg-type]

    def close(self) -> None:
        """Disconnect (and stop the web viewer's server of ``serve``).

        A remote viewer is waited for at most :data:`DISCONNECT_WAIT_S`: rerun's
        ``disconnect`` (run on a daemon thread; it lets go of the GIL) tries to reach a
        viewer that went away for 5 s, and a frozen one (SIGSTOP, or a server that
        accepts connections and never answers) for ever; then rerun's own exit hook,
        which would wait for it too, is dropped, so the process still exits.
        """
        try:
            if self.address is None:
                self.rec.disconnect()
            elif self.reachable:  # rerun waits 5 s, or for ever, for a viewer gone away
                done = threading.Thread(target=self.rec.disconnect, daemon=True)
                done.start()
                done.join(DISCONNECT_WAIT_S)
                if done.is_alive():  # a frozen viewer: rerun's exit hook would hang too
                    _skip_rerun_shutdown()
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
        spawn_viewer(rec)  # reuses or starts it, and waits for it to listen
        return LiveTarget(rec, SPAWN, address=(connect_host(DEFAULT_BIND), 9876))
    if name == SERVE:  # `rerun --serve-web` on 127.0.0.1 (as `kflog view --web`)
        server = serve_web(rec, grpc_port=grpc_port or _free_port(),
                           web_port=web_port or _free_port())
        return LiveTarget(rec, SERVE, web_address(server.web_port, server.grpc_uri), server)
    if name.startswith(_URL_SCHEMES):
        if not name.rstrip("/").endswith("/proxy"):
            raise InputError(f"--live {name!r}: a Rerun URL ends in /proxy, e.g. "
                             "rerun+http://127.0.0.1:9876/proxy")
        address = url_address(name)
        if not viewer_reachable(address):  # connect_grpc would block 5 s, then drop all
            return LiveTarget(rec, "connect", name, address=address, reachable=False)
        rec.connect_grpc(name)
        return LiveTarget(rec, "connect", name, address=address)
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

