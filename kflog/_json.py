"""Parse JSON from files kflog did not write: duplicate keys and huge integers refused.

``json.loads`` keeps the last of two equal keys (so a file can say one thing to a
reader and another to kflog) and raises a bare ``ValueError`` about
``sys.set_int_max_str_digits`` on an integer of more than 4300 digits. :func:`loads`
raises :class:`~kflog.errors.InputError` naming the source and the key instead.
"""

from __future__ import annotations

import json
from typing import Any

from kflog.errors import InputError, printable

#: Most digits an integer in a kflog input file may have (a seed has at most 10).
MAX_INT_DIGITS = 40


class _HugeInt:
    """What an integer with too many digits parses to, until its key is known."""

    def __init__(self, digits: int) -> None:
        self.digits = digits


def _parse_int(text: str) -> int | _HugeInt:
    digits = len(text.lstrip("-"))
    return _HugeInt(digits) if digits > MAX_INT_DIGITS else int(text)


def _huge(value: Any) -> _HugeInt | None:
    """The first huge integer in ``value`` or in the lists nested in it (objects were
    checked when they were built)."""
    if isinstance(value, _HugeInt):
        return value
    if isinstance(value, list):
        for v in value:
            found = _huge(v)
            if found is not None:
                return found
    return None


def _huge_error(source: str, where: str, huge: _HugeInt) -> InputError:
    return InputError(f"{source}: {where}: an integer of {huge.digits} digits (at most "
                      f"{MAX_INT_DIGITS})")


def loads(text: str, source: str) -> Any:
    """Parse ``text`` as JSON; ``source`` (a file name) starts every message.

    Raises
    ------
    InputError
        On invalid JSON (line and column), a key given twice in one object, or an
        integer of more than :data:`MAX_INT_DIGITS` digits (naming its key).
    """

    def pairs(items: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in items:
            if key in out:
                raise InputError(f"{source}: key {key!r} appears twice in one JSON object "
                                 "(give each key once)")
            huge = _huge(value)
            if huge is not None:
                raise _huge_error(source, f"field {printable(key)}", huge)
            out[key] = value
        return out

    try:
        data = json.loads(text, object_pairs_hook=pairs, parse_int=_parse_int)
    except json.JSONDecodeError as e:
        raise InputError(f"{source}: not valid JSON (line {e.lineno}, column {e.colno}: "
                         f"{e.msg})") from None
    except RecursionError:
        raise InputError(f"{source}: JSON nested too deeply") from None
    huge = _huge(data)
    if huge is not None:
        raise _huge_error(source, "top level", huge)
    return data


__all__ = ["MAX_INT_DIGITS", "loads"]
