"""kflog's exceptions. Every one names the file (and where known the field, value, offset)."""

from __future__ import annotations

import unicodedata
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


class OutputError(KflogError):
    """An output file could not be written (full disk, read-only folder, permissions).

    Parameters
    ----------
    path : str or Path
        The file that was being written (its final name).
    what : str
        What it is, for the message (``"log"``, ``"skill file"``, ``"recording"``).
    reason : str
        Why, e.g. ``No space left on device`` (``OSError.strerror``) and a hint.
    """

    def __init__(self, path: str | Path, what: str, reason: str) -> None:
        self.path = str(path)
        self.what = what
        self.reason = reason
        super().__init__(f"{self.path}: cannot write {what}: {reason}")


def printable(text: str) -> str:
    """``text`` with control and format characters escaped, line breaks kept.

    A value echoed in a message (a key, a topic or a file name from someone else's file)
    cannot then move the cursor, clear the terminal (``ESC[2J``) or reorder text (bidi
    controls): each such character is shown as ``\\xNN``, ``\\uNNNN`` or ``\\UNNNNNNNN``.

    >>> printable("key \\x1b[2J")
    'key \\\\x1b[2J'
    """
    out = []
    for ch in text:
        if ch != "\n" and unicodedata.category(ch) in ("Cc", "Cf", "Cs", "Zl", "Zp"):
            code = ord(ch)
            out.append(f"\\x{code:02x}" if code < 0x100 else
                       f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}")
        else:
            out.append(ch)
    return "".join(out)


def shown(name: str) -> str:
    """A name read from a file (a frame, a field) as an unquoted list in a message shows
    it: as it is, or quoted and escaped (``repr``) when it is empty or has a space, a
    quote, a comma or a control character, so that a line break read from a bag cannot
    split a one-line error and an empty name is still seen.

    >>> shown("fr3_hand"), shown("tag 0"), shown("")
    ('fr3_hand', "'tag 0'", "''")
    """
    plain = name.isprintable() and not any(c.isspace() or c in "'\"," for c in name)
    return name if name and plain else repr(name)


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
        loc = printable(".".join(str(p) for p in e["loc"])) or "(top level)"
        value = e.get("input")
        got = "" if isinstance(value, dict | list) else f" (got {value!r:.80})"
        lines.append(f"{source}: field {loc}: {e['msg']}{got}")
    more = len(errors) - limit
    return "\n".join(lines + ([f"... and {more} more error(s)"] if more > 0 else []))
