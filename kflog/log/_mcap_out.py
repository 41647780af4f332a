"""A chunked MCAP writer whose chunks are compressed on worker threads, in order.

Why not ``mcap.writer.Writer``: it compresses on the calling thread and copies each
message four times. Here a chunk is a list of byte pieces joined once; zstd (which
releases the GIL) runs on up to ``compress_threads`` workers while the next chunk
fills; finished chunks are written in file order. Records outside chunks and the
summary use ``mcap.records`` so the layout is exactly the library's.
"""

from __future__ import annotations

import struct
import zlib
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import BinaryIO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start, end, size, crc


@dataclass
class _Chunk:
    pieces: list[bytes | bytearray | memoryview] = field(default_factory=list)
    size: int = 0
    start: int = 0
    end: int = 0
    n_messages: int = 0
    index: dict[int, list[tuple[int, int]]] = field(default_factory=dict)


def _compress(pieces: list, level: int) -> tuple[bytes, int, int]:
    data = b"".join(pieces)
    return zstandard.ZstdCompressor(level=level).compress(data), len(data), zlib.crc32(data)


class ChunkedMcapWriter:
    """Write an MCAP file with zstd chunks, message indexes and a full summary.

    Parameters
    ----------
    fh : binary file
        Open for writing, positioned at 0.
    chunk_bytes : int
        A chunk is sealed (queued for compression) once it holds this many bytes.
    compress_threads : int
        Worker threads for compression; 0 compresses on the calling thread.
    level : int
        zstd level (kflog's default 1; 3 is zstd's and ``mcap``'s default).
    """

    def __init__(
        self, fh: BinaryIO, *, chunk_bytes: int, compress_threads: int = 2, level: int = 1
    ) -> None:
        self._fh = fh
        self._pos = 0
        self._chunk_bytes = chunk_bytes
        self._level = level
        self._pool = ThreadPoolExecutor(compress_threads) if compress_threads > 0 else None
        self._max_in_flight = max(1, compress_threads) + 1
        self._in_flight: deque[tuple[_Chunk, Future]] = deque()
        self._chunk = _Chunk()
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._meta_indexes: list[MetadataIndex] = []
        self._attach_indexes: list[AttachmentIndex] = []
        self._counts: dict[int, int] = {}
        self._n_messages = 0
        self._t_min: int | None = None
        self._t_max = 0

    # -- records ------------------------------------------------------------------------
    def start(self, profile: str, library: str) -> None:
        """Write the magic and the header."""
        b = RecordBuilder()
        Header(profile=profile, library=library).write(b)
        self._write(MAGIC + b.end())

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record (outside chunks) and index it."""
        b = RecordBuilder()
        Metadata(name=name, metadata=data).write(b)
        rec = b.end()
        self._meta_indexes.append(MetadataIndex(offset=self._pos, length=len(rec), name=name))
        self._write_out_of_chunk(rec)

    def register_schema(self, schema: Schema) -> None:
        """Add a schema record to the current chunk (and to the summary)."""
        self._schemas[schema.id] = schema
        self._add_record(schema)

    def register_channel(self, channel: Channel) -> None:
        """Add a channel record to the current chunk (and to the summary)."""
        self._channels[channel.id] = channel
        self._add_record(channel)

    def add_message(self, channel_id: int, log_time: int, data: bytes | bytearray) -> None:
        """Append a message to the current chunk; seal the chunk when it is full."""
        c = self._chunk
        if c.n_messages == 0:
            c.start = c.end = log_time
        elif log_time < c.start:
            c.start = log_time
        elif log_time > c.end:
            c.end = log_time
        c.index.setdefault(channel_id, []).append((log_time, c.size))
        head = _MSG_HEAD.pack(Opcode.MESSAGE, 22 + len(data), channel_id, 0, log_time, log_time)
        c.pieces += (head, data)
        c.size += len(head) + len(data)
        c.n_messages += 1
        self._counts[channel_id] = self._counts.get(channel_id, 0) + 1
        self._n_messages += 1
        if self._t_min is None or log_time < self._t_min:
            self._t_min = log_time
        if log_time > self._t_max:
            self._t_max = log_time
        if c.size >= self._chunk_bytes:
            self.seal()

    @property
    def pending_messages(self) -> int:
        """Messages not yet handed to the OS (current chunk and chunks in flight)."""
        return self._chunk.n_messages + sum(c.n_messages for c, _ in self._in_flight)

    # -- chunks -------------------------------------------------------------------------
    def seal(self) -> None:
        """Queue the current chunk for compression; write every chunk already done."""
        c = self._chunk
        if c.n_messages == 0:
            return
        self._chunk = _Chunk()
        if self._pool is None:
            self._write_chunk(c, _compress(c.pieces, self._level))
            return
        try:
            fut = self._pool.submit(_compress, c.pieces, self._level)
        except RuntimeError:  # interpreter shutting down (atexit): no new futures
            self.write_done(block=True)
            self._write_chunk(c, _compress(c.pieces, self._level))
            return
        self._in_flight.append((c, fut))
        self.write_done(block=len(self._in_flight) > self._max_in_flight)

    def write_done(self, block: bool = False) -> None:
        """Write compressed chunks in order: all finished ones, or (``block``) all."""
        while self._in_flight and (block or self._in_flight[0][1].done()):
            c, fut = self._in_flight.popleft()
            self._write_chunk(c, fut.result())

    def flush(self) -> None:
        """Seal, compress and write everything so far, then flush the file object."""
        self.seal()
        self.write_done(block=True)
        self._fh.flush()

    def _write_chunk(self, c: _Chunk, compressed: tuple[bytes, int, int]) -> None:
        data, size, crc = compressed
        comp = b"zstd"
        body_len = 8 + 8 + 8 + 4 + 4 + len(comp) + 8 + len(data)
        start = self._pos
        head = _CHUNK_HEAD.pack(Opcode.CHUNK, body_len, c.start, c.end, size, crc)
        self._write(head + struct.pack("<I", len(comp)) + comp + struct.pack("<Q", len(data)))
        self._write(data)
        chunk_len = self._pos - start
        b = RecordBuilder()
        offsets: dict[int, int] = {}
        idx_start = self._pos
        for cid, entries in c.index.items():
            offsets[cid] = idx_start + b.count
            b.start_record(Opcode.MESSAGE_INDEX)
            b.write2(cid)
            b.write4(16 * len(entries))
            b.write(b"".join(struct.pack("<QQ", t, o) for t, o in entries))
            b.finish_record()
        rec = b.end()
        self._write(rec)
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=c.start, message_end_time=c.end, chunk_start_offset=start,
                chunk_length=chunk_len, message_index_offsets=offsets,
                message_index_length=len(rec), compression="zstd", compressed_size=len(data),
                uncompressed_size=size,
            )
        )

    def _add_record(self, record: Schema | Channel) -> None:
        b = RecordBuilder()
        record.write(b)
        rec = b.end()
        self._chunk.pieces.append(rec)
        self._chunk.size += len(rec)

    def _write_out_of_chunk(self, rec: bytes) -> None:
        if self._chunk.n_messages or self._in_flight:
            self.flush()
        self._write(rec)

    def _write(self, data: bytes | bytearray) -> None:
        self._fh.write(data)
        self._pos += len(data)

    # -- summary ------------------------------------------------------------------------
    def finish(self) -> None:
        """Write the last chunk, DataEnd, the summary section and the footer."""
        self.flush()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
        b = RecordBuilder()
        DataEnd(data_section_crc=0).write(b)
        self._write(b.end())
        summary_start = self._pos
        groups = [
            (Opcode.SCHEMA, list(self._schemas.values())),
            (Opcode.CHANNEL, list(self._channels.values())),
            (Opcode.STATISTICS, [self._statistics()]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self._attach_indexes),
            (Opcode.METADATA_INDEX, self._meta_indexes),
        ]
        b = RecordBuilder()
        offsets = []
        for opcode, records in groups:
            if not records:
                continue
            g = b.count
            for r in records:
                r.write(b)
            offsets.append(SummaryOffset(opcode, summary_start + g, b.count - g))
        offset_start = summary_start + b.count
        for o in offsets:
            o.write(b)
        summary = b.end()
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        b = RecordBuilder()
        Footer(summary_start, offset_start, crc).write(b)
        self._write(summary + b.end() + MAGIC)
        self._fh.flush()

    def _statistics(self) -> Statistics:
        return Statistics(
            message_count=self._n_messages, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=len(self._attach_indexes),
            metadata_count=len(self._meta_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=self._t_min or 0, message_end_time=self._t_max,
            channel_message_counts=dict(self._counts),
        )
