"""The ``kflog`` command. Each subcommand lives in its own module ``kflog/app/cli/cmd_<name>.py``.

A subcommand module defines ``register(subparsers) -> None`` that adds its parser and
sets ``func`` (a callable taking the parsed ``argparse.Namespace`` and returning an
exit code). Modules are discovered, so adding a command never touches this file.

Every parser is given :class:`HelpFormatter` after registration: each option's help
ends with its default, and multi-line epilogs (the examples) are printed as written.
Every line indented by two spaces under an epilog's ``examples:`` heading is a command
that runs as printed (``tests/test_cli_help_examples.py`` runs them all, command after
command, in one temporary folder).
"""

from __future__ import annotations

import argparse
import copy
import errno
import importlib
import pkgutil
import sys
from pathlib import Path
from typing import Any

from kflog import __version__
from kflog._files import Watch, cleanup_on_write_failure, is_disk_error, output_error
from kflog.errors import KflogError, printable


def _shown_default(value: Any) -> str | None:
    """How ``value`` reads as a default in help, or None when it is not shown."""
    if value is None or value is False or value is argparse.SUPPRESS:
        return None
    if isinstance(value, (list, tuple)):
        return " ".join(str(v) for v in value) if value else None
    text = str(value)
    return text or None


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Help that shows every option's default; text with line breaks is kept as written.

    An option whose default is neither None nor False (nor empty) gets
    ``(default: X)`` appended, unless its help already mentions a default. A description
    or epilog with no line break is wrapped to the terminal; one with line breaks (the
    examples) is printed as written, as ``RawDescriptionHelpFormatter`` does.
    """

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if "\n" in text.strip():
            return super()._fill_text(text, width, indent)
        return argparse.HelpFormatter._fill_text(self, text, width, indent)

    def _format_action(self, action: argparse.Action) -> str:
        suffix = self._default_suffix(action) if action.help is None else ""
        if suffix:
            action = copy.copy(action)
            action.help = suffix.strip()
        return super()._format_action(action)

    def _default_suffix(self, action: argparse.Action) -> str:
        if action.option_strings == [] and action.nargs not in ("?", "*"):
            return ""  # a required positional has no default
        shown = _shown_default(action.default)
        if shown is None or "default" in (action.help or "").lower():
            return ""
        return f" (default: {shown})".replace("%", "%%")

    def _get_help_string(self, action: argparse.Action) -> str:
        return (action.help or "") + self._default_suffix(action)


def _use_formatter(parser: argparse.ArgumentParser) -> None:
    """Give ``parser`` and every subparser under it :class:`HelpFormatter`."""
    parser.formatter_class = HelpFormatter
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in set(action.choices.values()):
                _use_formatter(sub)


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every discovered subcommand."""
    parser = argparse.ArgumentParser(
        prog="kflog",
        description="Record, learn and repair keyframe skills; inspect them in Rerun.",
        epilog="examples:\n"
        "  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/\n"
        "  kflog record --help   # a command's options and runnable examples\n",
    )
    parser.add_argument("--version", action="version", version=f"kflog {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            importlib.import_module(f"{__name__}.{info.name}").register(sub)
    _use_formatter(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``kflog`` command."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.argv = argv  # the exact command line, for reports
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    watch = Watch()
    try:
        with cleanup_on_write_failure() as watch:
            return int(args.func(args) or 0)
    except KflogError as exc:
        return _fail(args.command, str(exc), watch)
    except OSError as exc:  # a write (or read) that no kflog code turned into a KflogError
        return _fail(args.command, describe_os_error(exc, watch.outputs), watch)
    except KeyboardInterrupt:
        print(f"kflog {args.command}: interrupted", file=sys.stderr)
        return 130


def describe_os_error(exc: OSError, outputs: list[Path]) -> str:
    """One line for an ``OSError``: the file it names (else, for a failed write, the
    command's ``outputs``), the reason and a hint.

    It reads as a failed write (``PATH: cannot write output: REASON (HINT)``) when it
    names an output or one of its temporary files (``NAME.partial`` ...), or no file.
    """
    name = None if exc.filename is None else str(exc.filename)
    written = name is None or any(name.startswith(str(p)) for p in outputs)
    if name is None and is_disk_error(exc) and outputs:
        name = ", ".join(str(p) for p in outputs)
    if name is None:
        return exc.strerror or str(exc) or type(exc).__name__
    if written and is_disk_error(exc):
        return str(output_error(name, exc, what="output"))
    if exc.errno in (errno.EEXIST, errno.ENOTDIR):  # a file where a folder is needed
        return f"{name}: {exc.strerror}: a file stands where a folder is needed"
    return f"{name}: {exc.strerror or exc}"


def _fail(command: str, message: str, watch: Watch) -> int:
    """Print ``kflog COMMAND: error: MESSAGE`` (control characters escaped); exit code 1."""
    if watch.removed:
        message += f" (removed the incomplete {', '.join(str(p) for p in watch.removed)})"
    print(f"kflog {command}: error: {printable(message)}", file=sys.stderr)
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
