"""Where things are in an MCAP file: from its summary, or by scanning a truncated one.

A finalised file is indexed from its summary section (chunk indexes, statistics).
A file without a usable footer (a crashed recording) is scanned record by record
from the start; scanning stops at the first incomplete record (the truncated tail)
and everything before it is kept. Every failure becomes a ``LogFormatError`` that
names the path and the byte offset.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, NamedTuple

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from kflog.errors import LogFormatError

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_TAIL = 1 + 8 + 20 + len(MAGIC)  # opcode, length, footer body, magic
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression len


@dataclass
class Block:
    """A chunk record (or one message outside any chunk) and what it holds."""

    offset: int  # of the record's opcode byte
    start_time: int
    end_time: int
    channel_ids: frozenset[int] | None  # None: unknown, may hold any channel
    is_chunk: bool = True


@dataclass
class FileIndex:
    """Everything the reader needs to know before reading messages."""

    path: Path
    size: int
    finalised: bool
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    blocks: list[Block] = field(default_factory=list)
    counts: dict[int, int] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[int] = field(default_factory=list)  # record offsets
    start_time: int | None = None
    end_time: int | None = None
    valid_end: int = 0  # end of the last complete record kept
    scanned_messages: int = 0  # messages found by scanning (0 when finalised)
    verify_crcs: bool = True  # check each chunk's CRC32 when reading messages

    @property
    def bytes_dropped(self) -> int:
        """Bytes after the last complete record (0 for a finalised file)."""
        return 0 if self.finalised else self.size - self.valid_end


def _fail(path: Path, offset: int | None, what: str, exc: BaseException | None = None) -> None:
    reason = what if exc is None else f"{what}: {type(exc).__name__}: {exc}"
    raise LogFormatError(path, offset, reason) from exc


def build_index(path: Path) -> FileIndex:
    """Index ``path`` from its summary when finalised, else by scanning it."""
    try:
        size = path.stat().st_size
        fh = open(path, "rb")  # noqa: SIM115
    except OSError as exc:
        partial = path.with_name(path.name + ".partial")
        hint = (f"; {partial} is the log of an interrupted run (read it, or `kflog recover "
                f"{partial}`)" if not path.exists() and partial.exists() else "")
        raise LogFormatError(path, None, f"cannot open: {exc}{hint}") from exc
    with fh:
        if fh.read(len(MAGIC)) != MAGIC:
            _fail(path, 0, "not an MCAP file (bad magic)")
        index = _from_summary(path, fh, size)
        if index is None:
            index = _scan(path, fh, size)
    return index


def _has_footer(fh: BinaryIO, size: int) -> bool:
    if size < len(MAGIC) + _FOOTER_TAIL:
        return False
    fh.seek(size - _FOOTER_TAIL)
    tail = fh.read(_FOOTER_TAIL)
    return tail[0] == Opcode.FOOTER and tail[-len(MAGIC) :] == MAGIC


def _from_summary(path: Path, fh: BinaryIO, size: int) -> FileIndex | None:
    """Index from the summary; None when there is no footer (scan instead)."""
    if not _has_footer(fh, size):
        return None
    fh.seek(0)
    reader = SeekingReader(fh)
    try:
        summary = reader.get_summary()
    except Exception as exc:  # mcap raises struct.error, McapError, ValueError, ...
        _fail(path, fh.tell(), "unreadable summary section", exc)
    if summary is None or summary.statistics is None or not summary.chunk_indexes:
        return _scan(path, fh, size, finalised=True)
    index = FileIndex(path=path, size=size, finalised=True, valid_end=size)
    index.schemas = dict(summary.schemas)
    index.channels = dict(summary.channels)
    stats = summary.statistics
    index.counts = dict(stats.channel_message_counts)
    if stats.message_count:
        index.start_time, index.end_time = stats.message_start_time, stats.message_end_time
    for ci in summary.chunk_indexes:
        ids = frozenset(ci.message_index_offsets) if ci.message_index_offsets else None
        index.blocks.append(
            Block(ci.chunk_start_offset, ci.message_start_time, ci.message_end_time, ids)
        )
    index.attachments = [a.offset for a in summary.attachment_indexes]
    try:
        index.metadata = list(reader.iter_metadata())
    except Exception as exc:
        _fail(path, fh.tell(), "unreadable metadata record", exc)
    return index


def _scan(path: Path, fh: BinaryIO, size: int, finalised: bool = False) -> FileIndex:
    """Walk the records from the start; stop at the first incomplete one."""
    index = FileIndex(path=path, size=size, finalised=finalised, valid_end=len(MAGIC))
    pos = len(MAGIC)
    fh.seek(pos)
    while pos + _RECORD_HEAD.size <= size:
        opcode, length = _RECORD_HEAD.unpack(fh.read(_RECORD_HEAD.size))
        end = pos + _RECORD_HEAD.size + length
        if opcode == 0 or end > size:
            break  # truncated (or zero-filled) tail
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            index.valid_end = end
            break
        body = fh.read(length) if opcode != Opcode.ATTACHMENT else b""
        try:
            _scan_record(index, pos, opcode, body)
        except Exception as exc:
            if finalised:
                _fail(path, pos, f"unreadable record (opcode 0x{opcode:02x})", exc)
            break  # a record cut short by the crash; keep what came before
        if opcode == Opcode.ATTACHMENT:
            fh.seek(end)
        index.valid_end = pos = end
    return index


def _scan_record(index: FileIndex, pos: int, opcode: int, body: bytes) -> None:
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.SCHEMA:
        schema = Schema.read(stream)
        index.schemas[schema.id] = schema
    elif opcode == Opcode.CHANNEL:
        channel = Channel.read(stream)
        index.channels[channel.id] = channel
    elif opcode == Opcode.METADATA:
        index.metadata.append(Metadata.read(stream))
    elif opcode == Opcode.ATTACHMENT:
        index.attachments.append(pos)
    elif opcode == Opcode.MESSAGE:
        msg = Message.read(stream, len(body))
        _count(index, msg.channel_id, msg.log_time)
        index.blocks.append(Block(pos, msg.log_time, msg.log_time, None, is_chunk=False))
    elif opcode == Opcode.CHUNK:
        ids: set[int] = set()
        for rec in chunk_records(Chunk.read(stream)):
            if isinstance(rec, Schema):
                index.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                index.channels[rec.id] = rec
            elif isinstance(rec, Message):
                ids.add(rec.channel_id)
                _count(index, rec.channel_id, rec.log_time)
        if ids:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
            index.blocks.append(
                Block(pos, chunk.message_start_time, chunk.message_end_time, frozenset(ids))
            )


def _count(index: FileIndex, channel_id: int, t: int) -> None:
    index.counts[channel_id] = index.counts.get(channel_id, 0) + 1
    index.scanned_messages += 1
    index.start_time = t if index.start_time is None else min(index.start_time, t)
    index.end_time = t if index.end_time is None else max(index.end_time, t)


def chunk_records(chunk: Chunk) -> list:
    """Schema, Channel and Message records of a chunk, checking its CRC."""
    if chunk.compression not in ("", "zstd", "lz4"):
        raise ValueError(f"unsupported chunk compression {chunk.compression!r}")
    return breakup_chunk(chunk, validate_crc=True)


class RawMessage(NamedTuple):
    """A message record; ``data`` is a view into its chunk's decompressed bytes."""

    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: memoryview


def _decompress(compression: str, data: memoryview, size: int) -> bytes | bytearray | memoryview:
    if compression == "zstd":
        return _unzstd(data, size)
    if compression == "":
        return data
    if compression == "lz4":
        import lz4.frame  # optional, as in mcap

        return lz4.frame.decompress(bytes(data))
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _unzstd(data: memoryview, size: int) -> bytes | bytearray:
    """zstd-decompress a chunk into a writable buffer, so arrays may be views of it.

    A frame that declares a different content size than the chunk header is left to
    the size check of the caller (decompressed with ``max_output_size``).
    """
    if zstandard.frame_content_size(data) != size:
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    out = bytearray(size)
    view, pos = memoryview(out), 0
    # One input read for the whole frame: fewer GIL round trips than the default.
    with zstandard.ZstdDecompressor().stream_reader(data, read_size=max(1, len(data))) as r:
        while pos < size:
            got = r.readinto(view[pos:])
            if not got:
                raise ValueError(f"chunk decompresses to {pos} bytes, header says {size}")
            pos += got
        if r.read(1):
            raise ValueError(f"chunk decompresses to more than the {size} bytes its header says")
    return out


def _messages_in(records: bytes | memoryview) -> list[RawMessage]:
    """Message records of a chunk's uncompressed records, without copying their data."""
    view = memoryview(records)
    out, pos, n = [], 0, len(view)
    while pos < n:
        opcode, length = _RECORD_HEAD.unpack_from(view, pos)
        end = pos + _RECORD_HEAD.size + length
        if end > n:
            raise ValueError(f"record at chunk offset {pos} overruns the chunk")
        if opcode == Opcode.MESSAGE:
            cid, seq, t, pub = _MESSAGE_HEAD.unpack_from(view, pos + _RECORD_HEAD.size)
            out.append(RawMessage(cid, seq, t, pub, view[pos + 31 : end]))
        pos = end
    return out


def _chunk_messages(body: bytes, verify_crc: bool) -> list[RawMessage]:
    start, end, size, crc, clen = _CHUNK_HEAD.unpack_from(body, 0)
    compression = str(body[32 : 32 + clen], "utf-8")
    (rlen,) = struct.unpack_from("<Q", body, 32 + clen)
    data_start = 40 + clen
    if data_start + rlen > len(body):
        raise ValueError("chunk records overrun the chunk record")
    records = _decompress(compression, memoryview(body)[data_start : data_start + rlen], size)
    if len(records) != size:
        raise ValueError(f"chunk decompresses to {len(records)} bytes, header says {size}")
    if verify_crc and crc and zlib.crc32(records) != crc:
        raise ValueError(f"chunk CRC mismatch (stored {crc:#010x})")
    return _messages_in(records)


def read_block(index: FileIndex, fd: int, block: Block) -> list[RawMessage]:
    """The messages of one block (a chunk, or the one message outside any chunk).

    ``fd`` is read with ``os.pread``, so several threads may share it.
    """
    try:
        head = os.pread(fd, _RECORD_HEAD.size, block.offset)
        opcode, length = _RECORD_HEAD.unpack(head)
        body = os.pread(fd, length, block.offset + _RECORD_HEAD.size)
        if len(body) != length:
            raise EOFError(f"record needs {length} bytes, file has {len(body)}")
        if not block.is_chunk:
            return _messages_in(fh_record(opcode, body))
        if opcode != Opcode.CHUNK:
            raise ValueError(f"expected a chunk record, found opcode 0x{opcode:02x}")
        return _chunk_messages(body, index.verify_crcs)
    except Exception as exc:
        _fail(index.path, block.offset, "unreadable chunk", exc)
        raise  # unreachable


class Prefetcher:
    """Read, decompress and ``work`` on blocks ``i+1 .. i+depth`` while block ``i`` is used.

    ``work(i, messages)`` runs on ``workers`` threads (zstd, crc32, numpy copies and
    file reads release the GIL); ``get(i)`` returns its result for block ``i``.
    """

    def __init__(
        self,
        index: FileIndex,
        blocks: list[Block],
        work: Callable[[int, list[RawMessage]], list],
        depth: int = 2,
        workers: int = 2,
    ) -> None:
        self._index = index
        self._blocks = blocks
        self._work = work
        self._depth = depth
        self._futures: dict[int, Future] = {}
        self._pool = ThreadPoolExecutor(workers, thread_name_prefix="kflog-read")
        self._fh = open(index.path, "rb")  # noqa: SIM115 - closed in __exit__
        self._next = 0

    def _read(self, i: int) -> list:
        return self._work(i, read_block(self._index, self._fh.fileno(), self._blocks[i]))

    def get(self, i: int) -> list:
        """The result for block ``i`` (raises LogFormatError like ``read_block``)."""
        while self._next < min(len(self._blocks), i + 1 + self._depth):
            self._futures[self._next] = self._pool.submit(self._read, self._next)
            self._next += 1
        future = self._futures.pop(i)
        if future.cancel():
            # No worker has started it (on a busy machine they may not get a core):
            # doing it here beats waiting for one to be scheduled.
            return self._read(i)
        return future.result()

    def __enter__(self) -> Prefetcher:
        return self

    def __exit__(self, *exc: object) -> None:
        for f in self._futures.values():
            f.cancel()
        self._pool.shutdown(wait=True)
        self._fh.close()


def fh_record(opcode: int, body: bytes) -> bytes:
    """Re-frame a record body (opcode and length prefix)."""
    return _RECORD_HEAD.pack(opcode, len(body)) + body


def iter_attachments(index: FileIndex, fh: BinaryIO) -> Iterator[bytes]:
    """Raw bodies of the attachment records (for copying them on recovery)."""
    for offset in index.attachments:
        fh.seek(offset)
        _, length = _RECORD_HEAD.unpack(fh.read(_RECORD_HEAD.size))
        yield fh.read(length)
