"""kflog's exceptions. Every one names the file (and where known the field, value, offset)."""

from __future__ import annotations

from pathlib import Path


class KflogError(Exception):
    """Base of every error kflog raises on purpose."""


class LogFormatError(KflogError):
    """A log file is corrupt or not an MCAP file."""

    def __init__(self, path: str | Path, offset: int | None, reason: str) -> None:
        self.path = str(path)
        self.offset = offset
        self.reason = reason
        where = f" at byte offset {offset}" if offset is not None else ""
        super().__init__(f"{self.path}{where}: {reason}")


class TopicSchemaError(KflogError):
    """A message of one type was written on a topic that already carries another."""


class InputError(KflogError):
    """Bad user input (files, arguments, data) with the file and value that are wrong."""
