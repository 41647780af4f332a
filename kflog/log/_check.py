"""Record-level reading of an MCAP file for ``kflog info``: every record, checked.

``read_summary`` parses the footer and the summary section, keeping each record's
offset. ``walk_data`` reads the data section record by record, decompresses every
chunk (checking its CRC when asked) and collects what the records really hold; the
caller compares that with the summary. Nothing here raises on bad content: each
problem is a ``(byte offset, reason)`` pair.

Records are parsed with ``mcap.records``; the walk is kflog's because ``mcap``'s
readers stop at the first error, keep no offsets, skip the summary CRC and (the seeking
reader) the data-section CRC, where ``kflog info`` must report every problem with its
offset and go on.
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field
from typing import BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from kflog.log._index import _CHUNK_HEAD, _FOOTER_TAIL, _MESSAGE_HEAD, _RECORD_HEAD, MAGIC
from kflog.log._index import _decompress as decompress

Problem = tuple[int | None, str]


class _Strict(ReadDataStream):
    """A ``ReadDataStream`` that raises on a short read (the library pads silently)."""

    def read(self, length: int) -> bytes:
        data = super().read(length)
        if len(data) != length:
            raise ValueError(f"record needs {length} more bytes, has {len(data)}")
        return data


def parse(cls: type, body: bytes | memoryview) -> object:
    """One record of type ``cls`` from its body (without opcode and length)."""
    stream = _Strict(io.BytesIO(bytes(body)))
    return cls.read(stream, len(body)) if cls.__name__ == "Message" else cls.read(stream)


def _why(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


@dataclass
class Summary:
    """The summary section with the byte offset of every record (``None``: no summary)."""

    footer_offset: int
    summary_start: int
    crc_stored: int
    crc_computed: int
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    statistics: Statistics | None = None
    statistics_offset: int | None = None
    chunk_indexes: list[tuple[int, ChunkIndex]] = field(default_factory=list)
    metadata_indexes: list[tuple[int, MetadataIndex]] = field(default_factory=list)
    attachment_indexes: list[tuple[int, AttachmentIndex]] = field(default_factory=list)
    offsets: list[tuple[int, SummaryOffset]] = field(default_factory=list)


def has_footer(fh: BinaryIO, size: int) -> bool:
    """True if the file ends with a footer record and the magic."""
    if size < 2 * len(MAGIC) + _FOOTER_TAIL - len(MAGIC):
        return False
    fh.seek(size - _FOOTER_TAIL)
    tail = fh.read(_FOOTER_TAIL)
    return tail[0] == Opcode.FOOTER and tail[-len(MAGIC):] == MAGIC


_SUMMARY_TYPES: dict[int, type] = {
    Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.STATISTICS: Statistics,
    Opcode.CHUNK_INDEX: ChunkIndex, Opcode.METADATA_INDEX: MetadataIndex,
    Opcode.ATTACHMENT_INDEX: AttachmentIndex, Opcode.SUMMARY_OFFSET: SummaryOffset,
}


def read_summary(fh: BinaryIO, size: int, problems: list[Problem]) -> Summary | None:
    """Footer and summary of a file that has a footer; None when it has no summary.

    Problems (a bad footer, an unreadable summary record) are appended to ``problems``;
    the records read before an unreadable one are kept.
    """
    footer_at = size - _FOOTER_TAIL
    fh.seek(footer_at)
    tail = fh.read(_FOOTER_TAIL - len(MAGIC))
    _, length = _RECORD_HEAD.unpack_from(tail, 0)
    summary_start, offset_start, crc = struct.unpack_from("<QQI", tail, _RECORD_HEAD.size)
    if length != 20:
        problems.append((footer_at, f"footer record has length {length}, expected 20"))
    if summary_start == 0:
        return None
    if not len(MAGIC) < summary_start <= footer_at or not (
        offset_start == 0 or summary_start <= offset_start <= footer_at
    ):
        problems.append((footer_at, f"footer points outside the file: summary_start "
                                    f"{summary_start}, summary_offset_start {offset_start}"))
        return None
    fh.seek(summary_start)
    data = fh.read(footer_at - summary_start)
    computed = zlib.crc32(tail[: _RECORD_HEAD.size + 16], zlib.crc32(data))
    out = Summary(footer_at, summary_start, crc, computed)
    pos = 0
    while pos < len(data):
        at = summary_start + pos
        try:
            opcode, length = _RECORD_HEAD.unpack_from(data, pos)
            end = pos + _RECORD_HEAD.size + length
            if end > len(data):
                raise ValueError(f"record of {length} bytes runs past the footer")
            cls = _SUMMARY_TYPES.get(opcode)
            rec = None if cls is None else parse(cls, data[pos + _RECORD_HEAD.size : end])
        except Exception as exc:  # struct.error, ValueError, UnicodeDecodeError, ...
            problems.append((at, f"unreadable summary record: {_why(exc)}"))
            break
        if isinstance(rec, Schema):
            out.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            out.channels[rec.id] = rec
        elif isinstance(rec, Statistics):
            out.statistics, out.statistics_offset = rec, at
        elif isinstance(rec, ChunkIndex):
            out.chunk_indexes.append((at, rec))
        elif isinstance(rec, MetadataIndex):
            out.metadata_indexes.append((at, rec))
        elif isinstance(rec, AttachmentIndex):
            out.attachment_indexes.append((at, rec))
        elif isinstance(rec, SummaryOffset):
            out.offsets.append((at, rec))
        pos = end
    return out


@dataclass
class ChunkSeen:
    """A chunk record as found in the data section, and its message index records."""

    offset: int
    length: int  # of the whole record (opcode and length prefix included)
    start: int
    end: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    readable: bool = True
    messages: dict[int, list[tuple[int, int]]] = field(default_factory=dict)  # cid: (t, off)
    index_offsets: dict[int, int] = field(default_factory=dict)
    index_entries: dict[int, list[tuple[int, int]]] = field(default_factory=dict)
    index_end: int = 0


@dataclass
class ChannelSeen:
    """What the records of one channel hold."""

    count: int = 0
    first: int | None = None
    last: int | None = None
    chunks: set[int] = field(default_factory=set)  # chunk offsets
    compression: set[str] = field(default_factory=set)

    def add(self, t: int, chunk: ChunkSeen | None) -> None:
        """Count one message at log time ``t`` (in ``chunk``, or outside any)."""
        self.count += 1
        self.first = t if self.first is None else min(self.first, t)
        self.last = t if self.last is None else max(self.last, t)
        if chunk is not None:
            self.chunks.add(chunk.offset)
            self.compression.add(chunk.compression)


@dataclass
class DataSection:
    """Everything the data section's records hold (``walk_data``'s result)."""

    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    per_channel: dict[int, ChannelSeen] = field(default_factory=dict)
    chunks: list[ChunkSeen] = field(default_factory=list)
    metadata: list[tuple[int, int, Metadata]] = field(default_factory=list)  # offset, length
    attachments: list[tuple[int, int]] = field(default_factory=list)  # offset, length
    unreadable_chunks: int = 0
    session_message: tuple[int, int, bytes] | None = None  # block offset, channel id, data
    data_end: int | None = None  # offset of the DataEnd record
    valid_end: int = len(MAGIC)  # end of the last complete record read

    @property
    def message_count(self) -> int:
        """Messages found in readable records."""
        return sum(c.count for c in self.per_channel.values())


class _Walker:
    """One pass over the data section; see ``walk_data``."""

    def __init__(self, verify: bool, session_topic: str, problems: list[Problem]) -> None:
        self.verify = verify
        self.session_topic = session_topic
        self.problems = problems
        self.out = DataSection()

    def record(self, pos: int, opcode: int, body: bytes) -> None:
        """Handle one complete record; raises when its structure is unreadable."""
        out = self.out
        if opcode == Opcode.CHUNK:
            self.chunk(pos, body)
        elif opcode == Opcode.MESSAGE_INDEX:
            self.message_index(pos, body)
        elif opcode == Opcode.MESSAGE:
            if len(body) < _MESSAGE_HEAD.size:
                raise ValueError(f"message record of {len(body)} bytes")
            cid, _, t, _ = _MESSAGE_HEAD.unpack_from(body, 0)
            self.message(pos, cid, t, None, body[_MESSAGE_HEAD.size :], pos)
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            self.definition(pos, parse(Schema if opcode == Opcode.SCHEMA else Channel, body))
        elif opcode == Opcode.METADATA:
            out.metadata.append((pos, _RECORD_HEAD.size + len(body), parse(Metadata, body)))
        elif opcode == Opcode.ATTACHMENT:
            self.attachment(pos, body)
        elif opcode == Opcode.HEADER:
            raise ValueError("a second header record")
        elif opcode in _SUMMARY_TYPES and opcode not in (Opcode.SCHEMA, Opcode.CHANNEL):
            raise ValueError(f"summary record (opcode 0x{opcode:02x}) in the data section")
        # other opcodes: records of a later MCAP version, skipped as the spec asks

    def definition(self, pos: int, rec: Schema | Channel) -> None:
        table = self.out.schemas if isinstance(rec, Schema) else self.out.channels
        kind = type(rec).__name__.lower()
        old = table.get(rec.id)
        if old is not None and old != rec:
            self.problems.append((pos, f"{kind} id {rec.id} redefined with other content"))
        table.setdefault(rec.id, rec)

    def message(
        self, pos: int, cid: int, t: int, chunk: ChunkSeen | None, data: bytes, block: int
    ) -> None:
        out = self.out
        channel = out.channels.get(cid)
        if channel is None:
            self.problems.append((pos, f"message on channel id {cid}, which no channel record "
                                       "defines before it"))
            return
        out.per_channel.setdefault(cid, ChannelSeen()).add(t, chunk)
        if out.session_message is None and channel.topic == self.session_topic:
            out.session_message = (block, cid, bytes(data))

    def chunk(self, pos: int, body: bytes) -> None:
        start, end, size, crc, clen = _CHUNK_HEAD.unpack_from(body, 0)
        compression = str(body[32 : 32 + clen], "utf-8")
        (rlen,) = struct.unpack_from("<Q", body, 32 + clen)
        data_start = 40 + clen
        if data_start + rlen > len(body):
            raise ValueError(f"chunk records ({rlen} bytes) overrun the chunk record")
        c = ChunkSeen(pos, _RECORD_HEAD.size + len(body), start, end, compression, rlen, size)
        self.out.chunks.append(c)
        try:
            packed = memoryview(body)[data_start : data_start + rlen]
            records = decompress(compression, packed, size)
            if len(records) != size:
                raise ValueError(f"decompresses to {len(records)} bytes, header says {size}")
        except Exception as exc:  # zstd / lz4 errors, unknown compression
            c.readable = False
            self.out.unreadable_chunks += 1
            self.problems.append((pos, f"corrupt chunk: does not decompress: {_why(exc)}"))
            return
        if self.verify and crc:
            got = zlib.crc32(records)
            if got != crc:  # its records cannot be trusted: skipped, as the reader does
                c.readable = False
                self.out.unreadable_chunks += 1
                self.problems.append((pos, f"corrupt chunk: CRC mismatch (stored {crc:#010x}, "
                                           f"computed {got:#010x}); its messages were skipped"))
                return
        try:
            found = self._chunk_records(pos, c, memoryview(records))
        except Exception as exc:
            c.readable = False
            self.out.unreadable_chunks += 1
            self.problems.append((pos, f"corrupt chunk: unreadable records: {_why(exc)}"))
            return
        outside = [t for _, t, _, _ in found if not start <= t <= end]
        if outside:
            self.problems.append((pos, f"chunk: {len(outside)} of its {len(found)} messages "
                                       f"lie outside its time range {start}..{end} ns (first at "
                                       f"{outside[0]} ns)"))
        for cid, t, off, data in found:
            c.messages.setdefault(cid, []).append((t, off))
            self.message(pos, cid, t, c, data, pos)

    def _chunk_records(self, pos: int, c: ChunkSeen, view: memoryview) -> list:
        """(channel id, log time, chunk offset, data) of the chunk's messages.

        Its schema and channel records are defined on the way.
        """
        found = []
        at, n = 0, len(view)
        while at < n:
            opcode, length = _RECORD_HEAD.unpack_from(view, at)
            end = at + _RECORD_HEAD.size + length
            if end > n:
                raise ValueError(f"record at chunk offset {at} overruns the chunk")
            body = view[at + _RECORD_HEAD.size : end]
            if opcode == Opcode.MESSAGE:
                if length < _MESSAGE_HEAD.size:
                    raise ValueError(f"message record of {length} bytes at chunk offset {at}")
                cid, _, t, _ = _MESSAGE_HEAD.unpack_from(body, 0)
                found.append((cid, t, at, body[_MESSAGE_HEAD.size :]))
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                self.definition(pos, parse(Schema if opcode == Opcode.SCHEMA else Channel, body))
            else:
                raise ValueError(f"record with opcode 0x{opcode:02x} at chunk offset {at}")
            at = end
        return found

    def message_index(self, pos: int, body: bytes) -> None:
        rec = parse(MessageIndex, body)
        chunks = self.out.chunks
        if not chunks or (chunks[-1].index_end or chunks[-1].offset + chunks[-1].length) != pos:
            self.problems.append((pos, f"message index of channel {rec.channel_id} does not "
                                       "follow a chunk"))
            return
        c = chunks[-1]
        c.index_offsets[rec.channel_id] = pos
        c.index_entries[rec.channel_id] = list(rec.records)
        c.index_end = pos + _RECORD_HEAD.size + len(body)

    def attachment(self, pos: int, body: bytes) -> None:
        self.out.attachments.append((pos, _RECORD_HEAD.size + len(body)))
        if self.verify and len(body) >= 4:
            (crc,) = struct.unpack_from("<I", body, len(body) - 4)
            got = zlib.crc32(body[:-4])
            if crc and got != crc:
                self.problems.append((pos, f"corrupt attachment: CRC mismatch (stored "
                                           f"{crc:#010x}, computed {got:#010x})"))


def walk_data(
    fh: BinaryIO, limit: int, *, finalised: bool, verify: bool, session_topic: str,
    problems: list[Problem],
) -> DataSection:
    """Read the records of the data section, from the header up to ``limit``.

    Parameters
    ----------
    fh : binary file
        The MCAP file (its magic already checked).
    limit : int
        End of the data section (the summary's start or the footer's offset when the file
        is finalised, else the file size).
    finalised : bool
        The file has a footer: a record cut short or a missing DataEnd is a problem (in a
        file without one it is the tail a crash left, and reading stops there).
    verify : bool
        Check chunk, attachment and data-section CRCs.
    session_topic : str
        The first message on this topic is kept (``DataSection.session_message``).
    problems : list
        ``(offset, reason)`` pairs are appended to it.
    """
    w = _Walker(verify, session_topic, problems)
    out = w.out
    fh.seek(0)
    magic = fh.read(len(MAGIC))
    crc = zlib.crc32(magic) if verify else 0
    pos = len(MAGIC)
    while True:
        if pos + _RECORD_HEAD.size > limit:
            if finalised:
                problems.append((pos, "the data section ends without a DataEnd record"))
            break
        head = fh.read(_RECORD_HEAD.size)
        opcode, length = _RECORD_HEAD.unpack(head)
        end = pos + _RECORD_HEAD.size + length
        if end > limit or opcode == 0:
            if finalised:
                what = "opcode 0" if opcode == 0 else f"length {length} runs past byte {limit}"
                problems.append((pos, f"corrupt record: {what}"))
            break
        body = fh.read(length)
        if verify and opcode != Opcode.DATA_END:
            crc = zlib.crc32(body, zlib.crc32(head, crc))
        if opcode == Opcode.HEADER and pos == len(MAGIC):
            try:
                out.header = parse(Header, body)
            except Exception as exc:
                problems.append((pos, f"unreadable header record: {_why(exc)}"))
        elif opcode == Opcode.DATA_END:
            out.data_end = out.valid_end = pos
            stored = parse(DataEnd, body).data_section_crc if length >= 4 else 0
            if verify and stored and stored != crc:
                problems.append((pos, f"data section CRC mismatch (stored {stored:#010x}, "
                                      f"computed {crc:#010x})"))
            out.valid_end = end
            break
        elif opcode == Opcode.FOOTER:
            break
        else:
            if pos == len(MAGIC):
                problems.append((pos, f"the first record is opcode 0x{opcode:02x}, not a header"))
            try:
                w.record(pos, opcode, body)
            except Exception as exc:
                problems.append((pos, f"corrupt record (opcode 0x{opcode:02x}): {_why(exc)}; "
                                      "the records after it were not read"))
                break
        out.valid_end = pos = end
    return out
