"""Writing output files: never over an existing file silently, always under a temporary name.

Every file kflog writes (logs, skill files) goes through these helpers:

- :func:`check_new` refuses an existing output (an :class:`~kflog.errors.InputError`
  naming it) unless ``overwrite`` is true (``--overwrite`` on the command line);
- an output is written under a temporary name in its own folder and then renamed onto
  its final name (:func:`publish`), so a crash never leaves a half-written file under the
  final name, nor destroys the file it was about to replace;
- a file created through :func:`tempfile.mkstemp` (mode 0600) gets the mode any other
  output gets, ``0o666`` minus the umask (:func:`default_mode`, typically 0644);
- :func:`check_outputs` refuses, before anything is written, an output that is one of
  the command's inputs or another of its outputs (any spelling, symbolic or hard link),
  with or without ``overwrite``;
- a write that fails (full disk, read-only folder, permissions) raises
  :class:`~kflog.errors.OutputError` naming the file (:func:`output_error`), leaves any
  earlier file under the final name as it was, and removes its temporary file;
  :func:`cleanup_on_write_failure` (around every ``kflog`` command) also removes the
  ``.partial`` / ``.part`` files the command's outputs left.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
import threading
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

from kflog.errors import InputError, OutputError

#: Suffix of a log being written; a file ``NAME.partial`` was left by a crash or an
#: interrupted run (``kflog recover NAME.partial`` turns it into ``NAME``).
PARTIAL_SUFFIX = ".partial"
#: Suffix of an output written completely but not yet published under its name (the
#: imported log of a bag, the learn log while the skill file is written).
STAGED_SUFFIX = ".part"
#: Suffix of the log ``kflog recover`` writes before renaming it.
RECOVERING_SUFFIX = ".recovering"
#: Temporary files that may stand next to an output while it is written.
TEMPORARY_SUFFIXES = (PARTIAL_SUFFIX, STAGED_SUFFIX, STAGED_SUFFIX + PARTIAL_SUFFIX,
                      RECOVERING_SUFFIX)

#: ``errno`` of a write that failed because of the disk or folder, not of kflog.
DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM,
                         errno.EFBIG, errno.EIO})
_HINTS = {
    errno.ENOSPC: "the disk is full: free some space or write to another disk",
    errno.EDQUOT: "the disk quota is used up: free some space or write to another disk",
    errno.EROFS: "the file system is read-only: write to another folder",
    errno.EACCES: "check the folder's permissions, or write to another folder",
    errno.EPERM: "check the folder's permissions, or write to another folder",
    errno.EFBIG: "the file system or a size limit does not allow a file this large",
    errno.ENOTDIR: "a file stands where a folder is needed",
    errno.EEXIST: "a file stands where a folder is needed",
}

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


def staged_path(path: str | Path) -> Path:
    """Where ``path`` is written before it is published: ``NAME.part``, same folder."""
    path = Path(path)
    return path.with_name(path.name + STAGED_SUFFIX)


def final_path(partial: str | Path) -> Path | None:
    """The final name of a ``NAME.partial`` file (``NAME``), or None for any other name."""
    partial = Path(partial)
    if partial.name.endswith(PARTIAL_SUFFIX) and len(partial.name) > len(PARTIAL_SUFFIX):
        return partial.with_name(partial.name[: -len(PARTIAL_SUFFIX)])
    return None


def output_error(path: str | Path, exc: OSError, *, what: str = "file") -> OutputError:
    """The :class:`OutputError` of a failed write of ``path``: its reason and a hint.

    >>> str(output_error("a.json", OSError(errno.ENOSPC, "No space left on device")))
    'a.json: cannot write file: No space left on device (the disk is full: free some ...'
    """
    reason = exc.strerror or str(exc) or type(exc).__name__
    hint = _HINTS.get(exc.errno or 0)
    return OutputError(path, what, f"{reason} ({hint})" if hint else reason)


def is_disk_error(exc: BaseException | None) -> bool:
    """True if ``exc`` or an exception it was raised from is a failed write.

    That is an :class:`OutputError`, or an ``OSError`` whose ``errno`` is one of
    :data:`DISK_ERRNOS`, anywhere in the chain of ``__cause__`` / ``__context__``.
    """
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OutputError) or (isinstance(exc, OSError)
                                            and exc.errno in DISK_ERRNOS):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def _kind(mode: int) -> str:
    """What a file that is not a regular file is, in words."""
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a named pipe"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def check_new(path: str | Path, *, overwrite: bool = False, what: str = "file") -> None:
    """Raise InputError if ``path`` exists and ``overwrite`` is false.

    An existing ``path`` that is not a regular file (a folder, a device such as
    ``/dev/null``, a pipe) is refused even with ``overwrite``: renaming a new file onto
    it would replace it.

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
    try:
        mode = path.stat().st_mode
    except OSError:
        mode = None  # missing, or a dangling link (refused below without overwrite)
    except ValueError as exc:  # e.g. an embedded NUL byte
        raise InputError(f"{path!r}: not a usable file name ({exc})") from None
    if mode is not None and not stat.S_ISREG(mode):
        raise InputError(f"{path}: is {_kind(mode)}, not a {what}; kflog writes a new "
                         f"regular file: give a file name (not replacing {path}, even with "
                         "--overwrite)")
    if not overwrite and (path.exists() or path.is_symlink()):
        raise InputError(f"{path}: {what} exists; not overwriting it (pass --overwrite to "
                         "replace it, or choose another output)")
    folder = _first_existing_parent(path)
    if folder is not None and not folder.is_dir():
        raise InputError(f"{path}: cannot write the {what} there: {folder} is a file, not a "
                         "folder")


def _first_existing_parent(path: Path) -> Path | None:
    """The nearest folder above ``path`` that exists (or the file in its place)."""
    for parent in path.absolute().parents:
        if parent.exists():
            return parent
        if parent.is_symlink():  # dangling: whatever it points to is missing
            return None
    return None


# -------------------------------------------------------------- inputs vs outputs
Named = tuple[str, "str | os.PathLike[str] | None"]


def _identity(path: Path) -> set[tuple[object, ...]]:
    """Keys that two names of one file share: the resolved path and, if it exists, the
    device and inode (so hard links and symbolic links match too)."""
    keys: set[tuple[object, ...]] = {("path", os.path.normcase(os.path.realpath(path)))}
    with contextlib.suppress(OSError, ValueError):
        st = os.stat(path)
        keys.add(("inode", st.st_dev, st.st_ino))
    return keys


def _input_files(label: str, path: Path) -> list[tuple[str, Path]]:
    """``path`` and, for a folder (a rosbag2 bag), the files directly in it."""
    found = [(label, path)]
    with contextlib.suppress(OSError):
        if path.is_dir():
            found += [(f"{label} (in folder {path})", p) for p in sorted(path.iterdir())
                      if p.is_file()]
    return found


def check_outputs(inputs: Iterable[Named], outputs: Iterable[Named], *,
                  temporaries: Sequence[str] = (PARTIAL_SUFFIX,)) -> None:
    """Refuse an output that is one of the inputs or another output, before anything is written.

    Names are compared as files, not as text: ``a.json``, ``./a.json``, ``sub/../a.json``,
    a symbolic link and a hard link to it are one file (resolved path, or device and
    inode). An output is refused whatever ``--overwrite`` says. Also refused: an input
    that is the temporary file an output is written under (``NAME.partial`` of a log
    ``NAME``; ``temporaries`` lists the suffixes). The outputs are remembered for
    :func:`cleanup_on_write_failure`.

    Parameters
    ----------
    inputs, outputs : iterable of (str, path or None)
        What each file is on the command line (``"--out"``, ``"demonstration log"``) and
        its path; None entries (an option not given) are skipped. An input folder (a
        bag) counts with the files directly in it.
    temporaries : sequence of str
        Suffixes of the temporary files the outputs are written under.

    Raises
    ------
    InputError
        Naming both files and both roles.
    """
    ins = [f for label, p in inputs if p is not None for f in _input_files(label, Path(p))]
    outs = [(label, Path(p)) for label, p in outputs if p is not None]
    in_keys = [(label, p, _identity(p)) for label, p in ins]
    seen: list[tuple[str, Path, set[tuple[object, ...]]]] = []
    for label, out in outs:
        keys = _identity(out)
        for in_label, inp, ikeys in in_keys:
            if keys & ikeys:
                raise InputError(
                    f"{label} {out} is the same file as {in_label} {inp}: an output never "
                    f"replaces an input of the same command (not even with --overwrite); "
                    f"choose another {label}")
            for suffix in temporaries:
                tmp = out.with_name(out.name + suffix)
                if _identity(tmp) & ikeys:
                    raise InputError(
                        f"{label} {out} would be written as {tmp}, which is "
                        f"{in_label} {inp}: choose another {label}")
        for other_label, other, okeys in seen:
            if keys & okeys:
                raise InputError(f"{label} {out} and {other_label} {other} are the same file; "
                                 "give each output its own name")
        seen.append((label, out, keys))
    _watch_outputs(out for _, out in outs)


# ---------------------------------------------------------- cleaning up after failure
class Watch:
    """The outputs a command declared (``outputs``), which of their temporary files
    existed then, and those removed after a failed write (``removed``)."""

    def __init__(self) -> None:
        self.outputs: list[Path] = []
        self.temporaries: list[tuple[Path, bool]] = []
        self.removed: list[Path] = []

    def add(self, out: Path) -> None:
        self.outputs.append(out)
        for suffix in TEMPORARY_SUFFIXES:
            tmp = out.with_name(out.name + suffix)
            self.temporaries.append((tmp, tmp.exists() or tmp.is_symlink()))

    def remove_new_temporaries(self) -> list[Path]:
        removed = []
        for tmp, existed in self.temporaries:
            if not existed and (tmp.is_file() or tmp.is_symlink()):
                with contextlib.suppress(OSError):
                    tmp.unlink()
                    removed.append(tmp)
        return removed


_watch: Watch | None = None


def _watch_outputs(outputs: Iterable[Path]) -> None:
    if _watch is not None:
        for out in outputs:
            _watch.add(out)


@contextlib.contextmanager
def cleanup_on_write_failure() -> Iterator[Watch]:
    """Remove the temporary files of a command's outputs when a write fails.

    Inside the block, :func:`check_outputs` notes each output's temporary files
    (``NAME.partial``, ``NAME.part`` ...). When the block raises an exception for which
    :func:`is_disk_error` holds (a full disk, a read-only folder), those that did not
    exist when they were noted are removed (a crash or a signal still leaves
    ``NAME.partial`` for ``kflog recover``). The yielded :class:`Watch` names the
    declared outputs and the removed files.
    """
    global _watch
    outer, _watch = _watch, Watch()
    watch = _watch
    try:
        yield watch
    except BaseException as exc:
        if is_disk_error(exc):
            watch.removed += watch.remove_new_temporaries()
        raise
    finally:
        _watch = outer


# ------------------------------------------------------------------------ writing
def publish(tmp: str | Path, path: str | Path, *, overwrite: bool = False,
            what: str = "file") -> None:
    """Rename the finished ``tmp`` onto ``path`` (same folder); atomic.

    Without ``overwrite`` an existing ``path`` (even one created while ``tmp`` was
    written) is left alone: InputError, and ``tmp`` stays where it is. A rename that
    fails (a read-only folder) raises :class:`OutputError` naming ``path``.
    """
    tmp, path = Path(tmp), Path(path)
    try:
        _publish(tmp, path, overwrite=overwrite, what=what)
    except OSError as exc:
        raise output_error(path, exc, what=what) from exc


def _publish(tmp: Path, path: Path, *, overwrite: bool, what: str) -> None:
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)  # fails if path exists: no window for a silent overwrite
    except FileExistsError:
        raise InputError(f"{path}: {what} appeared while it was written; not overwriting it "
                         f"(the new one is {tmp})") from None
    except OSError as exc:
        if exc.errno in (errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.EIO):
            raise  # a rename fails the same way
        check_new(path, what=what)  # no hard links on this file system: check, rename
        os.replace(tmp, path)
        return
    tmp.unlink()


def write_bytes(path: str | Path, data: bytes, *, overwrite: bool = False,
                what: str = "file") -> None:
    """Write ``data`` to ``path`` atomically: temporary file, fsync, rename.

    The file gets :func:`default_mode` (not mkstemp's 0600). Raises InputError if
    ``path`` exists and ``overwrite`` is false, and :class:`OutputError` (naming
    ``path``; an earlier file under that name is left as it was, the temporary file
    removed) if it cannot be written.
    """
    path = Path(path)
    check_new(path, overwrite=overwrite, what=what)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise output_error(path, exc, what=what) from exc
    try:
        try:
            os.fchmod(fd, default_mode())
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            raise output_error(path, exc, what=what) from exc
        publish(tmp, path, overwrite=overwrite, what=what)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str, *, overwrite: bool = False,
               what: str = "file") -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically, as :func:`write_bytes` does."""
    write_bytes(path, text.encode("utf-8"), overwrite=overwrite, what=what)


__all__ = ["DISK_ERRNOS", "PARTIAL_SUFFIX", "RECOVERING_SUFFIX", "STAGED_SUFFIX",
           "TEMPORARY_SUFFIXES", "check_new", "check_outputs", "cleanup_on_write_failure",
           "Watch", "default_mode", "final_path", "is_disk_error", "output_error",
           "partial_path", "publish", "staged_path", "write_bytes", "write_text"]
