"""SIGINT/SIGTERM finalise every open LogWriter, then chain to the previous handler.

A log finalised by a signal keeps its ``NAME.partial`` name (the run was interrupted);
one still open at a normal interpreter exit is renamed to ``NAME``.

Handlers are installed when the first writer opens (only from the main thread, the
only place Python allows it) and the previous ones are restored when the last
writer closes, unless someone else replaced ours in between. Writers still open when
the interpreter exits normally are finalised by an ``atexit`` hook.
"""

from __future__ import annotations

import atexit
import os
import signal
import threading
import weakref
from types import FrameType
from typing import Any, Protocol


class _Closable(Protocol):
    def _close_from_signal(self, complete: bool = False) -> None: ...


_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_open: weakref.WeakSet[Any] = weakref.WeakSet()
_previous: dict[int, Any] = {}
_installed = False


def _handler(signum: int, frame: FrameType | None) -> None:
    prev = _previous.get(signum, signal.SIG_DFL)  # closing the last writer forgets it
    for w in list(_open):
        w._close_from_signal()
    if callable(prev):
        prev(signum, frame)
    elif prev == signal.SIG_DFL:
        # Re-deliver with the default action (terminate) now that files are finalised.
        _uninstall()
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
    # SIG_IGN: ignore, as before.


def _install() -> None:
    global _installed
    if _installed or threading.current_thread() is not threading.main_thread():
        return
    for sig in _SIGNALS:
        _previous[sig] = signal.getsignal(sig)
        signal.signal(sig, _handler)
    _installed = True


def _uninstall() -> None:
    global _installed
    if not _installed or threading.current_thread() is not threading.main_thread():
        return
    for sig in _SIGNALS:
        if signal.getsignal(sig) is _handler:
            prev = _previous.get(sig)
            signal.signal(sig, prev if prev is not None else signal.SIG_DFL)
    _previous.clear()
    _installed = False


@atexit.register
def _close_all_at_exit() -> None:
    for w in list(_open):
        w._close_from_signal(complete=True)


def register(writer: _Closable) -> None:
    """Track an open writer (installing the handlers if this is the first one)."""
    _open.add(writer)
    _install()


def unregister(writer: _Closable) -> None:
    """Forget a closed writer (restoring the previous handlers after the last one)."""
    _open.discard(writer)
    if not _open:
        _uninstall()

