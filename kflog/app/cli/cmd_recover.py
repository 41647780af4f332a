"""``kflog recover IN OUT``: rewrite a truncated (crashed) log as a valid, indexed one."""

from __future__ import annotations

import argparse

from kflog.app.cli._grammar import add_json, add_out, add_overwrite
from kflog.errors import InputError

EXAMPLE = """\
examples:
  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/
  head -c 30000 demos/close-box-1_expert_s0_d00.mcap > crashed.mcap.partial   # a crash
  kflog recover crashed.mcap.partial     # writes crashed.mcap, removes the .partial
  kflog recover demos/close-box-1_expert_s0_d00.mcap --out copy.mcap   # a finished log is copied
  kflog info copy.mcap

A recording that crashed leaves NAME.mcap.partial (kflog info reports it as not
finalised); kflog recover NAME.mcap.partial writes NAME.mcap.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``recover`` subcommand."""
    p = subparsers.add_parser(
        "recover",
        help="rewrite a truncated log as a valid, indexed one",
        description="Copy every complete record (schemas, channels, messages, metadata, "
        "attachments) of a log into a new, finalised MCAP file with indexes and a summary. "
        "Messages after the last complete chunk of a crashed recording are lost. A log "
        "whose run was interrupted is left as NAME.partial; recovering it without --out "
        "writes NAME and removes NAME.partial.",
        epilog=EXAMPLE,
    )
    p.add_argument("input", metavar="LOG", help="the (truncated) .mcap log, e.g. "
                   "NAME.mcap.partial")
    # the second positional is the old spelling of --out, kept for one release
    p.add_argument("output", nargs="?", default=None, help=argparse.SUPPRESS)
    add_out(p, help="the new .mcap file to write (default for NAME.partial: NAME)",
            metavar="LOG")
    add_overwrite(p)
    add_json(p, "what was recovered")
    p.add_argument("--keep-partial", action="store_true",
                   help="keep NAME.partial after recovering it to NAME")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Recover ``args.input`` into ``args.output`` and print what was saved."""
    import json
    import sys

    if args.output is not None:
        if args.out is not None:
            raise InputError("give the output once: --out LOG")
        print("kflog: the second positional OUTPUT is deprecated and will be removed in the "
              "next release; use --out", file=sys.stderr)
        args.out = args.output
    from kflog.log import recover

    rep = recover(args.input, args.out, overwrite=args.overwrite,
                  keep_partial=args.keep_partial)
    if args.json:
        print(json.dumps({"input": str(rep.in_path), "out": str(rep.out_path),
                          "was_finalised": rep.was_finalised, "messages": rep.messages,
                          "metadata": rep.metadata, "attachments": rep.attachments,
                          "bytes_dropped": rep.bytes_dropped, "topics": dict(rep.topics),
                          "removed_input": rep.removed_input}))
        return 0
    state = "was already finalised" if rep.was_finalised else "was not finalised"
    print(f"{rep.in_path} {state}; wrote {rep.out_path}")
    print(
        f"saved {rep.messages} messages, {rep.metadata} metadata and {rep.attachments} "
        f"attachment records; dropped {rep.bytes_dropped:,} bytes of incomplete tail"
    )
    for topic, n in sorted(rep.topics.items()):
        print(f"  {topic}  {n}")
    if rep.removed_input:
        print(f"removed {rep.in_path} (everything it held that could be read is in "
              f"{rep.out_path})")
    return 0
