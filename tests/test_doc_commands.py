"""Every ``kflog`` command in the README's and docs' code blocks parses.

A command a reader copies from the docs must at least be a valid command line: the
subcommand exists, its options exist and its values pass their types. This does not run
the commands (``tests/test_cli_help_examples.py`` runs the ``--help`` examples).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from kflog.app.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _code_lines(text: str) -> list[str]:
    """Lines inside fenced code blocks, with backslash continuations joined."""
    out, inside, pending = [], False, ""
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            inside, pending = not inside, ""
            continue
        if not inside:
            continue
        line = pending + line
        if line.rstrip().endswith("\\"):
            pending = line.rstrip()[:-1] + " "
            continue
        pending = ""
        out.append(line)
    return out


def _commands() -> list[tuple[str, str]]:
    found = []
    for doc in DOCS:
        for line in _code_lines(doc.read_text()):
            text = line.strip()
            if text.startswith("$ "):
                text = text[2:]
            # one shell command: up to a comment, a pipe or a command separator
            text = re.split(r"\s(?:#|\||&&|;)\s?", f" {text}")[0].strip()
            if not text.startswith("kflog "):
                continue
            # a usage synopsis marks optional parts with [...]; a trailing & backgrounds
            text = text.replace("[", " ").replace("]", " ").removesuffix("&").strip()
            word = text.split()[1]
            if word in SUBCOMMANDS or word.startswith("-"):  # not a diagram's "kflog core"
                found.append((doc.relative_to(ROOT).as_posix(), text))
    return found


def _subcommands() -> set[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return set(sub.choices)


SUBCOMMANDS = _subcommands()


COMMANDS = _commands()


def test_the_docs_have_commands():
    assert len(COMMANDS) >= 30
    assert {doc for doc, _ in COMMANDS} >= {"README.md"}


@pytest.mark.parametrize("doc, command", COMMANDS, ids=[f"{d}:{c[:60]}" for d, c in COMMANDS])
def test_doc_command_parses(doc, command):
    argv = shlex.split(command)[1:]
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            build_parser().parse_args(argv)
    except SystemExit as exc:
        if exc.code not in (0, None):  # --help exits 0
            pytest.fail(f"{doc}: `{command}` does not parse: {err.getvalue().strip()}")
