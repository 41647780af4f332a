"""``LogWriter``: typed, crash-safe recording of kflog messages to MCAP.

Layout of a kflog log: an MCAP file (zstd chunks, message indexes, summary) whose
channels are all protobuf with the FileDescriptorSet embedded in the schema record.
The session is stored twice: as the metadata record ``kflog.session`` (key ``json``)
and as the first message on ``/kflog/session`` at log time 0. Channel metadata holds
``kflog.schema_version``.

Crash safety: the chunk in progress is closed and handed to the OS (``fsync``-ed by
default) at least every ``flush_interval_s`` seconds of wall time (0.5 s by default) and
every ``flush_bytes`` bytes. The background thread flushes on time on its own; because it
cannot run while the caller's thread holds the GIL in C code (pybullet renders a 640x480
frame holding it ~0.5 s), ``write`` itself also waits for a flush once the last one is
``flush_interval_s`` old. So a SIGKILL loses what was written in the last
``flush_interval_s`` plus the longest stretch the caller then held the GIL: at most 1 s
for every kflog command (record, execute, improve, learn, import).

The file is written as ``NAME.partial`` next to ``NAME`` and renamed to ``NAME`` when
the writer is closed normally; a log interrupted by a crash, a signal or an exception
stays ``NAME.partial`` (finalised unless the process was killed), which
``kflog recover NAME.partial`` turns into ``NAME``. An existing log is never replaced
unless ``overwrite`` is true.

Encoding to protobuf happens on the caller's thread (the message is copied, so the
caller may reuse its arrays); chunking, compression and file I/O happen on a
background thread when ``threaded`` is true (the default).
"""

from __future__ import annotations

import collections
import contextlib
import os
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from mcap.records import Channel, Schema
from mcap.writer import LIBRARY_IDENTIFIER

import schemas as s
from kflog import __version__
from kflog._files import check_new, output_error, partial_path, publish
from kflog.constants import MCAP_PROFILE, SESSION_METADATA, Topic
from kflog.errors import InputError, KflogError, TopicSchemaError
from kflog.log import _signals
from kflog.log._codecs import encoder_for
from kflog.log._mcap_out import ChunkedMcapWriter

#: Key of the channel metadata entry holding the schema version.
SCHEMA_VERSION_KEY = "kflog.schema_version"
_MAX_TIME = 2**64 - 1
_IDLE_SLEEP_S = 0.002
#: Default longest wall time (s) between flushes: with the GIL stretches of a caller
#: that renders (~0.5 s at 640x480), a SIGKILL loses at most 1 s.
FLUSH_INTERVAL_S = 0.5
#: Longest a ``write`` waits for the flush it asked for (a slow disk or a long queue
#: must not stall the caller; the background thread finishes the flush later).
_DUE_FLUSH_WAIT_S = 1.0

#: Called with ``(topic, message, log_time_ns)`` after each successful ``write``; an
#: observer with a callable ``on_close`` attribute also gets ``on_close()`` at close.
Observer = Callable[[str, s.KflogMessage, int], None]
#: Process-wide observer factories (see :func:`observe_writers`).
_OBSERVER_FACTORIES: list[Callable[[LogWriter], Observer | None]] = []


@contextlib.contextmanager
def observe_writers(factory: Callable[[LogWriter], Observer | None]) -> Iterator[None]:
    """Attach ``factory(writer)``'s observer to every LogWriter created inside the block.

    This is how ``--live`` reaches the writers that ``record``, ``execute`` and
    ``improve`` create deep inside kflog; ``factory`` may return None to skip a writer.
    """
    _OBSERVER_FACTORIES.append(factory)
    try:
        yield
    finally:
        _OBSERVER_FACTORIES.remove(factory)


class LogWriter:
    """Write kflog messages to an MCAP file; a context manager that finalises on exit.

    Parameters
    ----------
    path : str or Path
        The log to create. It is written as ``path.partial`` (see :attr:`partial_path`)
        and renamed to ``path`` by a normal :meth:`close`.
    session : SessionInfo, optional
        Who and what the log is about; written as metadata and on ``Topic.SESSION`` at
        time 0. (Writing a SessionInfo on ``Topic.SESSION`` later does the same; the
        metadata record holds the first one.)
    threaded : bool
        Chunk, compress and write on a background thread (default) or on the caller's.
        Without it, time-based flushes only happen inside ``write``.
    flush_interval_s : float
        Longest wall time (s) between flushes of the chunk in progress to the OS
        (default :data:`FLUSH_INTERVAL_S`, 0.5 s). In threaded mode a ``write`` that
        finds the last flush this old waits (at most 1 s) until everything written so
        far is flushed, so a caller that next holds the GIL for a while (which starves
        the background thread) has its messages on disk first.
    flush_bytes : int
        Largest uncompressed chunk; a chunk is sealed and written once it grows past this.
    compress_threads : int
        zstd worker threads when ``threaded`` (chunks are still written in order); 0
        (the default) compresses on the background thread itself. Workers only pay when
        cores are free: on the shared 2-core machine at load 7-8, 2 workers sustained
        12-17 clouds/s and 0 sustained 25-38/s (GIL and CPU contention between the
        threads); see docs/log_format.md, Benchmark.
    compression_level : int
        zstd level. 1 (the default) compresses a 640x480 cloud in about a third of the
        CPU time of level 3 (zstd's and ``mcap``'s default), which is what lets the
        threaded writer sustain a 30 Hz Kinect on a busy 2-core machine; its files are
        ~19 % larger. Use 3 when disk space matters more than CPU.
    max_queue_bytes : int
        In threaded mode, ``write`` blocks while more than this many encoded bytes
        wait for the background thread (bounds memory when the disk is slow).
    fsync : bool
        Also ``os.fsync`` at every flush, so a power cut (not only a crash of this
        process) loses at most ``flush_interval_s`` of data.
    overwrite : bool
        Replace an existing ``path`` (and a ``path.partial`` left by an interrupted run).
        Without it (the default) either raises InputError naming the file.
    observers : sequence of callable
        Each is called as ``observer(topic, message, log_time_ns)`` after every write
        (and ``observer.on_close()``, when present, at close); an observer that raises is
        dropped and counted in :attr:`observer_errors`, so it never breaks writing.
        Observers run on the caller's thread: they must be quick (``replay.live`` queues).

    Examples
    --------
    >>> with LogWriter("demo.mcap", session=info) as w:          # doctest: +SKIP
    ...     w.write(Topic.EE_POSE, pose, log_time_ns=100_000_000)
    """

    def __init__(
        self,
        path: str | Path,
        session: s.SessionInfo | None = None,
        *,
        threaded: bool = True,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        flush_bytes: int = 4 << 20,
        compress_threads: int = 0,
        compression_level: int = 1,
        max_queue_bytes: int = 64 << 20,
        fsync: bool = True,
        overwrite: bool = False,
        observers: Sequence[Observer] = (),
    ) -> None:
        self.path = Path(path)
        self._observers = list(observers)
        self.observer_errors = 0
        self._overwrite = overwrite
        self._partial = partial_path(self.path)
        self._threaded = threaded
        self._flush_interval_s = flush_interval_s
        self._flush_bytes = flush_bytes
        self._max_queue_bytes = max_queue_bytes
        self._fsync = fsync
        check_new(self.path, overwrite=overwrite, what="log")
        if not overwrite and self._partial.exists():
            raise InputError(
                f"{self._partial}: an interrupted log is in the way; recover it with `kflog "
                f"recover {self._partial}`, remove it, or pass --overwrite to replace it"
            )
        try:
            self._fh = open(self._partial, "wb" if overwrite else "xb")  # noqa: SIM115
        except OSError as exc:  # closed in close()
            raise output_error(self.path, exc, what="log") from exc
        self._mcap = ChunkedMcapWriter(
            self._fh,
            chunk_bytes=flush_bytes,
            compress_threads=compress_threads if threaded else 0,
            level=compression_level,
        )
        try:
            self._mcap.start(profile=MCAP_PROFILE,
                             library=f"kflog/{__version__} {LIBRARY_IDENTIFIER}")
            self._fh.flush()  # a crash from now on leaves a recognisable MCAP file
        except OSError as exc:  # e.g. a full disk: nothing that could be recovered
            with contextlib.suppress(OSError):
                self._fh.close()
            with contextlib.suppress(OSError):
                self._partial.unlink()
            raise output_error(self.path, exc, what="log") from exc
        self._topics: dict[str, tuple[type[s.KflogMessage], int]] = {}
        self._schema_ids: dict[type[s.KflogMessage], int] = {}
        self._ops: collections.deque[tuple[Any, ...]] = collections.deque()
        self._enqueued = 0  # bytes, written only by the caller's thread
        self._written = 0  # bytes, written only by the background thread
        self._last_flush = time.monotonic()
        self._due_flush: threading.Event | None = None  # asked by write(), not yet done
        self._stopping = False
        self._closed = False
        self._in_write = False
        self._close_requested = False
        self._published = False
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._session: s.SessionInfo | None = None
        self._lock = threading.Lock()
        if threaded:
            self._thread = threading.Thread(
                target=self._run, name=f"kflog-writer:{self.path.name}", daemon=True
            )
            self._thread.start()
        _signals.register(self)
        for factory in list(_OBSERVER_FACTORIES):
            self._observe(factory, self)
        if session is not None:
            self.write(Topic.SESSION, session, 0)

    def _observe(self, factory: Callable[..., Any], *args: Any) -> Any:
        """Call an observer (or a factory, which adds its observer); never raises."""
        try:
            out = factory(*args)
        except Exception:  # an observer must never break writing
            self.observer_errors += 1
            if factory in self._observers:
                self._observers.remove(factory)
            return None
        if factory in _OBSERVER_FACTORIES and out is not None:
            self._observers.append(out)
        return out

    @property
    def partial_path(self) -> Path:
        """The file being written, ``path.partial``; renamed to ``path`` by :meth:`close`."""
        return self._partial

    @property
    def published(self) -> bool:
        """True once a normal :meth:`close` has renamed the log to :attr:`path`."""
        return self._published

    @property
    def session(self) -> s.SessionInfo | None:
        """The session written so far (from the constructor or on ``Topic.SESSION``)."""
        return self._session

    # -- public API ------------------------------------------------------------------
    def write(self, topic: str, message: s.KflogMessage, log_time_ns: int) -> None:
        """Append one message.

        Parameters
        ----------
        topic : str
            Channel name (see ``kflog.constants.Topic``). One message type per topic.
        message : KflogMessage
            Any model in ``schemas.REGISTRY`` (validated when it was built).
        log_time_ns : int
            Log time in integer nanoseconds, 0 <= t < 2**64.

        Raises
        ------
        TopicSchemaError
            If ``topic`` already carries another message type.
        InputError
            If the writer is closed or the message, topic or time is not acceptable.
        """
        self._check_open()
        model = self._check_args(topic, message, log_time_ns)
        with self._lock:  # one writer may be shared by threads
            self._in_write = True
            try:
                self._write_locked(topic, message, model, log_time_ns)
            finally:
                self._in_write = False
        self._flush_if_due()
        for observer in list(self._observers):
            self._observe(observer, topic, message, log_time_ns)
        if self._close_requested:
            self.close(complete=False)

    def _check_args(self, topic: str, message: object, log_time_ns: object) -> type:
        model = type(message)
        name = getattr(model, "schema_name", None)
        if not isinstance(message, s.KflogMessage) or s.REGISTRY.get(name) is not model:
            raise InputError(
                f"cannot write a {model.__module__}.{model.__qualname__} on topic {topic!r} of "
                f"{self.path}: messages must be one of the models in schemas.REGISTRY"
            )
        if not isinstance(topic, str) or not topic:
            raise InputError(f"topic must be a non-empty string (got {topic!r}) in {self.path}")
        if isinstance(log_time_ns, bool) or not isinstance(log_time_ns, int) or not (
            0 <= log_time_ns <= _MAX_TIME
        ):
            raise InputError(
                f"log_time_ns must be an integer in [0, 2**64) (got {log_time_ns!r}) for "
                f"topic {topic!r} in {self.path}"
            )
        return model

    def _write_locked(
        self, topic: str, message: s.KflogMessage, model: type, log_time_ns: int
    ) -> None:
        known = self._topics.get(topic)
        if known is not None and known[0] is not model:
            raise TopicSchemaError(
                f"topic {topic!r} of {self.path} carries {known[0].__name__} "
                f"({known[0].schema_name}); cannot write a {model.__name__} ({model.schema_name}) "
                "on it: use another topic"
            )
        if topic == Topic.SESSION and isinstance(message, s.SessionInfo):
            if self._session == message and log_time_ns == 0:
                return  # already written by the constructor
            if self._session is None:
                self._session = message
                meta = {"json": message.model_dump_json()}
                meta[SCHEMA_VERSION_KEY] = str(message.schema_version)
                self._submit(("metadata", SESSION_METADATA, meta), 0)
        encoder = encoder_for(model)
        try:
            data = encoder.encode(message, log_time_ns)
        except (ValueError, TypeError, OverflowError) as exc:
            raise InputError(
                f"cannot encode {model.__name__} for topic {topic!r} of {self.path}: {exc}"
            ) from exc
        channel_id = self._new_channel(topic, model, encoder) if known is None else known[1]
        self._submit(("message", channel_id, log_time_ns, data), len(data))

    def flush(self, timeout_s: float = 10.0) -> None:
        """Hand everything written so far to the OS (and fsync); block until done.

        The background thread flushes on its own every ``flush_interval_s``, but it can
        only run when the caller's thread lets go of the GIL: a caller that next spends
        seconds in C code holding it (pybullet rendering a 640x480 frame holds it ~0.5 s)
        calls this first, so what it wrote is on disk before it goes quiet. Does nothing
        once closed. In threaded mode it waits at most ``timeout_s``.
        """
        if self._closed:
            return
        self._check_open()
        if self._thread is None:
            with self._lock:
                self._guarded(self._maybe_flush, True)
            self._check_open()
            return
        done = threading.Event()
        with self._lock:
            self._ops.append(("flush", done))
        deadline = time.monotonic() + timeout_s
        while not done.wait(0.01):
            if not self._thread.is_alive() or time.monotonic() > deadline:
                break
        self._check_open()

    def _flush_if_due(self) -> None:
        """In threaded mode, wait (bounded) for a flush once the last one is old.

        The background thread flushes on time by itself, but only when it gets the GIL;
        doing it here, on the caller's thread, bounds a crash's loss whatever the caller
        does next. At most one such flush is queued at a time.
        """
        if self._thread is None or self._closed:
            return
        if time.monotonic() - self._last_flush < self._flush_interval_s:
            return
        pending = self._due_flush
        if pending is not None and not pending.is_set():
            return  # asked already: the background thread is catching up
        done = threading.Event()
        self._due_flush = done
        self._ops.append(("flush", done))
        deadline = time.monotonic() + _DUE_FLUSH_WAIT_S
        while not done.wait(0.01):
            if not self._thread.is_alive() or time.monotonic() > deadline:
                break

    def close(self, *, complete: bool = True) -> None:
        """Finalise the file (index, summary, footer). Calling it again does nothing.

        Parameters
        ----------
        complete : bool
            Rename ``path.partial`` to ``path`` (the default). False keeps the finalised
            file as ``path.partial``: the log of an interrupted run (a signal, an
            exception in the ``with`` block), which ``kflog recover`` can rename.

        Raises
        ------
        OutputError
            If the disk refused a write (full, read-only: an ``OSError``), naming ``path``;
            what was written stays in ``path.partial`` (``kflog`` commands remove it).
        KflogError
            If writing failed otherwise (what was written stays in ``path.partial``).
        InputError
            If ``path`` appeared meanwhile and ``overwrite`` is false (the log stays in
            ``path.partial``).
        """
        if self._closed:
            return
        self._closed = True
        try:
            if self._thread is not None:
                self._stopping = True
                self._thread.join()
            elif self._error is None:
                self._guarded(self._finish)
        finally:
            try:
                self._fh.close()  # flushes what the buffer still holds
            except OSError as exc:  # a full disk: reported below, like any write error
                self._error = self._error or exc
            _signals.unregister(self)
            for observer in list(self._observers):
                on_close = getattr(observer, "on_close", None)
                if callable(on_close):
                    self._observe(on_close)
        if isinstance(self._error, OSError):  # a full disk, a read-only folder
            raise output_error(self.path, self._error, what="log") from self._error
        if self._error is not None:
            raise KflogError(f"writing {self.path} failed (what was written is in "
                             f"{self._partial}): {self._error}") from self._error
        if complete:
            publish(self._partial, self.path, overwrite=self._overwrite, what="log")
            self._published = True

    @property
    def closed(self) -> bool:
        """True once the file is finalised."""
        return self._closed

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close(complete=exc_type is None)

    # -- internals --------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise InputError(f"log {self.path} is closed; open a new LogWriter to write more")
        if isinstance(self._error, OSError):
            raise output_error(self.path, self._error, what="log") from self._error
        if self._error is not None:
            raise KflogError(f"writing {self.path} failed: {self._error}") from self._error

    def _new_channel(self, topic: str, model: type[s.KflogMessage], encoder: Any) -> int:
        schema_id = self._schema_ids.get(model)
        if schema_id is None:
            schema_id = len(self._schema_ids) + 1
            self._schema_ids[model] = schema_id
            self._submit(("schema", schema_id, encoder.schema_name, encoder.schema_data), 0)
        channel_id = len(self._topics) + 1
        self._topics[topic] = (model, channel_id)
        meta = {SCHEMA_VERSION_KEY: str(model.schema_version)}
        self._submit(("channel", channel_id, topic, schema_id, meta), 0)
        return channel_id

    def _submit(self, op: tuple[Any, ...], size: int) -> None:
        if self._thread is None:
            self._guarded(self._apply, op, size)
            if self._error is not None:
                self._check_open()
            return
        self._enqueued += size
        self._ops.append(op)
        # Back-pressure without locks (a signal handler may close us mid-call).
        while self._enqueued - self._written > self._max_queue_bytes:
            if not self._thread.is_alive():
                self._check_open()
                break
            time.sleep(_IDLE_SLEEP_S)

    def _apply(self, op: tuple[Any, ...], size: int) -> None:
        kind = op[0]
        if kind == "message":
            self._mcap.add_message(op[1], op[2], op[3])
        elif kind == "metadata":
            self._mcap.add_metadata(op[1], op[2])
        elif kind == "schema":
            schema = Schema(id=op[1], name=op[2], encoding="protobuf", data=op[3])
            self._mcap.register_schema(schema)
        elif kind == "flush":
            try:
                self._maybe_flush(force=True)
            finally:
                op[1].set()
            return
        else:
            self._mcap.register_channel(
                Channel(id=op[1], topic=op[2], message_encoding="protobuf", schema_id=op[3],
                        metadata=op[4])
            )
        self._written += size
        self._maybe_flush()

    def _maybe_flush(self, force: bool = False) -> None:
        """Write finished chunks; every ``flush_interval_s`` (or ``force``), flush
        everything (and fsync)."""
        self._mcap.write_done()
        if not force and time.monotonic() - self._last_flush < self._flush_interval_s:
            return
        if self._mcap.pending_messages:
            self._mcap.flush()
            if self._fsync:
                os.fsync(self._fh.fileno())
        self._last_flush = time.monotonic()

    def _finish(self) -> None:
        self._mcap.finish()
        if self._fsync:
            os.fsync(self._fh.fileno())

    def _guarded(self, fn: Any, *args: Any) -> None:
        try:
            fn(*args)
        except BaseException as exc:  # reported to the caller by write()/close()
            self._error = exc

    def _run(self) -> None:
        """Background thread: apply queued operations, flush on time and size, finish."""
        try:
            while True:
                try:
                    op = self._ops.popleft()
                except IndexError:
                    if self._stopping:
                        break
                    self._maybe_flush()
                    time.sleep(_IDLE_SLEEP_S)
                    continue
                size = len(op[3]) if op[0] == "message" else 0
                self._apply(op, size)
            self._finish()
        except BaseException as exc:
            self._error = exc

    def _close_from_signal(self, complete: bool = False) -> None:
        """Called by the SIGINT/SIGTERM handler on the main thread (the log stays
        ``.partial``) and at interpreter exit (``complete``: renamed)."""
        if self._closed:
            return
        if self._in_write and self._thread is None:
            self._close_requested = True  # write() finishes its record, then closes
            return
        try:
            self.close(complete=complete)
        except KflogError:
            pass  # already recorded; the handler must not raise in the caller's frame
