"""``--live [TARGET]``: stream the logs a command writes to Rerun while it runs."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Iterator
from pathlib import Path

HELP = (
    "watch it live in Rerun while it runs: no TARGET spawns the viewer; 'serve' serves the "
    "web viewer on 127.0.0.1 and prints its URL; a Rerun URL (rerun+http://HOST:PORT/proxy) "
    "connects to a running viewer or a headless sink (rerun --save F.rrd --port PORT); "
    "FILE.rrd writes a file. The log on disk is unchanged and never waits for the viewer"
)


def add_live_argument(p: argparse.ArgumentParser) -> None:
    """Add ``--live [TARGET]`` to a subcommand's parser."""
    p.add_argument("--live", nargs="?", const="spawn", default=None, metavar="TARGET", help=HELP)
    from kflog.app.cli._types import nonneg_float

    p.add_argument("--live-linger", type=nonneg_float, default=None, metavar="S", help=(
        "with --live serve, keep serving this many seconds after the run (default: until "
        "Ctrl-C)"))


def live_file(args: argparse.Namespace) -> Path | None:
    """The file ``--live FILE.rrd`` writes (an output of the command), else None."""
    target = getattr(args, "live", None)
    return Path(target) if target is not None and target.endswith(".rrd") else None


@contextlib.contextmanager
def live_session(
    args: argparse.Namespace, *, label: str | None = None
) -> Iterator[object | None]:
    """Inside the block every LogWriter the command creates is streamed to ``--live``.

    Yields the ``replay.live.LiveSink`` (None without ``--live``); prints where the data
    goes before and what was streamed (and dropped) after, on stderr.
    """
    target = getattr(args, "live", None)
    if target is None:
        yield None
        return
    from kflog.log import observe_writers
    from replay.live import SERVE, open_target

    opened = open_target(target)
    if opened.kind == SERVE:
        print(f"live: web viewer at {opened.url}", file=sys.stderr, flush=True)
    elif not opened.reachable:
        print(f"live: nothing accepts connections at {opened.url}; the run goes on without "
              "the viewer (its log is written as usual)", file=sys.stderr, flush=True)
    else:
        print(f"live: streaming to {opened.url or opened.kind}", file=sys.stderr, flush=True)
    sink = opened.sink(label=label)
    try:
        with observe_writers(sink.observer_for):
            yield sink
    finally:
        print(sink.close().format(), file=sys.stderr, flush=True)
        if opened.kind == SERVE:
            _linger(getattr(args, "live_linger", None), opened.url)
        opened.close()


def _linger(seconds: float | None, url: str | None) -> None:
    """Keep the web viewer's server up after the run (the data lives in this process)."""
    what = "until Ctrl-C" if seconds is None else f"for {seconds:g} s"
    print(f"live: run done; serving {url} {what}", file=sys.stderr, flush=True)
    deadline = None if seconds is None else time.monotonic() + seconds
    try:
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass

