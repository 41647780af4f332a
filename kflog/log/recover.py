"""``recover``: rewrite a truncated (or any) kflog log as a valid, indexed MCAP file.

A log whose run was interrupted is left as ``NAME.partial`` (see ``LogWriter``):
``recover("NAME.partial")`` writes ``NAME`` and then removes the ``.partial``, whose every
complete record is now in ``NAME`` (its incomplete tail, if any, could not be decoded).
"""

from __future__ import annotations

import io
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.records import Attachment
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as McapWriter

from kflog import __version__
from kflog._files import (
    RECOVERING_SUFFIX,
    check_new,
    check_outputs,
    final_path,
    output_error,
    publish,
)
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
    removed_input : bool
        True if the source was a ``NAME.partial`` recovered to ``NAME`` and removed.
    """

    in_path: Path
    out_path: Path
    messages: int
    topics: dict[str, int] = field(default_factory=dict)
    bytes_dropped: int = 0
    was_finalised: bool = False
    metadata: int = 0
    attachments: int = 0
    removed_input: bool = False


def recover(in_path: str | Path, out_path: str | Path | None = None, *,
            overwrite: bool = False, keep_partial: bool = False) -> RecoverReport:
    """Copy every complete record of ``in_path`` into a new, finalised ``out_path``.

    Schemas, channels, messages (bytes unchanged, file order), metadata and
    attachments are copied; the new file gets chunk and message indexes, statistics
    and a footer, so any MCAP tool reads it.

    Parameters
    ----------
    in_path : str or Path
        The log to recover, e.g. ``NAME.partial`` left by a crashed recording.
    out_path : str or Path, optional
        Default for ``NAME.partial``: ``NAME``; required for any other input.
    overwrite : bool
        Replace an existing ``out_path`` (otherwise InputError).
    keep_partial : bool
        Keep ``NAME.partial`` after recovering it to ``NAME`` (by default it is removed,
        and only then, once ``NAME`` is written and synced).

    Raises
    ------
    LogFormatError
        If ``in_path`` is not MCAP or a complete record in it is corrupt.
    InputError
        If ``out_path`` is ``in_path`` (any spelling or link), exists (without
        ``overwrite``), or is missing for an input that is not a ``.partial``.
    OutputError
        If ``out_path`` cannot be written (full disk, read-only folder); an earlier
        ``out_path`` and ``in_path`` are left as they were, the temporary file removed.
    """
    in_path = Path(in_path)
    if not in_path.exists():
        raise InputError(f"{in_path}: no such log (check the path)")
    if out_path is None:
        out_path = final_path(in_path)
        if out_path is None:
            raise InputError(f"{in_path}: give the output file (only a NAME.partial log "
                             "recovers to NAME by default)")
    out_path = Path(out_path)
    check_outputs([("the input", in_path)], [("output", out_path)],
                  temporaries=(RECOVERING_SUFFIX,))
    check_new(out_path, overwrite=overwrite, what="log")
    tmp = out_path.with_name(out_path.name + RECOVERING_SUFFIX)  # not NAME.partial: the input
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecoveredLogWarning)
        reader = LogReader(in_path)
    try:
        out = open(tmp, "wb")  # noqa: SIM115
    except OSError as exc:
        raise output_error(out_path, exc, what="log") from exc
    try:
        try:
            with out:  # closing flushes too
                topics, n_attach = _copy(reader, out)
        except OSError as exc:
            if exc.filename not in (None, str(tmp)):  # reading the input's attachments
                raise InputError(f"{in_path}: cannot read log ({exc.strerror})") from exc
            raise output_error(out_path, exc, what="log") from exc
        publish(tmp, out_path, overwrite=overwrite, what="log")
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    index = reader._index
    removed = False
    if not keep_partial and final_path(in_path) == out_path:
        in_path.unlink()
        removed = True
    return RecoverReport(
        in_path=in_path,
        out_path=out_path,
        messages=sum(topics.values()),
        topics=topics,
        bytes_dropped=index.bytes_dropped,
        was_finalised=index.finalised,
        metadata=len(index.metadata),
        attachments=n_attach,
        removed_input=removed,
    )


def _copy(reader: LogReader, out: BinaryIO) -> tuple[dict[str, int], int]:
    """Write every complete record of ``reader`` to ``out`` as a finalised MCAP file,
    synced to disk; return the messages per topic and the number of attachments."""
    index = reader._index
    w = McapWriter(out, chunk_size=4 << 20, compression=CompressionType.ZSTD)
    w.start(profile=MCAP_PROFILE, library=f"kflog/{__version__} recover {LIBRARY_IDENTIFIER}")
    for m in index.metadata:
        w.add_metadata(m.name, m.metadata)
    n_attach = _copy_attachments(index, w)
    topics = _copy_messages(reader, w)
    w.finish()
    out.flush()
    os.fsync(out.fileno())
    return topics, n_attach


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
