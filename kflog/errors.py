"""kflog's exceptions. Every one names the file (and where known the field, value, offset)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pydantic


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


class DataWarning(UserWarning):
    """Data kflog reads but doubts, and what it did about it (e.g. keyframes that share a
    stamp, merged into one); the message names the file, topic and values."""


def describe_validation_error(err: pydantic.ValidationError, source: str, *,
                              limit: int = 5) -> str:
    """A pydantic validation error as lines ``source: field a.b: message (got value)``.

    Parameters
    ----------
    err : pydantic.ValidationError
    source : str
        What was validated (a file name), at the start of every line.
    limit : int
        At most this many errors are listed, then ``... and N more error(s)``.

    Returns
    -------
    str
        For an ``InputError``; values are shown up to 80 characters, mappings and lists
        not at all.
    """
    errors = err.errors()
    lines = []
    for e in errors[:limit]:
        loc = ".".join(str(p) for p in e["loc"]) or "(top level)"
        value = e.get("input")
        got = "" if isinstance(value, dict | list) else f" (got {value!r:.80})"
        lines.append(f"{source}: field {loc}: {e['msg']}{got}")
    more = len(errors) - limit
    return "\n".join(lines + ([f"... and {more} more error(s)"] if more > 0 else []))
