"""``inspect_log``: what an MCAP log holds, checked against its own records (``kflog info``).

By default every record is read: each chunk is decompressed and its CRC32 checked,
message indexes are compared with the messages of their chunk, the summary (chunk
indexes, statistics, schemas, channels, metadata indexes) with the data section, and
the session metadata is validated by ``schemas.SessionInfo`` and compared with the
``/kflog/session`` message; then every kflog message is decoded and validated as
``LogReader`` does (a pose beyond ``schemas.WORKSPACE_BOUND_M`` is a problem).
``check=False`` reads only the footer, the summary, the message indexes and the
metadata (the summary CRC and the statistics are still compared with the message
indexes). Nothing is trusted and nothing raises: every
disagreement is a :class:`Problem` with the byte offset where it is.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from mcap.opcode import Opcode
from mcap.records import Channel, Header, MessageIndex, Metadata, Schema
from pydantic import ValidationError

import schemas as s
from kflog.constants import SESSION_METADATA, Topic
from kflog.errors import LogFormatError, describe_validation_error
from kflog.log import _check
from kflog.log._codecs import decoder_for
from kflog.log._index import _FOOTER_TAIL, _RECORD_HEAD, MAGIC
from kflog.log.writer import SCHEMA_VERSION_KEY


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a file: where (byte offset; None if unknown) and what."""

    offset: int | None
    reason: str

    def describe(self, path: str | Path) -> str:
        """``PATH at byte offset N: reason``, as a ``LogFormatError`` says it."""
        return str(LogFormatError(path, self.offset, self.reason))


@dataclass
class TopicStats:
    """One channel of a log.

    ``first_ns``/``last_ns`` are None when unknown (no messages, or ``check=False`` on a
    file without message indexes); ``compression`` lists the compressions of the
    ``chunks`` chunks that hold its messages (``"none"`` for uncompressed chunks).
    """

    channel_id: int
    topic: str
    schema_name: str
    schema_version: int | None
    encoding: str
    kflog: bool
    count: int
    first_ns: int | None = None
    last_ns: int | None = None
    chunks: int = 0
    compression: tuple[str, ...] = ()

    @property
    def rate_hz(self) -> float | None:
        """Mean rate ``(count - 1) / (last - first)`` in Hz; None for fewer than 2 instants."""
        if self.first_ns is None or self.last_ns is None or self.count < 2:
            return None
        span = self.last_ns - self.first_ns
        return (self.count - 1) * 1e9 / span if span > 0 else None

    def to_json(self) -> dict[str, Any]:
        """The fields documented in docs/log_format.md (``kflog info --json``)."""
        rate = self.rate_hz
        return {
            "topic": self.topic, "channel_id": self.channel_id, "schema": self.schema_name,
            "schema_version": self.schema_version, "encoding": self.encoding,
            "kflog": self.kflog, "count": self.count,
            "rate_hz": None if rate is None else round(rate, 6),
            "first_ns": self.first_ns, "last_ns": self.last_ns,
            "compression": list(self.compression), "chunks": self.chunks,
        }


@dataclass
class LogInfo:
    """What ``inspect_log`` found in one file."""

    path: Path
    checked: bool
    size: int | None = None
    mcap: bool = False  # the file opened and starts with the MCAP magic
    finalised: bool = False
    profile: str = ""
    library: str = ""
    message_count: int = 0
    chunk_count: int = 0
    compression: tuple[str, ...] = ()
    start_ns: int | None = None
    end_ns: int | None = None
    bytes_dropped: int = 0
    session: s.SessionInfo | None = None
    metadata: list[str] = field(default_factory=list)
    attachments: int = 0
    topics: list[TopicStats] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """No problem found (a file that was not finalised can be ok)."""
        return not self.problems

    @property
    def duration_ns(self) -> int | None:
        """Last minus first log time, None for a log without messages."""
        if self.start_ns is None or self.end_ns is None:
            return None
        return self.end_ns - self.start_ns

    def to_json(self) -> dict[str, Any]:
        """The fields documented in docs/log_format.md (``kflog info --json``)."""
        d = self.duration_ns
        return {
            "path": str(self.path), "ok": self.ok, "mcap": self.mcap,
            "finalised": self.finalised, "checked": self.checked, "size_bytes": self.size,
            "bytes_dropped": self.bytes_dropped, "profile": self.profile,
            "library": self.library, "message_count": self.message_count,
            "chunk_count": self.chunk_count, "compression": list(self.compression),
            "start_ns": self.start_ns, "end_ns": self.end_ns,
            "duration_s": None if d is None else d / 1e9,
            "session": None if self.session is None else self.session.model_dump(mode="json"),
            "metadata": list(self.metadata), "attachments": self.attachments,
            "topics": [t.to_json() for t in self.topics],
            "problems": [{"offset": p.offset, "message": p.reason} for p in self.problems],
        }


def _compression(name: str) -> str:
    return name or "none"


def inspect_log(path: str | Path, *, check: bool = True) -> LogInfo:
    """Inspect one MCAP file; see the module docstring for what is checked.

    Parameters
    ----------
    path : str or Path
        The log.
    check : bool
        Read and check every record (``kflog info``'s default); False reads only the
        summary, the message indexes and the metadata (``--fast``).

    Returns
    -------
    LogInfo
        Never raises for a bad file: an unreadable or corrupt one has ``problems``.
    """
    info = LogInfo(path=Path(path), checked=check)
    problems: list[_check.Problem] = []
    try:
        info.size = os.stat(info.path).st_size
        fh = open(info.path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        info.problems.append(Problem(None, f"cannot open: {exc.strerror or exc}"))
        return info
    with fh:
        if fh.read(len(MAGIC)) != MAGIC:
            info.problems.append(Problem(0, "not an MCAP file (bad magic)"))
            return info
        info.mcap = True
        _inspect(fh, info, check, problems)
    if check and not problems and any(t.kflog for t in info.topics):
        _check_messages(info.path, problems)
    info.problems += [Problem(o, r) for o, r in problems]
    return info


#: ``kflog info`` lists at most this many refused messages of a log, then counts the rest.
MAX_MESSAGE_PROBLEMS = 5


def _check_messages(path: Path, problems: list[_check.Problem]) -> None:
    """Decode and validate every kflog message, as ``LogReader`` does for ``learn`` and
    ``view``: a message that is no valid model (a value beyond the workspace bound, an
    unnormalisable quaternion, ...) is a problem at its block's offset."""
    import warnings

    from kflog.log.reader import LogReader, RecoveredLogWarning

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RecoveredLogWarning)
            reader = LogReader(path, verify_crcs=False)  # the walk checked every CRC
        n = 0
        for channel, msg, offset, _ in reader._iter_raw(None, ordered=False):
            if channel.id not in reader._decoders:
                continue  # foreign
            try:
                reader._decode(channel, msg, offset)
            except LogFormatError as exc:
                n += 1
                if n <= MAX_MESSAGE_PROBLEMS:
                    problems.append((exc.offset, exc.reason))
        if n > MAX_MESSAGE_PROBLEMS:
            problems.append((None, f"... and {n - MAX_MESSAGE_PROBLEMS} more message(s) "
                                   "refused"))
    except LogFormatError as exc:
        problems.append((exc.offset, exc.reason))


def _inspect(fh: BinaryIO, info: LogInfo, check: bool, problems: list[_check.Problem]) -> None:
    size = info.size or 0
    info.finalised = _check.has_footer(fh, size)
    summary = _check.read_summary(fh, size, problems) if info.finalised else None
    if summary is not None and summary.crc_stored and summary.crc_stored != summary.crc_computed:
        problems.append((summary.summary_start, "summary section CRC mismatch (stored "
                         f"{summary.crc_stored:#010x}, computed {summary.crc_computed:#010x}): "
                         "its statistics, indexes or channels are corrupt"))
    stats = None if summary is None else summary.statistics
    usable = stats is not None and (bool(summary.chunk_indexes) or stats.message_count == 0)
    if check or not usable:
        if summary is not None:
            limit = summary.summary_start
        else:
            limit = size - _FOOTER_TAIL if info.finalised else size
        data = _check.walk_data(fh, limit, finalised=info.finalised, verify=check,
                                session_topic=Topic.SESSION, problems=problems)
        info.bytes_dropped = 0 if info.finalised else size - data.valid_end
        if check:
            _check_indexes(data, problems)
            if summary is not None:
                _compare_summary(summary, data, problems)
        _fill_from_data(info, data)
        header, metadata = data.header, data.metadata
        session_message = data.session_message if check else None
        schemas, channels = data.schemas, data.channels
    else:
        _fill_from_summary(fh, info, summary, problems)
        header, metadata = _read_header(fh, problems), _read_metadata(fh, summary, problems)
        session_message = None
        schemas, channels = summary.schemas, summary.channels
    if header is not None:
        info.profile, info.library = header.profile, header.library
    info.metadata = [m.name for _, _, m in metadata]
    kflog_channels = _classify(info, schemas, channels)
    info.session = _session(metadata, session_message, schemas, channels, kflog_channels,
                            problems)


# -- filling in ------------------------------------------------------------------------
def _topic(channel: Channel, schemas: dict[int, Schema], per: _check.ChannelSeen | None,
           count: int | None = None) -> TopicStats:
    schema = schemas.get(channel.schema_id)
    version = channel.metadata.get(SCHEMA_VERSION_KEY)
    return TopicStats(
        channel_id=channel.id, topic=channel.topic,
        schema_name=schema.name if schema is not None else "",
        schema_version=int(version) if version and version.isdigit() else None,
        encoding=channel.message_encoding, kflog=False,
        count=(per.count if per else 0) if count is None else count,
        first_ns=per.first if per else None, last_ns=per.last if per else None,
        chunks=len(per.chunks) if per else 0,
        compression=tuple(sorted(_compression(c) for c in per.compression)) if per else (),
    )


def _fill_from_data(info: LogInfo, data: _check.DataSection) -> None:
    info.topics = [_topic(ch, data.schemas, data.per_channel.get(cid))
                   for cid, ch in sorted(data.channels.items())]
    info.message_count = data.message_count
    info.chunk_count = len(data.chunks)
    info.compression = tuple(sorted({_compression(c.compression) for c in data.chunks}))
    times = [t for c in data.per_channel.values() for t in (c.first, c.last) if t is not None]
    info.start_ns, info.end_ns = (min(times), max(times)) if times else (None, None)
    info.attachments = len(data.attachments)


def _fill_from_summary(fh: BinaryIO, info: LogInfo, summary: _check.Summary,
                       problems: list[_check.Problem]) -> None:
    """Topics from the statistics and the message indexes (no chunk is read)."""
    stats = summary.statistics
    per: dict[int, _check.ChannelSeen] = {}
    indexed = True
    for at, ci in summary.chunk_indexes:
        if not ci.message_index_offsets:
            indexed = False
            continue
        for rec in _message_indexes(fh, at, ci.message_index_offsets, ci.message_index_length,
                                    problems):
            acc = per.setdefault(rec.channel_id, _check.ChannelSeen())
            for t, _ in rec.records:
                acc.count += 1
                acc.first = t if acc.first is None else min(acc.first, t)
                acc.last = t if acc.last is None else max(acc.last, t)
            if rec.records:
                acc.chunks.add(ci.chunk_start_offset)
                acc.compression.add(ci.compression)
    counts = stats.channel_message_counts
    info.topics = [_topic(ch, summary.schemas, per.get(cid) if indexed else None,
                          counts.get(cid, 0))
                   for cid, ch in sorted(summary.channels.items())]
    if indexed:
        _compare_counts(stats, summary.statistics_offset, summary.channels, per,
                        "the message indexes list", problems)
    info.message_count = stats.message_count
    info.chunk_count = len(summary.chunk_indexes)
    info.compression = tuple(sorted({_compression(ci.compression)
                                     for _, ci in summary.chunk_indexes}))
    if stats.message_count:
        info.start_ns, info.end_ns = stats.message_start_time, stats.message_end_time
    info.attachments = len(summary.attachment_indexes)
    if stats.chunk_count != len(summary.chunk_indexes):
        problems.append((summary.statistics_offset, f"statistics: chunk_count is "
                         f"{stats.chunk_count}, the summary has {len(summary.chunk_indexes)} "
                         "chunk indexes"))


def _message_indexes(fh: BinaryIO, at: int, offsets: dict[int, int], length: int,
                     problems: list[_check.Problem]) -> list[MessageIndex]:
    start = min(offsets.values())
    fh.seek(start)
    data = fh.read(length)
    out, pos = [], 0
    try:
        while pos < len(data):
            opcode, n = _RECORD_HEAD.unpack_from(data, pos)
            end = pos + _RECORD_HEAD.size + n
            if opcode != Opcode.MESSAGE_INDEX or end > len(data):
                raise ValueError(f"no message index record at byte offset {start + pos}")
            out.append(_check.parse(MessageIndex, data[pos + _RECORD_HEAD.size : end]))
            pos = end
    except Exception as exc:
        problems.append((at, f"chunk index: unreadable message indexes at byte offset {start}: "
                             f"{type(exc).__name__}: {exc}"))
    return out


def _read_header(fh: BinaryIO, problems: list[_check.Problem]) -> Header | None:
    fh.seek(len(MAGIC))
    try:
        opcode, n = _RECORD_HEAD.unpack(fh.read(_RECORD_HEAD.size))
        if opcode != Opcode.HEADER:
            raise ValueError(f"opcode 0x{opcode:02x}")
        return _check.parse(Header, fh.read(n))
    except Exception as exc:
        problems.append((len(MAGIC), f"unreadable header record: {type(exc).__name__}: {exc}"))
        return None


def _read_metadata(fh: BinaryIO, summary: _check.Summary,
                   problems: list[_check.Problem]) -> list[tuple[int, int, Metadata]]:
    out = []
    for at, mi in summary.metadata_indexes:
        fh.seek(mi.offset)
        try:
            opcode, n = _RECORD_HEAD.unpack(fh.read(_RECORD_HEAD.size))
            if opcode != Opcode.METADATA:
                raise ValueError(f"opcode 0x{opcode:02x} where the index points")
            out.append((mi.offset, mi.length, _check.parse(Metadata, fh.read(n))))
        except Exception as exc:
            problems.append((at, f"metadata index {mi.name!r}: no readable metadata record at "
                                 f"byte offset {mi.offset}: {type(exc).__name__}: {exc}"))
    return out


def _classify(info: LogInfo, schemas: dict[int, Schema], channels: dict[int, Channel]
              ) -> set[int]:
    """Mark kflog's channels (the reader's rule); returns their ids."""
    ids, seen = set(), set()
    for t in info.topics:
        channel, schema = channels[t.channel_id], schemas.get(channels[t.channel_id].schema_id)
        usable = (
            schema is not None and schema.encoding == "protobuf"
            and channel.message_encoding == "protobuf" and schema.name in s.REGISTRY
            and t.schema_version is not None and t.topic not in seen
        )
        if usable:
            try:
                decoder_for(schema.name, schema.data)
            except ValueError:
                usable = False
        if usable:
            t.kflog = True
            seen.add(t.topic)
            ids.add(t.channel_id)
    return ids


# -- checks ------------------------------------------------------------------------------
def _name(channels: dict[int, Channel], cid: int) -> str:
    ch = channels.get(cid)
    return f"channel {cid}" + (f" ({ch.topic})" if ch is not None else "")


def _check_indexes(data: _check.DataSection, problems: list[_check.Problem]) -> None:
    """Each chunk's message index records against the messages it holds."""
    for c in data.chunks:
        if not c.readable or not c.index_entries:
            continue
        for cid in sorted(set(c.messages) | set(c.index_entries)):
            held, listed = sorted(c.messages.get(cid, [])), sorted(c.index_entries.get(cid, []))
            if held == listed:
                continue
            at = c.index_offsets.get(cid, c.offset)
            what = (f"lists {len(listed)} messages, the chunk holds {len(held)}"
                    if len(held) != len(listed) else "lists other log times or offsets than "
                    "the chunk's messages")
            problems.append((at, f"message index of {_name(data.channels, cid)} for the chunk "
                                 f"at byte offset {c.offset} {what}"))


def _compare_counts(stats: Any, at: int | None, channels: dict[int, Channel],
                    per: dict[int, _check.ChannelSeen], source: str,
                    problems: list[_check.Problem]) -> None:
    counts = stats.channel_message_counts
    for cid in sorted(set(counts) | {c for c, p in per.items() if p.count}):
        have = per[cid].count if cid in per else 0
        if counts.get(cid, 0) != have:
            problems.append((at, f"statistics: {_name(channels, cid)} has {counts.get(cid, 0)} "
                                 f"messages, {source} {have}"))
    total = sum(p.count for p in per.values())
    if stats.message_count != total:
        problems.append((at, f"statistics: message_count is {stats.message_count}, {source} "
                             f"{total}"))


def _compare_summary(summary: _check.Summary, data: _check.DataSection,
                     problems: list[_check.Problem]) -> None:
    """The summary section against what the data section's records hold."""
    for kind, table, found in (("schema", summary.schemas, data.schemas),
                               ("channel", summary.channels, data.channels)):
        for rid, rec in sorted(table.items()):
            if found.get(rid) != rec:
                what = "defined differently in" if rid in found else "missing from"
                problems.append((summary.summary_start, f"summary: {kind} id {rid} is {what} "
                                                        "the data section"))
    chunks = {c.offset: c for c in data.chunks}
    indexed = set()
    for at, ci in summary.chunk_indexes:
        c = chunks.get(ci.chunk_start_offset)
        indexed.add(ci.chunk_start_offset)
        if c is None:
            problems.append((at, f"chunk index points at byte offset {ci.chunk_start_offset}, "
                                 "where no chunk record starts"))
            continue
        index_length = c.index_end - (c.offset + c.length) if c.index_end else 0
        fields = [("chunk_length", ci.chunk_length, c.length),
                  ("message_start_time", ci.message_start_time, c.start),
                  ("message_end_time", ci.message_end_time, c.end),
                  ("compression", ci.compression, c.compression),
                  ("compressed_size", ci.compressed_size, c.compressed_size),
                  ("uncompressed_size", ci.uncompressed_size, c.uncompressed_size),
                  ("message_index_offsets", ci.message_index_offsets, c.index_offsets),
                  ("message_index_length", ci.message_index_length, index_length)]
        bad = [f"{n} {a!r} (chunk: {b!r})" for n, a, b in fields if a != b]
        if bad:
            problems.append((at, f"chunk index of the chunk at byte offset {c.offset} "
                                 f"disagrees with it: {', '.join(bad)}"))
    for c in data.chunks if summary.chunk_indexes else ():  # chunk indexes are optional
        if c.offset not in indexed:
            problems.append((c.offset, "chunk is not in the summary's chunk indexes"))
    meta = {o: (n, m.name) for o, n, m in data.metadata}
    for at, mi in summary.metadata_indexes:
        if meta.get(mi.offset) != (mi.length, mi.name):
            problems.append((at, f"metadata index {mi.name!r} points at byte offset "
                                 f"{mi.offset}, where no such metadata record is"))
    attachments = dict(data.attachments)
    for at, ai in summary.attachment_indexes:
        if attachments.get(ai.offset) != ai.length:
            problems.append((at, f"attachment index {ai.name!r} points at byte offset "
                                 f"{ai.offset}, where no such attachment record is"))
    stats, at = summary.statistics, summary.statistics_offset
    if stats is None:
        return
    if data.unreadable_chunks == 0:
        _compare_counts(stats, at, data.channels, data.per_channel, "the chunks hold",
                        problems)
        times = [t for p in data.per_channel.values() for t in (p.first, p.last)
                 if t is not None]
        if times and (stats.message_start_time, stats.message_end_time) != (min(times),
                                                                             max(times)):
            problems.append((at, f"statistics: message times {stats.message_start_time}.."
                                 f"{stats.message_end_time} ns, the messages span "
                                 f"{min(times)}..{max(times)} ns"))
    for name, value, have in (("chunk_count", stats.chunk_count, len(data.chunks)),
                              ("schema_count", stats.schema_count, len(data.schemas)),
                              ("channel_count", stats.channel_count, len(data.channels)),
                              ("metadata_count", stats.metadata_count, len(data.metadata)),
                              ("attachment_count", stats.attachment_count,
                               len(data.attachments))):
        if value != have:
            problems.append((at, f"statistics: {name} is {value}, the data section has {have}"))


def _session(
    metadata: list[tuple[int, int, Metadata]], message: tuple[int, int, bytes] | None,
    schemas: dict[int, Schema], channels: dict[int, Channel], kflog_ids: set[int],
    problems: list[_check.Problem],
) -> s.SessionInfo | None:
    """The session from the metadata (validated), checked against the session message."""
    meta, meta_at = None, None
    for at, _, m in metadata:
        if m.name != SESSION_METADATA:
            continue
        meta_at, source = at, f"metadata {SESSION_METADATA!r}"
        if "json" not in m.metadata:
            problems.append((at, f"{source} has no 'json' entry"))
            break
        try:
            meta = s.SessionInfo.model_validate(json.loads(m.metadata["json"]))
        except ValidationError as err:
            problems += [(at, line) for line in describe_validation_error(err, source)
                         .splitlines()]
        except ValueError as exc:  # JSONDecodeError
            problems.append((at, f"{source}: field json: not JSON: {exc}"))
        break
    msg = None
    if message is not None and message[1] in kflog_ids:
        block, cid = message[0], message[1]
        schema = schemas[channels[cid].schema_id]
        source = f"message on '{Topic.SESSION.value}' (in the block at byte offset {block})"
        try:
            value = decoder_for(schema.name, schema.data)(message[2])
            msg = value if isinstance(value, s.SessionInfo) else None
        except ValidationError as err:
            problems += [(block, line) for line in describe_validation_error(err, source)
                         .splitlines()]
        except Exception as exc:  # protobuf DecodeError, ...
            problems.append((block, f"{source} does not decode as {schema.name}: "
                                    f"{type(exc).__name__}: {exc}"))
    if meta is not None and msg is not None and meta != msg:
        a, b = meta.model_dump(mode="json"), msg.model_dump(mode="json")
        diff = "; ".join(f"field {k}: {a[k]!r} in the metadata, {b[k]!r} in the message"
                         for k in a if a[k] != b.get(k))
        problems.append((meta_at, f"metadata {SESSION_METADATA!r} disagrees with the "
                                  f"{Topic.SESSION} message (block at byte offset "
                                  f"{message[0]}): {diff}"))
    return meta if meta is not None else msg
