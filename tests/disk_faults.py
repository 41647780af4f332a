"""A full disk, a read-only folder or a folder without write permission, for one test.

Tests may run as root, for whom ``chmod 0o500`` blocks nothing, and without a tmpfs to
fill; so the faults are made where Python reaches the OS. Inside one folder (the test's
``tmp_path``):

- ``"full"``: every file opened for writing takes bytes from a shared budget; a
  ``write`` past it raises ``OSError(ENOSPC)``, as ``write(2)`` on a full disk does
  (opening, renaming and removing still work, as they do on a full ext4);
- ``"read-only"`` (``EROFS``) and ``"no-permission"`` (``EACCES``): creating a file or
  folder, opening one for writing, renaming or linking onto a name there raises, as
  the kernel does on a read-only mount or a folder the user may not write.

Reading is never affected, and files outside the folder are not either. Use::

    def test_x(tmp_path, monkeypatch):
        fail_writes(monkeypatch, tmp_path, "full", after_bytes=10_000)
"""

from __future__ import annotations

import builtins
import errno
import io
import os
from pathlib import Path
from typing import Any

import pytest

FAULTS = {"full": errno.ENOSPC, "read-only": errno.EROFS, "no-permission": errno.EACCES}


def _where(file: Any) -> str | None:
    """The absolute path of what ``open`` was given (a name or a descriptor)."""
    if isinstance(file, int):
        try:
            return os.readlink(f"/proc/self/fd/{file}")
        except OSError:
            return None
    try:
        return os.path.abspath(os.fsdecode(file))
    except TypeError:
        return None


def _writes(mode: str) -> bool:
    return any(c in mode for c in "wxa+")


class _Disk:
    def __init__(self, folder: Path, fault: str, after_bytes: int) -> None:
        self.folder = os.path.realpath(folder)
        self.errno = FAULTS[fault]
        self.fault = fault
        self.left = after_bytes
        self.failures = 0

    def inside(self, path: str | None) -> bool:
        if path is None:
            return False
        real = os.path.realpath(path)
        return real == self.folder or real.startswith(self.folder + os.sep)

    def error(self, path: str | None = None) -> OSError:
        self.failures += 1
        return OSError(self.errno, os.strerror(self.errno), path)


class _FullFile:
    """A file on the full disk: its writes fail once the budget is spent."""

    def __init__(self, fh: Any, disk: _Disk) -> None:
        self._fh = fh
        self._disk = disk

    def write(self, data: Any) -> int:
        n = len(data) if isinstance(data, str) else memoryview(data).nbytes
        if n > self._disk.left:
            raise self._disk.error()  # write(2) names no file
        self._disk.left -= n
        return self._fh.write(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._fh, name)

    def __enter__(self) -> _FullFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self._fh.close()

    def __iter__(self) -> Any:
        return iter(self._fh)


def fail_writes(monkeypatch: pytest.MonkeyPatch, folder: Path, fault: str, *,
                after_bytes: int = 0) -> _Disk:
    """Make writes in ``folder`` fail with ``fault`` (see the module docstring).

    Returns the fault's state; its ``failures`` counts the errors raised.
    """
    disk = _Disk(folder, fault, after_bytes)
    real_open, real_os_open = io.open, os.open
    real_mkdir, real_replace, real_rename, real_link = os.mkdir, os.replace, os.rename, os.link

    def fake_open(file: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        where = _where(file)
        if not (_writes(mode) and disk.inside(where)):
            return real_open(file, mode, *args, **kwargs)
        if fault != "full" and not isinstance(file, int):
            raise disk.error(os.fsdecode(file))
        return _FullFile(real_open(file, mode, *args, **kwargs), disk)

    def fake_os_open(path: Any, flags: int, *args: Any, **kwargs: Any) -> int:
        creates = flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT)
        if fault != "full" and creates and disk.inside(_where(path)):
            raise disk.error(os.fsdecode(path))
        return real_os_open(path, flags, *args, **kwargs)

    def fake_mkdir(path: Any, *args: Any, **kwargs: Any) -> None:
        if fault != "full" and disk.inside(_where(path)):
            raise disk.error(os.fsdecode(path))
        real_mkdir(path, *args, **kwargs)

    def onto(real: Any) -> Any:
        def fake(src: Any, dst: Any, *args: Any, **kwargs: Any) -> Any:
            if fault != "full" and disk.inside(_where(dst)):
                raise disk.error(os.fsdecode(dst))
            return real(src, dst, *args, **kwargs)
        return fake

    monkeypatch.setattr(builtins, "open", fake_open)
    monkeypatch.setattr(io, "open", fake_open)
    monkeypatch.setattr(os, "open", fake_os_open)
    monkeypatch.setattr(os, "mkdir", fake_mkdir)
    monkeypatch.setattr(os, "replace", onto(real_replace))
    monkeypatch.setattr(os, "rename", onto(real_rename))
    monkeypatch.setattr(os, "link", onto(real_link))
    return disk


def files(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative name -> bytes): what a command left."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


__all__ = ["FAULTS", "fail_writes", "files"]
