"""``kflog recover IN OUT``: rewrite a truncated (crashed) log as a valid, indexed one."""

from __future__ import annotations

import argparse

EXAMPLE = """\
examples:
  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/
  head -c 30000 demos/close-box-1_expert_s0_d00.mcap > crashed.mcap.partial   # a crash
  kflog recover crashed.mcap.partial     # writes crashed.mcap, removes the .partial
  kflog recover demos/close-box-1_expert_s0_d00.mcap copy.mcap   # a finished log is copied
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
        "whose run was interrupted is left as NAME.partial; recovering it without OUTPUT "
        "writes NAME and removes NAME.partial.",
        epilog=EXAMPLE,
    )
    p.add_argument("input", help="the (truncated) .mcap log, e.g. NAME.mcap.partial")
    p.add_argument("output", nargs="?", default=None,
                   help="the new .mcap file to write (default for NAME.partial: NAME)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing OUTPUT")
    p.add_argument("--keep-partial", action="store_true",
                   help="keep NAME.partial after recovering it to NAME")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Recover ``args.input`` into ``args.output`` and print what was saved."""
    from kflog.log import recover

    rep = recover(args.input, args.output, overwrite=args.overwrite,
                  keep_partial=args.keep_partial)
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
