"""Safe sweeps: one run per results directory, workers that die with it, total wall time.

- :func:`sweep_lock` holds ``OUT/.kflog-experiment.lock`` (an ``flock``, released by the
  kernel even when the holder is killed) for the whole run; a second run on the same
  ``--out`` is refused with the lock's path and the pid holding it, and a lock left by a
  dead run is taken over with a message.
- :func:`die_with_parent` is called first thing in every worker: on Linux the kernel
  sends it SIGKILL when its parent dies (``prctl(PR_SET_PDEATHSIG)``), and a watchdog
  thread also exits when the parent pid changes (other systems, or a parent that died
  before the ``prctl``).
- :func:`reap_descendants_with_us` kills processes that cannot be made to die with
  their parent (a local Ray node's agents) once the sweep is gone.
- :class:`WallClock` records each invocation's wall time in ``OUT/wall_times.json``
  (updated every few seconds, so a killed run's time is kept); :func:`wall_times` sums
  them for the report.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

from kflog.errors import InputError

LOCK_NAME = ".kflog-experiment.lock"
WALL_TIMES_NAME = "wall_times.json"
#: Environment variable naming the pid a worker must die with.
PARENT_ENV = "KFLOG_EXPERIMENT_PARENT"
#: Seconds between two checks of the parent pid, and two updates of wall_times.json.
POLL_SECONDS = 1.0
HEARTBEAT_SECONDS = 2.0
_PR_SET_PDEATHSIG = 1
#: Exit status of a worker whose parent died (EX_SOFTWARE).
ORPHAN_EXIT = 70

_held: dict[str, int] = {}  # lock path -> nesting depth, for re-entrant use in one process
_held_guard = threading.Lock()


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _read_holder(path: Path) -> dict:
    try:
        data = json.loads(path.read_text() or "{}")
    except (OSError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


@contextlib.contextmanager
def sweep_lock(out: Path, *, command: str = "") -> Iterator[Path]:
    """Hold the lock of the results directory ``out`` for the duration of the block.

    Parameters
    ----------
    out : Path
        Results directory (created when missing).
    command : str
        Written into the lock file, for the message another run shows.

    Yields
    ------
    Path
        The lock file.

    Raises
    ------
    InputError
        Another live process holds the lock (the message names the file and its pid).
    """
    import fcntl

    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    key = str(path.resolve())
    with _held_guard:
        if _held.get(key):
            _held[key] += 1
            nested = True
        else:
            nested = False
    if nested:
        try:
            yield path
        finally:
            with _held_guard:
                _held[key] -= 1
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)  # not inherited by the workers
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            h = _read_holder(path)
            who = (f"pid {h.get('pid', '?')} on {h.get('host', '?')}, "
                   f"started {h.get('started', '?')}")
            raise InputError(
                f"{path}: another kflog experiment ({who}) is running on this results "
                "directory; wait for it to finish, stop it, or use another --out"
            ) from None
        old = _read_holder(path)
        if old.get("pid"):
            print(f"{path}: taking over the lock of pid {old['pid']} (started "
                  f"{old.get('started', '?')}), which is no longer running", file=sys.stderr)
        info = {"pid": os.getpid(), "host": socket.gethostname(), "started": _now(),
                "command": command}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
        with _held_guard:
            _held[key] = 1
        try:
            yield path
        finally:
            with _held_guard:
                _held.pop(key, None)
            os.ftruncate(fd, 0)  # empty and unlocked: released cleanly
    finally:
        os.close(fd)  # closing the descriptor releases the flock


def die_with_parent(parent_pid: int | None = None) -> None:
    """Make this process exit when its parent dies (call it first thing in a worker).

    Parameters
    ----------
    parent_pid : int, optional
        The pid the parent had when it started this process (default: the environment
        variable :data:`PARENT_ENV`, else the current parent). When the parent is already
        another process, this one exits at once.
    """
    if parent_pid is None:
        env = os.environ.get(PARENT_ENV, "")
        parent_pid = int(env) if env.isdigit() else os.getppid()
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before the prctl
        os._exit(ORPHAN_EXIT)

    def watch() -> None:
        while True:
            time.sleep(POLL_SECONDS)
            if os.getppid() != parent_pid:
                print(f"parent {parent_pid} is gone: worker {os.getpid()} exits",
                      file=sys.stderr, flush=True)
                os._exit(ORPHAN_EXIT)

    threading.Thread(target=watch, name="kflog-parent-watch", daemon=True).start()


_REAPER = """
import os, signal, sys, time
parent = int(sys.argv[1])
procs = [tuple(int(x) for x in a.split(":")) for a in sys.argv[2:]]
def started(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return int(fh.read().rsplit(")", 1)[1].split()[19])
    except (OSError, ValueError, IndexError):
        return None
while os.getppid() == parent:
    time.sleep(0.5)
for pid, t in procs:
    if started(pid) == t:  # the same process, not a reused pid
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
"""


def _proc_table() -> dict[int, tuple[int, int]]:
    """pid -> (parent pid, start time in clock ticks), read from /proc (Linux)."""
    table = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            table[int(entry)] = (int(fields[1]), int(fields[19]))
        except (OSError, ValueError, IndexError):
            continue
    return table


def reap_descendants_with_us() -> subprocess.Popen | None:
    """Kill this process's current descendants when it dies, even by SIGKILL (Linux).

    For processes this one cannot make die with it, such as a local Ray node's: ray
    2.61's dashboard and runtime-env agents outlive a killed driver and ignore SIGTERM.
    A small watcher process polls its parent; when this process is gone it sends SIGKILL
    to each descendant recorded now (checked by start time, so a reused pid is spared).

    Returns
    -------
    subprocess.Popen or None
        The watcher (stop it with ``kill()`` once the descendants are shut down
        normally); None off Linux.
    """
    if not sys.platform.startswith("linux"):
        return None
    table = _proc_table()
    children: dict[int, list[int]] = {}
    for pid, (ppid, _) in table.items():
        children.setdefault(ppid, []).append(pid)
    todo, found = [os.getpid()], []
    while todo:
        for c in children.get(todo.pop(), []):
            found.append(c)
            todo.append(c)
    if not found:
        return None
    return subprocess.Popen(
        [sys.executable, "-c", _REAPER, str(os.getpid()),
         *(f"{pid}:{table[pid][1]}" for pid in found)],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def wall_times(out: Path) -> list[dict]:
    """The wall-time segments recorded in ``out`` (one per invocation), oldest first.

    Returns
    -------
    list of dict
        Each ``{"started": ISO time, "seconds": float, "pid": int}``; empty when none.

    Raises
    ------
    InputError
        ``wall_times.json`` exists but is not a list of segments.
    """
    path = out / WALL_TIMES_NAME
    if not path.exists():
        return []
    try:
        segments = json.loads(path.read_text())["segments"]
        return [dict(s, seconds=float(s["seconds"])) for s in segments]
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: field segments: not a list of wall-time segments "
                         f"({exc}); delete the file to start the count again") from exc


class WallClock:
    """Record this invocation's wall time as one segment of ``OUT/wall_times.json``.

    Use as a context manager; the segment is written at the start, every
    :data:`HEARTBEAT_SECONDS` and at the end, so a killed run loses at most that much.
    """

    def __init__(self, out: Path) -> None:
        self.path = out / WALL_TIMES_NAME
        self._segments = wall_times(out)
        self._t0 = 0.0
        self._stop = threading.Event()
        self._io = threading.Lock()
        self._thread: threading.Thread | None = None

    @property
    def seconds(self) -> float:
        """Wall time of this invocation so far (s)."""
        return time.perf_counter() - self._t0

    def tick(self) -> None:
        """Write the current segment's wall time."""
        with self._io:
            self._segments[-1]["seconds"] = round(self.seconds, 3)
            tmp = self.path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps({"segments": self._segments}, indent=1))
            os.replace(tmp, self.path)

    def __enter__(self) -> WallClock:
        self._t0 = time.perf_counter()
        self._segments.append({"started": _now(), "seconds": 0.0, "pid": os.getpid()})
        self.tick()

        def beat() -> None:
            while not self._stop.wait(HEARTBEAT_SECONDS):
                self.tick()

        self._thread = threading.Thread(target=beat, name="kflog-wall-clock", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.tick()
