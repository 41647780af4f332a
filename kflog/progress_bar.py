"""Progress bars that show on any terminal (tqdm, sized from the terminal).

tqdm hides a bar when the terminal reports zero rows, as a pseudo-terminal that was
never sized does (``script``, some CI runners, ``docker exec -t``): the command then
ran for minutes with no sign of life. :func:`progress_bar` passes the size that
:func:`shutil.get_terminal_size` reports, which falls back to 80 x 24 when the terminal
reports 0, and shows the bar only when ``stderr`` is a terminal unless told otherwise.
"""

from __future__ import annotations

import shutil
import sys
from typing import Any


def progress_bar(*, enabled: bool | None = None, **kwargs: Any):
    """A ``tqdm`` bar on stderr.

    Parameters
    ----------
    enabled : bool, optional
        Show it; default: when stderr is a terminal.
    **kwargs
        Passed to ``tqdm`` (``total``, ``desc``, ``unit``, ``initial``, ``leave``...).
    """
    from tqdm import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    size = shutil.get_terminal_size()
    kwargs.setdefault("ncols", max(size.columns, 40))
    kwargs.setdefault("nrows", max(size.lines, 4))
    return tqdm(disable=not enabled, file=sys.stderr, **kwargs)
