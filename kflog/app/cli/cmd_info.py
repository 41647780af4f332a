"""``kflog info LOG``: what a log holds (session, topics, time range, finalised or not)."""

from __future__ import annotations

import argparse
import warnings

from kflog.log import LogReader, RecoveredLogWarning

EXAMPLE = (
    "Example: kflog record --task close-box-1 --demos 1 --out demos/ && "
    "kflog info demos/close-box-1_expert_s0_d00.mcap"
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``info`` subcommand."""
    p = subparsers.add_parser(
        "info",
        help="show a log's session, topics, counts, schemas, time range and size",
        description="Show what a kflog log holds. Truncated (crashed) logs are read up to "
        "their last complete chunk and reported as not finalised.",
        epilog=EXAMPLE,
    )
    p.add_argument("log", help="the .mcap log file")
    p.set_defaults(func=run)


def _seconds(ns: int) -> str:
    return f"{ns / 1e9:.3f} s"


def format_info(reader: LogReader) -> str:
    """The text ``kflog info`` prints for an open log."""
    lines = [f"log:        {reader.path}", f"size:       {reader.size:,} bytes"]
    if reader.finalised:
        lines.append("finalised:  yes")
    else:
        lines.append(
            f"finalised:  NO (recording stopped abruptly): {reader.recovered_messages} messages "
            f"readable, last {reader.bytes_dropped:,} bytes lost; repair with `kflog recover`"
        )
    tr = reader.time_range
    if tr is None:
        lines.append("time range: (no messages)")
    else:
        lines.append(
            f"time range: {tr[0]} .. {tr[1]} ns ({_seconds(tr[0])} .. {_seconds(tr[1])}, "
            f"duration {_seconds(tr[1] - tr[0])})"
        )
    if reader.session is None:
        lines.append("session:    (none)")
    else:
        lines.append("session:")
        for k, v in reader.session.model_dump().items():
            lines.append(f"  {k}: {v}")
    lines.append("topics:")
    infos = sorted(reader.topics.values(), key=lambda i: i.topic)
    width = max([len(i.topic) for i in infos + reader.foreign_channels] + [5])
    for i in infos:
        lines.append(f"  {i.topic:<{width}}  {i.count:>8}  {i.schema_name} v{i.schema_version}")
    if reader.foreign_channels:
        lines.append("foreign channels (not decoded by kflog):")
        for i in reader.foreign_channels:
            name = i.schema_name or "(no schema)"
            lines.append(f"  {i.topic:<{width}}  {i.count:>8}  {name} [{i.encoding}]")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Print the summary of ``args.log``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecoveredLogWarning)  # reported in the text
        reader = LogReader(args.log)
    print(format_info(reader))
    return 0
