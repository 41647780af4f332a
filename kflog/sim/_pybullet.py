"""``pybullet``, imported without its "pybullet build time: ..." banner.

pybullet's C extension prints that line to standard error when it is first imported,
so it stood in front of every command's messages. The import happens here, once, with
file descriptor 2 pointed at /dev/null and C's stdio flushed on both sides; everything
written to stderr before and after is untouched, and an import error is still raised
(and reported) after the descriptor is restored.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import pybullet_data


def _flush_c_stdio() -> None:
    """Flush C's stdio buffers (the banner is printf'ed, buffered when not a terminal)."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no libc symbols to flush with: nothing to do
        pass


@contextmanager
def _fd_silenced(fd: int = 2) -> Iterator[None]:
    """Point file descriptor ``fd`` at /dev/null for the duration (C-level writes too)."""
    try:
        sys.stderr.flush()
        _flush_c_stdio()
        saved = os.dup(fd)
    except (OSError, ValueError, AttributeError):  # no usable descriptor (closed): as is
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        _flush_c_stdio()
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


if "pybullet" in sys.modules:
    import pybullet
else:
    with _fd_silenced(2):
        import pybullet

__all__ = ["pybullet", "pybullet_data"]
