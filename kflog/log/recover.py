"""``recover``: rewrite a truncated (or any) kflog log as a valid, indexed MCAP file."""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.records import Attachment
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as McapWriter

from kflog import __version__
from kflog.constants import MCAP_PROFILE
from kflog.errors import InputError
from kflog.log import _index
from kflog.log.reader import LogReader, RecoveredLogWarning


@dataclass(frozen=True)
class RecoverReport:
    """What ``recover`` saved.

    Attributes
    ----------
    in_path, out_path : Path
        Source and rewritten log.
    messages : int
        Messages copied (every channel, kflog's and foreign ones).
    topics : dict of str to int
        Messages copied per topic.
    bytes_dropped : int
        Bytes of the source's incomplete tail that were lost.
    was_finalised : bool
        True if the source was already a valid log (then nothing is lost).
    metadata : int
        Metadata records copied. ``attachments`` likewise.
    """

    in_path: Path
    out_path: Path
    messages: int
    topics: dict[str, int] = field(default_factory=dict)
    bytes_dropped: int = 0
    was_finalised: bool = False
    metadata: int = 0
    attachments: int = 0


def recover(in_path: str | Path, out_path: str | Path) -> RecoverReport:
    """Copy every complete record of ``in_path`` into a new, finalised ``out_path``.

    Schemas, channels, messages (bytes unchanged, file order), metadata and
    attachments are copied; the new file gets chunk and message indexes, statistics
    and a footer, so any MCAP tool reads it.

    Raises
    ------
    LogFormatError
        If ``in_path`` is not MCAP or a complete record in it is corrupt.
    InputError
        If ``out_path`` is ``in_path`` or cannot be written.
    """
    in_path, out_path = Path(in_path), Path(out_path)
    if out_path.exists() and out_path.resolve() == in_path.resolve():
        raise InputError(f"recover needs a new output file (got {out_path} for both)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecoveredLogWarning)
        reader = LogReader(in_path)
    index = reader._index
    try:
        out = open(out_path, "wb")  # noqa: SIM115
    except OSError as exc:
        raise InputError(f"cannot create {out_path}: {exc}") from exc
    with out:
        w = McapWriter(out, chunk_size=4 << 20, compression=CompressionType.ZSTD)
        w.start(profile=MCAP_PROFILE, library=f"kflog/{__version__} recover {LIBRARY_IDENTIFIER}")
        for m in index.metadata:
            w.add_metadata(m.name, m.metadata)
        n_attach = _copy_attachments(index, w)
        topics = _copy_messages(reader, w)
        w.finish()
    return RecoverReport(
        in_path=in_path,
        out_path=out_path,
        messages=sum(topics.values()),
        topics=topics,
        bytes_dropped=index.bytes_dropped,
        was_finalised=index.finalised,
        metadata=len(index.metadata),
        attachments=n_attach,
    )


def _copy_messages(reader: LogReader, w: McapWriter) -> dict[str, int]:
    index = reader._index
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    topics: dict[str, int] = {}
    for channel, msg, _, _ in reader._iter_raw(None, ordered=False):
        cid = channel_ids.get(channel.id)
        if cid is None:
            sid = 0
            if channel.schema_id:
                sid = schema_ids.get(channel.schema_id, 0)
                schema = index.schemas.get(channel.schema_id)
                if not sid and schema is not None:
                    sid = w.register_schema(schema.name, schema.encoding, schema.data)
                    schema_ids[channel.schema_id] = sid
            cid = w.register_channel(
                channel.topic, channel.message_encoding, sid, dict(channel.metadata)
            )
            channel_ids[channel.id] = cid
        w.add_message(cid, msg.log_time, msg.data, msg.publish_time, msg.sequence)
        topics[channel.topic] = topics.get(channel.topic, 0) + 1
    return topics


def _copy_attachments(index: _index.FileIndex, w: McapWriter) -> int:
    n = 0
    with open(index.path, "rb") as fh:
        for body in _index.iter_attachments(index, fh):
            a = Attachment.read(ReadDataStream(io.BytesIO(body)))
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
            n += 1
    return n
