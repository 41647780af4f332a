"""The grammar every subcommand follows (``tests/test_cli_grammar.py`` checks it).

- the main input is positional, with a metavar naming its kind (``LOG``, ``SKILL``,
  ``BAG``, ``DIR``);
- every written output is ``--out`` (old spellings stay as hidden aliases for one
  release and print a deprecation note);
- ``--overwrite``, ``--json``, ``--seed`` and ``--quiet`` mean the same wherever they
  apply;
- exit codes: :data:`EXIT_CODES`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

#: The exit codes of every kflog command.
EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_FAILED = 0, 1, 2, 3
EXIT_CODES = ("exit codes: 0 success; 1 error (a bad input or a failed write: the message "
              "says which);\n"
              "2 usage (a wrong option); 3 the skill or the check failed (kflog execute: the "
              "skill fails\n"
              "the task's success test; kflog replay --check: the replay differs from the "
              "log)")


class _DeprecatedAlias(argparse.Action):
    """An old spelling of an option: stores into the new one and says so on stderr."""

    def __init__(self, option_strings: list[str], dest: str, *, new: str,
                 **kwargs: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        print(f"kflog: {option_string} is deprecated and will be removed in the next "
              f"release; use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_alias(p: argparse.ArgumentParser, old: str, *, new: str, dest: str,
              type: Any = Path) -> None:
    """A hidden, deprecated spelling ``old`` of option ``new`` (same ``dest``)."""
    p.add_argument(old, dest=dest, type=type, action=_DeprecatedAlias, new=new,
                   help=argparse.SUPPRESS)


def add_out(p: argparse.ArgumentParser, *, help: str, metavar: str = "OUT",
            required: bool = False, default: Any = None, aliases: tuple[str, ...] = (),
            type: Any = Path) -> None:
    """``--out`` (plus hidden aliases for its old spellings)."""
    p.add_argument("--out", type=type, default=default, required=required, metavar=metavar,
                   help=help)
    for old in aliases:
        add_alias(p, old, new="--out", dest="out", type=type)


def add_overwrite(p: argparse.ArgumentParser, what: str = "--out") -> None:
    """``--overwrite``: replace an existing output (never an input)."""
    p.add_argument("--overwrite", action="store_true",
                   help=f"replace an existing {what} (default: refuse); an input is never "
                        "replaced")


def add_json(p: argparse.ArgumentParser, what: str = "the result") -> None:
    """``--json``: print one JSON object on stdout."""
    p.add_argument("--json", action="store_true", help=f"print {what} as one JSON object")


def add_quiet(p: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress (a bar on a terminal, one line per step otherwise)."""
    p.add_argument("--quiet", "-q", action="store_true",
                   help="print no progress on stderr (else a bar on a terminal and one line "
                        "per step when stderr is a file or a pipe)")


__all__ = ["EXIT_CODES", "EXIT_ERROR", "EXIT_FAILED", "EXIT_OK", "EXIT_USAGE", "add_alias",
           "add_json", "add_out", "add_overwrite", "add_quiet"]
