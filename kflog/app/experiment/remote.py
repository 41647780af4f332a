"""Ray tasks without a shared filesystem: a case's files travel as bytes.

The driver sends the saved config and the case's existing files (a resumed case keeps
its demonstrations, skill and finished methods) with the task; the task runs the case in
a temporary directory on its node and returns every file it wrote or changed, its
``worker.log`` included; the driver writes them below ``--out``.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from pathlib import Path, PurePosixPath
from typing import TypedDict

from kflog.app.experiment.config import Case

#: Case-relative file name -> content.
Files = dict[str, bytes]


class CaseResult(TypedDict):
    """What a Ray task returns: the traceback text (None on success) and the files."""

    error: str | None
    files: Files


def pack_case(case: Case, out: Path) -> Files:
    """Every file of ``case`` below ``out`` (none for a case not started), by relative path."""
    d = case.directory(out)
    if not d.is_dir():
        return {}
    return {p.relative_to(d).as_posix(): p.read_bytes()
            for p in sorted(d.rglob("*")) if p.is_file() and not p.name.endswith(".tmp")}


def _safe_target(d: Path, rel: str) -> Path:
    parts = PurePosixPath(rel).parts
    if not parts or PurePosixPath(rel).is_absolute() or ".." in parts:
        raise ValueError(f"refusing to write {rel!r} outside the case directory {d}")
    return d.joinpath(*parts)


def unpack_case(case: Case, out: Path, files: Files) -> list[Path]:
    """Write a task's files below ``out``; the ``.json`` markers last, each atomically.

    A method's ``<method>.json`` marks it finished, so it is written after its log.

    Returns
    -------
    list of Path
        The files written.
    """
    d = case.directory(out)
    written = []
    for rel in sorted(files, key=lambda r: (r.endswith(".json"), r)):
        target = _safe_target(d, rel)
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(target.name + ".tmp")
        tmp.write_bytes(files[rel])
        os.replace(tmp, target)
        written.append(target)
    return written


@contextmanager
def _output_to(path: Path) -> Iterator[None]:
    """Send this process's output to ``path`` for a while: file descriptors 1 and 2 (native
    code's output) and Python's ``sys.stdout``/``sys.stderr``, which a host (Ray, pytest)
    may have replaced."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    text = open(os.dup(fd), "w", buffering=1, errors="replace")  # noqa: SIM115 - closed below
    try:
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        with redirect_stdout(text), redirect_stderr(text):
            yield
    finally:
        text.close()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for f in (fd, *saved):
            os.close(f)


def run_case_remote(config_json: str, suite: str, task: str, seed: int,
                    files: Files) -> CaseResult:
    """Run one case in a temporary directory; return its new and changed files (Ray task).

    Parameters
    ----------
    config_json : str
        The sweep's ``config.json``.
    suite, task, seed
        The case.
    files : dict of str to bytes
        The case's existing files (:func:`pack_case`).

    Returns
    -------
    CaseResult
        ``error`` (None, or the traceback) and the files written or changed, with
        ``worker.log`` (the task's output).
    """
    from kflog.app.experiment.worker import run_case_safely

    case = Case(suite, task, int(seed))  # type: ignore[arg-type]
    with tempfile.TemporaryDirectory(prefix="kflog-case-") as tmp:
        root = Path(tmp)
        (root / "config.json").write_text(config_json)
        d = case.directory(root)
        d.mkdir(parents=True)
        unpack_case(case, root, files)
        log = d / "worker.log"
        with _output_to(log):
            error = run_case_safely(str(root), suite, task, int(seed))
            if error:
                print(error, file=sys.stderr)
        produced = pack_case(case, root)
    changed = {k: v for k, v in produced.items() if files.get(k) != v}
    return CaseResult(error=error, files=changed)
