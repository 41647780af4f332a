"""``LogReader``: typed, validated messages of a kflog log, by topic and time range.

A channel is kflog's when its schema is protobuf, its schema name is in
``schemas.REGISTRY`` and its metadata carries ``kflog.schema_version``; every other
channel (JSON, schemaless, other protobuf, Foxglove data written by other tools) is
listed in ``foreign_channels`` and skipped.
"""

from __future__ import annotations

import heapq
import json
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel
from pydantic import ValidationError

import schemas as s
from kflog.constants import SESSION_METADATA, Topic
from kflog.errors import LogFormatError
from kflog.log import _index
from kflog.log._codecs import decoder_for
from kflog.log.writer import SCHEMA_VERSION_KEY


def _first(pair: tuple) -> tuple:
    return pair[0]


def validation_reasons(err: ValidationError, limit: int = 3) -> str:
    """The reasons of a pydantic error on one line: ``field a.b: message; ...``.

    Values appear as the models' messages quote them (``repr``: escaped), never raw.
    """
    parts = []
    for e in err.errors()[:limit]:
        msg = str(e["msg"]).removeprefix("Value error, ")
        loc = ".".join(str(x) for x in e["loc"])
        parts.append(f"field {loc}: {msg}" if loc else msg)
    more = len(err.errors()) - limit
    return "; ".join(parts) + (f"; and {more} more" if more > 0 else "")


#: Blocks with at most this many messages are decoded on the read-ahead workers.
_DECODE_AHEAD_MAX = 16


class RecoveredLogWarning(UserWarning):
    """A log had no footer (the recording crashed); its complete chunks were read."""


@dataclass(frozen=True)
class TopicInfo:
    """One channel: topic, schema name and version, message encoding, message count."""

    topic: str
    schema_name: str
    schema_version: int | None
    encoding: str
    count: int


@dataclass(frozen=True)
class LogMessage:
    """A decoded message and when it was logged."""

    topic: str
    log_time_ns: int
    message: s.KflogMessage


class LogReader:
    """Read a kflog log (finalised, or truncated by a crash).

    Parameters
    ----------
    path : str or Path
        The MCAP file.
    verify_crcs : bool
        Check every chunk's CRC32 while reading messages (catches corruption that still
        decompresses; costs ~15 % of the CPU time of reading point clouds).

    Raises
    ------
    LogFormatError
        If the file is not MCAP or is corrupt (names the path and byte offset).

    Warns
    -----
    RecoveredLogWarning
        If the file was not finalised; says how many messages were recovered.
    """

    def __init__(self, path: str | Path, *, verify_crcs: bool = True) -> None:
        self.path = Path(path)
        self._index = _index.build_index(self.path)
        self._index.verify_crcs = verify_crcs
        self._decoders: dict[int, Callable[[bytes], s.KflogMessage]] = {}
        self._foreign: list[TopicInfo] = []
        self._topics: dict[str, TopicInfo] = {}
        for channel in self._index.channels.values():
            self._classify(channel)
        self.recovered_messages = 0 if self.finalised else self._index.scanned_messages
        if not self.finalised:
            warnings.warn(
                f"{self.path} was not finalised (the recording stopped abruptly): recovered "
                f"{self.recovered_messages} messages from its complete chunks, dropped the last "
                f"{self._index.bytes_dropped} bytes; `kflog recover` rewrites it as a valid log",
                RecoveredLogWarning,
                stacklevel=2,
            )
        self.session = self._read_session()

    # -- properties -------------------------------------------------------------------
    @property
    def finalised(self) -> bool:
        """True if the file has its summary and footer (it was closed properly)."""
        return self._index.finalised

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """kflog channels by topic."""
        return dict(self._topics)

    @property
    def foreign_channels(self) -> list[TopicInfo]:
        """Channels kflog cannot decode (listed, skipped by ``messages``)."""
        return list(self._foreign)

    @property
    def time_range(self) -> tuple[int, int] | None:
        """(first, last) log time in ns over all channels, or None for an empty log."""
        if self._index.start_time is None or self._index.end_time is None:
            return None
        return self._index.start_time, self._index.end_time

    @property
    def size(self) -> int:
        """File size in bytes."""
        return self._index.size

    @property
    def bytes_dropped(self) -> int:
        """Bytes of an incomplete tail that could not be read (0 when finalised)."""
        return self._index.bytes_dropped

    # -- messages ---------------------------------------------------------------------
    def messages(
        self,
        topics: str | Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[LogMessage]:
        """Decoded, validated messages in log-time order.

        Parameters
        ----------
        topics : str or iterable of str, optional
            Only these topics (all kflog topics when None). Topics not in the log (or
            foreign) yield nothing.
        start_ns, end_ns : int, optional
            Only messages with ``start_ns <= log_time_ns < end_ns``.

        Yields
        ------
        LogMessage
            Point clouds come back as ``schemas.PointCloud`` with numpy arrays.
        """
        ids = self._channel_ids(topics)
        for channel, msg, _, decoded in self._iter_raw(ids, start_ns, end_ns, decode=True):
            yield LogMessage(channel.topic, msg.log_time, decoded)

    def _iter_raw(
        self,
        channel_ids: frozenset[int] | None,
        start_ns: int | None = None,
        end_ns: int | None = None,
        ordered: bool = True,
        decode: bool = False,
    ) -> Iterator[tuple[Channel, _index.RawMessage, int, s.KflogMessage | None]]:
        """(channel, message record, block offset, decoded or None) of the selected channels.

        ``ordered`` merges blocks by log time (ties in file order), keeping at most the
        blocks whose time ranges overlap in memory; otherwise file order.
        """
        lo = 0 if start_ns is None else start_ns
        hi = 2**64 if end_ns is None else end_ns
        blocks = [
            b
            for b in self._index.blocks
            if b.end_time >= lo and b.start_time < hi
            and (channel_ids is None or b.channel_ids is None or b.channel_ids & channel_ids)
        ]
        blocks.sort(key=lambda b: (b.start_time, b.offset) if ordered else (b.offset, 0))
        channels = self._index.channels

        def select(i: int, records: list[_index.RawMessage]) -> list[tuple]:
            """On a worker: keep the wanted messages of block i, decoded if asked.

            Only blocks of few (large) messages are decoded here: decoding many small
            ones is pure Python, which threads cannot overlap (the GIL).
            """
            offset, out = blocks[i].offset, []
            decode_here = decode and len(records) <= _DECODE_AHEAD_MAX
            for rec in records:
                if not lo <= rec.log_time < hi:
                    continue
                if channel_ids is not None and rec.channel_id not in channel_ids:
                    continue
                channel = channels.get(rec.channel_id)
                if channel is None:
                    raise LogFormatError(
                        self.path, offset, f"message on unknown channel id {rec.channel_id}"
                    )
                value = self._decode(channel, rec, offset) if decode_here else None
                out.append((channel, rec, offset, value))
            return out

        # Blocks leave the heap in list order, so the next ones are read, decompressed
        # and decoded ahead on worker threads.
        with _index.Prefetcher(self._index, blocks, select) as ahead:
            heap: list[tuple] = []
            for i, b in enumerate(blocks):
                heapq.heappush(heap, ((b.start_time, b.offset, -1) if ordered else (i, 0, -1), i))
            while heap:
                key, item = heapq.heappop(heap)
                if not isinstance(item, int):
                    yield self._finish(item, decode)
                    continue
                entries = ahead.get(item)
                keys = [
                    (e[1].log_time, e[2], j) if ordered else (key[0], 1, j)
                    for j, e in enumerate(entries)
                ]
                if keys and (not heap or max(keys) < heap[0][0]):
                    # Nothing else comes before this block's last message (the usual
                    # case: time-disjoint chunks): yield it sorted, skipping the heap.
                    for _, entry in sorted(zip(keys, entries, strict=True), key=_first):
                        yield self._finish(entry, decode)
                    continue
                for k, entry in zip(keys, entries, strict=True):
                    heapq.heappush(heap, (k, entry))

    def _finish(self, entry: tuple, decode: bool) -> tuple:
        """Decode an entry on this thread if the worker left it undecoded."""
        if decode and entry[3] is None:
            return (*entry[:3], self._decode(*entry[:3]))
        return entry

    def _decode(self, channel: Channel, msg: _index.RawMessage, offset: int) -> s.KflogMessage:
        try:
            return self._decoders[channel.id](msg.data)
        except ValidationError as exc:  # decoded, but not a valid (or plausible) message
            raise LogFormatError(
                self.path,
                offset,
                f"message on {channel.topic!r} at log time {msg.log_time} ns "
                f"({self._topics[channel.topic].schema_name}) is refused: "
                f"{validation_reasons(exc)}",
            ) from exc
        except Exception as exc:  # protobuf DecodeError, ...
            raise LogFormatError(
                self.path,
                offset,
                f"message on {channel.topic!r} at log time {msg.log_time} ns does not decode as "
                f"{self._topics[channel.topic].schema_name}: {exc}",
            ) from exc

    def _channel_ids(self, topics: str | Iterable[str] | None) -> frozenset[int]:
        if isinstance(topics, str):
            topics = [topics]
        wanted = None if topics is None else {str(t) for t in topics}
        return frozenset(
            cid
            for cid, ch in self._index.channels.items()
            if cid in self._decoders and (wanted is None or ch.topic in wanted)
        )

    # -- set-up -----------------------------------------------------------------------
    def _classify(self, channel: Channel) -> None:
        schema = self._index.schemas.get(channel.schema_id)
        count = self._index.counts.get(channel.id, 0)
        version = channel.metadata.get(SCHEMA_VERSION_KEY)
        name = schema.name if schema is not None else ""
        info = TopicInfo(
            topic=channel.topic,
            schema_name=name,
            schema_version=int(version) if version and version.isdigit() else None,
            encoding=channel.message_encoding,
            count=count,
        )
        usable = (
            schema is not None
            and schema.encoding == "protobuf"
            and channel.message_encoding == "protobuf"
            and name in s.REGISTRY
            and info.schema_version is not None
            and channel.topic not in self._topics
        )
        if usable:
            try:
                self._decoders[channel.id] = decoder_for(name, schema.data)
            except ValueError:
                usable = False
        if usable:
            self._topics[channel.topic] = info
        else:
            self._foreign.append(info)

    def _read_session(self) -> s.SessionInfo | None:
        for m in self._index.metadata:
            if m.name == SESSION_METADATA and "json" in m.metadata:
                try:
                    return s.SessionInfo.model_validate(json.loads(m.metadata["json"]))
                except Exception as exc:
                    raise LogFormatError(
                        self.path, None, f"metadata {SESSION_METADATA!r} is no SessionInfo: {exc}"
                    ) from exc
        if Topic.SESSION in self._topics:
            for m in self.messages(Topic.SESSION):
                if isinstance(m.message, s.SessionInfo):
                    return m.message
        return None

    def __repr__(self) -> str:
        state = "finalised" if self.finalised else "not finalised"
        return f"LogReader({str(self.path)!r}, {len(self._topics)} topics, {state})"
