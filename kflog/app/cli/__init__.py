"""The ``kflog`` command. Each subcommand lives in its own module ``kflog/app/cli/cmd_<name>.py``.

A subcommand module defines ``register(subparsers) -> None`` that adds its parser and
sets ``func`` (a callable taking the parsed ``argparse.Namespace`` and returning an
exit code). Modules are discovered, so adding a command never touches this file.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from kflog import __version__
from kflog.errors import KflogError


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every discovered subcommand."""
    parser = argparse.ArgumentParser(
        prog="kflog",
        description="Record, learn and repair keyframe skills; inspect them in Rerun.",
        epilog="Example: kflog record --task close-box-1 --demos 6 --seed 0 --out demos/",
    )
    parser.add_argument("--version", action="version", version=f"kflog {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            importlib.import_module(f"{__name__}.{info.name}").register(sub)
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
    try:
        return int(args.func(args) or 0)
    except KflogError as exc:
        print(f"kflog {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"kflog {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
