"""``kflog recover IN OUT``: rewrite a truncated (crashed) log as a valid, indexed one."""

from __future__ import annotations

import argparse

from kflog.log import recover

EXAMPLE = (
    "Example: kflog recover demos/close-box-1_expert_s0_d00.mcap repaired.mcap && "
    "kflog info repaired.mcap"
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``recover`` subcommand."""
    p = subparsers.add_parser(
        "recover",
        help="rewrite a truncated log as a valid, indexed one",
        description="Copy every complete record (schemas, channels, messages, metadata, "
        "attachments) of a log into a new, finalised MCAP file with indexes and a summary. "
        "Messages after the last complete chunk of a crashed recording are lost.",
        epilog=EXAMPLE,
    )
    p.add_argument("input", help="the (truncated) .mcap log")
    p.add_argument("output", help="the new .mcap file to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Recover ``args.input`` into ``args.output`` and print what was saved."""
    rep = recover(args.input, args.output)
    state = "was already finalised" if rep.was_finalised else "was not finalised"
    print(f"{rep.in_path} {state}; wrote {rep.out_path}")
    print(
        f"saved {rep.messages} messages, {rep.metadata} metadata and {rep.attachments} "
        f"attachment records; dropped {rep.bytes_dropped:,} bytes of incomplete tail"
    )
    for topic, n in sorted(rep.topics.items()):
        print(f"  {topic}  {n}")
    return 0
