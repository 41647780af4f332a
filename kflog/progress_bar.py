"""Progress that shows wherever a command runs: a bar on a terminal, plain lines otherwise.

On a terminal, a ``tqdm`` bar sized from the terminal: tqdm hides a bar when the
terminal reports zero rows, as a pseudo-terminal that was never sized does (``script``,
some CI runners, ``docker exec -t``), so :func:`progress_bar` passes the size that
:func:`shutil.get_terminal_size` reports (80 x 24 when the terminal reports 0).

Without a terminal (a pipe, a file, CI, ``nohup``) a bar would print nothing useful
until the end; :class:`LineProgress` prints one plain line per step (per episode, case
or demonstration) to stderr instead, so a long command shows it is alive. ``--quiet``
(``enabled=False``) silences both.
"""

from __future__ import annotations

import shutil
import sys
import time
from typing import Any


class LineProgress:
    """One line per step on stderr: ``DESC: UNIT N/TOTAL (ELAPSED s) KEY=VALUE ...``.

    The subset of ``tqdm``'s interface kflog uses: :meth:`update`, :meth:`set_postfix`,
    :meth:`set_postfix_str`, :meth:`write`, :meth:`close`, and the context manager.
    """

    def __init__(self, *, total: int | None = None, desc: str = "", unit: str = "it",
                 initial: int = 0, **_ignored: Any) -> None:
        self.total, self.desc, self.unit, self.n = total, desc, unit, initial
        self.postfix = ""
        self._t0 = time.monotonic()

    def set_postfix(self, **values: Any) -> None:
        """Shown with the next line, as ``key=value`` pairs."""
        self.postfix = " ".join(f"{k}={v}" for k, v in values.items())

    def set_postfix_str(self, text: str) -> None:
        """Shown with the next line, as written."""
        self.postfix = str(text)

    def update(self, n: int = 1) -> None:
        """Count ``n`` steps and print one line."""
        self.n += n
        of = f"/{self.total}" if self.total else ""
        tail = f" {self.postfix}" if self.postfix else ""
        print(f"{self.desc}: {self.unit} {self.n}{of} ({time.monotonic() - self._t0:.0f} s)"
              f"{tail}", file=sys.stderr, flush=True)

    def write(self, text: str) -> None:
        """Print a message line."""
        print(text, file=sys.stderr, flush=True)

    def close(self) -> None:
        """Nothing to clear."""

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def progress_bar(*, enabled: bool | None = None, **kwargs: Any):
    """Progress on stderr: a ``tqdm`` bar on a terminal, else :class:`LineProgress`.

    Parameters
    ----------
    enabled : bool, optional
        False silences it (``--quiet``); default (None or True): shown, as a bar on a
        terminal and as plain lines otherwise.
    **kwargs
        Passed to ``tqdm`` (``total``, ``desc``, ``unit``, ``initial``, ``leave``...).
    """
    from tqdm import tqdm

    if enabled is False:
        return tqdm(disable=True, file=sys.stderr, **kwargs)
    if not sys.stderr.isatty():
        return LineProgress(**kwargs)
    size = shutil.get_terminal_size()
    kwargs.setdefault("ncols", max(size.columns, 40))
    kwargs.setdefault("nrows", max(size.lines, 4))
    return tqdm(file=sys.stderr, **kwargs)
