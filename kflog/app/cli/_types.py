"""Argparse ``type=`` functions for every numeric option of the ``kflog`` command.

Each one turns the option's text into a number or raises ``argparse.ArgumentTypeError``
with what was expected and what was given, so ``kflog improve --alpha nan`` ends in
``kflog improve: error: argument --alpha: must be a finite number (got 'nan')`` and
exit status 2, never a traceback. Bounds that keep one run's time and memory finite
(camera size, rollouts, episodes, candidates) are set here too, with the option.

Use::

    p.add_argument("--rollouts", type=positive_int, ...)
    p.add_argument("--width", type=int_in(1, MAX_CAMERA_PX), ...)
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

from kflog.errors import InputError

#: Largest camera width or height (pixels) the simulation is asked for.
MAX_CAMERA_PX = 2048
#: Largest seed (seeds are stored as 64-bit integers and given to numpy and pybullet).
MAX_SEED = 2**32 - 1
#: Largest count of anything one command runs (rollouts, episodes, demos, candidates ...).
MAX_COUNT = 100_000


def _int(text: str) -> int:
    try:
        return int(text.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer (got {text!r})") from None


def _float(text: str) -> float:
    try:
        value = float(text.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number (got {text!r})") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number (got {text!r})")
    return value


def int_in(lo: int, hi: int) -> Callable[[str], int]:
    """A type function for integers in [lo, hi]."""

    def parse(text: str) -> int:
        return _int_within(text, lo, hi, f"an integer from {lo} to {hi}")

    parse.__name__ = f"int_in_{lo}_{hi}"
    return parse


def float_in(lo: float, hi: float) -> Callable[[str], float]:
    """A type function for finite numbers in [lo, hi]."""

    def parse(text: str) -> float:
        value = _float(text)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be a number from {lo:g} to {hi:g} "
                                             f"(got {text!r})")
        return value

    parse.__name__ = "float_in"
    return parse


def _int_within(text: str, lo: int, hi: int, what: str) -> int:
    """``text`` as an integer in [lo, hi], else an error saying ``what`` it must be."""
    value = _int(text)
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"must be {what} (got {text!r})")
    return value


def positive_int(text: str) -> int:
    """An integer from 1 to ``MAX_COUNT``."""
    return _int_within(text, 1, MAX_COUNT, f"an integer >= 1 (at most {MAX_COUNT})")


def nonneg_int(text: str) -> int:
    """An integer from 0 to ``MAX_COUNT``."""
    return _int_within(text, 0, MAX_COUNT, f"an integer >= 0 (at most {MAX_COUNT})")


def seed(text: str) -> int:
    """A seed: an integer from 0 to ``MAX_SEED``."""
    return _int_within(text, 0, MAX_SEED, f"a seed, an integer from 0 to {MAX_SEED}")


def port(text: str) -> int:
    """A TCP port, 1 to 65535."""
    return _int_within(text, 1, 65535, "a TCP port from 1 to 65535")


def finite_float(text: str) -> float:
    """Any finite number (not nan, not inf)."""
    return _float(text)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0 (got {text!r})")
    return value


def nonneg_float(text: str) -> float:
    """A finite number >= 0."""
    value = _float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0 (got {text!r})")
    return value


def probability(text: str) -> float:
    """A number in [0, 1]."""
    value = _float(text)
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"must be a probability in [0, 1] (got {text!r})")
    return value


def unique_paths(paths: Sequence[str | os.PathLike], option: str) -> None:
    """Refuse a file given twice, also under two spellings (``a.mcap``, ``./a.mcap``, a link).

    Raises
    ------
    InputError
        Naming both spellings.
    """
    seen: dict[object, str] = {}
    for p in paths:
        path = Path(p)
        try:
            st = path.stat()
            key: object = (st.st_dev, st.st_ino)
        except OSError:  # a missing file is reported by whoever opens it
            key = os.path.normcase(os.path.abspath(path))
        if key in seen:
            raise InputError(f"{option}: {p} is the same file as {seen[key]}; give each "
                             "file once")
        seen[key] = str(p)


__all__ = [
    "MAX_CAMERA_PX",
    "MAX_COUNT",
    "MAX_SEED",
    "finite_float",
    "float_in",
    "int_in",
    "nonneg_float",
    "nonneg_int",
    "port",
    "positive_float",
    "positive_int",
    "probability",
    "seed",
    "unique_paths",
]
