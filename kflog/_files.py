"""Writing output files: never over an existing file silently, always under a temporary name.

Every file kflog writes (logs, skill files) goes through these helpers:

- :func:`check_new` refuses an existing output (an :class:`~kflog.errors.InputError`
  naming it) unless ``overwrite`` is true (``--overwrite`` on the command line);
- an output is written under a temporary name in its own folder and then renamed onto
  its final name (:func:`publish`), so a crash never leaves a half-written file under the
  final name, nor destroys the file it was about to replace;
- a file created through :func:`tempfile.mkstemp` (mode 0600) gets the mode any other
  output gets, ``0o666`` minus the umask (:func:`default_mode`, typically 0644).
"""

from __future__ import annotations

import os
import tempfile
import threading
from pathlib import Path

from kflog.errors import InputError

#: Suffix of a log being written; a file ``NAME.partial`` was left by a crash or an
#: interrupted run (``kflog recover NAME.partial`` turns it into ``NAME``).
PARTIAL_SUFFIX = ".partial"

_umask_lock = threading.Lock()


def default_mode() -> int:
    """The mode ``open()`` gives a new file: ``0o666`` minus the process umask."""
    try:  # Linux: read it without changing it
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    with _umask_lock:
        mask = os.umask(0o022)
        os.umask(mask)
    return 0o666 & ~mask


def partial_path(path: str | Path) -> Path:
    """The temporary name of ``path`` while it is written: ``NAME.partial``, same folder."""
    path = Path(path)
    return path.with_name(path.name + PARTIAL_SUFFIX)


def final_path(partial: str | Path) -> Path | None:
    """The final name of a ``NAME.partial`` file (``NAME``), or None for any other name."""
    partial = Path(partial)
    if partial.name.endswith(PARTIAL_SUFFIX) and len(partial.name) > len(PARTIAL_SUFFIX):
        return partial.with_name(partial.name[: -len(PARTIAL_SUFFIX)])
    return None


def check_new(path: str | Path, *, overwrite: bool = False, what: str = "file") -> None:
    """Raise InputError if ``path`` exists and ``overwrite`` is false.

    Parameters
    ----------
    path : str or Path
        The output about to be written.
    overwrite : bool
        Replacing an existing file was asked for (``--overwrite``).
    what : str
        What the file is, for the message (``"log"``, ``"skill file"``).
    """
    path = Path(path)
    if not overwrite and (path.exists() or path.is_symlink()):
        raise InputError(f"{path}: {what} exists; not overwriting it (pass --overwrite to "
                         "replace it, or choose another output)")


def publish(tmp: str | Path, path: str | Path, *, overwrite: bool = False,
            what: str = "file") -> None:
    """Rename the finished ``tmp`` onto ``path`` (same folder); atomic.

    Without ``overwrite`` an existing ``path`` (even one created while ``tmp`` was
    written) is left alone: InputError, and ``tmp`` stays where it is.
    """
    tmp, path = Path(tmp), Path(path)
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)  # fails if path exists: no window for a silent overwrite
    except FileExistsError:
        raise InputError(f"{path}: {what} appeared while it was written; not overwriting it "
                         f"(the new one is {tmp})") from None
    except OSError:  # no hard links on this file system: check, then rename
        check_new(path, what=what)
        os.replace(tmp, path)
        return
    tmp.unlink()


def write_text(path: str | Path, text: str, *, overwrite: bool = False,
               what: str = "file") -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically: temporary file, fsync, rename.

    The file gets :func:`default_mode` (not mkstemp's 0600). Raises InputError if
    ``path`` exists and ``overwrite`` is false, or if it cannot be written.
    """
    path = Path(path)
    check_new(path, overwrite=overwrite, what=what)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InputError(f"{path}: cannot write {what} ({exc.strerror})") from None
    try:
        os.fchmod(fd, default_mode())
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        publish(tmp, path, overwrite=overwrite, what=what)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


__all__ = ["PARTIAL_SUFFIX", "check_new", "default_mode", "final_path", "partial_path",
           "publish", "write_text"]
