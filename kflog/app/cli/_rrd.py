"""``--save OUT.rrd``: a Rerun recording collected in memory, then written atomically.

``RecordingStream.save`` streams to the file from a Rust thread that reports a full disk
only in its own log and leaves a truncated ``.rrd`` behind; here the recording goes to an
in-memory stream, and the finished bytes are written with :func:`kflog._files.write_bytes`
(temporary file, fsync, rename): a write that fails raises ``OutputError`` naming the file
and leaves no file, nor a changed earlier one.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rerun import BinaryStream, RecordingStream


class RrdFile:
    """Collect everything logged to ``rec`` from now on; :meth:`write` saves it.

    Parameters
    ----------
    rec : rerun.RecordingStream
        A fresh stream: call this before logging anything to it.
    """

    def __init__(self, rec: RecordingStream) -> None:
        self._rec = rec
        self._stream: BinaryStream = rec.binary_stream()

    def write(self, path: str | Path, *, overwrite: bool = False) -> None:
        """Flush and close the stream, then write the recording to ``path`` (``.rrd``).

        Raises
        ------
        InputError
            If ``path`` exists and ``overwrite`` is false.
        OutputError
            If it cannot be written (full disk, read-only folder).
        """
        from kflog._files import write_bytes

        self._rec.flush()
        self._rec.disconnect()  # the footer is written now
        data = self._stream.read(flush=False) or b""
        write_bytes(path, data, overwrite=overwrite, what="recording")


__all__ = ["RrdFile"]
