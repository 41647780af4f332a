"""``kflog info LOG...``: what logs hold (session, topics, rates, chunks), checked first.

Every record is read and checked (chunk CRCs, message and chunk indexes, statistics,
the session metadata); ``--fast`` reads only the summary, the message indexes and the
metadata. Problems go to stderr, each naming the file and the byte offset; the exit
status is 1 when any file is corrupt or unreadable.
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
from pathlib import Path

from kflog.errors import printable
from kflog.log.info import LogInfo, TopicStats, inspect_log

EXAMPLE = """\
examples:
  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/
  kflog info demos/close-box-1_expert_s0_d00.mcap
  kflog info demos/                               # every .mcap file of the folder
  kflog info 'demos/*.mcap' --fast --json         # a quoted glob; summaries only
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``info`` subcommand."""
    p = subparsers.add_parser(
        "info",
        help="check logs and show their session, topics (count, rate, times, compression, "
        "chunks), size and state",
        description="Check each log and show what it holds: size, time range, session, "
        "whether it was finalised, and per topic its schema, message count, rate, first and "
        "last log time, compression and number of chunks. Every chunk's CRC and every "
        "record is checked against the summary (statistics, indexes) unless --fast. "
        "Truncated (crashed) logs are read up to their last complete record and reported as "
        "not finalised. Exit status 1 if any file is corrupt or unreadable.",
        epilog=EXAMPLE,
    )
    p.add_argument("logs", nargs="+", metavar="LOG",
                   help=".mcap files, folders (their *.mcap files, sorted) or quoted globs")
    p.add_argument("--fast", action="store_true",
                   help="read only the summary, message indexes and metadata (no chunk is "
                   "decompressed or CRC-checked)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON document: an object for one file argument, else a "
                   "list of objects (fields in docs/log_format.md)")
    p.set_defaults(func=run)


def expand(args: list[str]) -> tuple[list[Path], list[str]]:
    """The files the arguments name, and an error for each argument that names none.

    A folder stands for its ``*.mcap`` files (sorted), an argument that does not exist
    and contains ``*``, ``?`` or ``[`` is a glob (sorted matches); a file is itself.
    Each file is listed once.
    """
    files: list[Path] = []
    errors: list[str] = []
    for arg in args:
        p = Path(arg)
        if p.is_dir():
            found = sorted(f for f in p.glob("*.mcap") if f.is_file())
            if not found:
                errors.append(f"{arg}: folder has no .mcap files")
        elif not p.exists() and glob.has_magic(arg):
            found = sorted(Path(f) for f in glob.glob(arg) if Path(f).is_file())
            if not found:
                errors.append(f"{arg}: no file matches this pattern")
        else:
            found = [p]  # a missing file is reported by inspect_log
        files += [f for f in found if f not in files]
    return files, errors


def _seconds(ns: int) -> str:
    return f"{ns / 1e9:.3f} s"


def _row(t: TopicStats, schema: str) -> list[str]:
    rate = t.rate_hz
    return [
        t.topic, schema, str(t.count), "-" if rate is None else f"{rate:.2f}",
        "-" if t.first_ns is None else f"{t.first_ns / 1e9:.3f}",
        "-" if t.last_ns is None else f"{t.last_ns / 1e9:.3f}",
        ",".join(t.compression) or "-", str(t.chunks),
    ]


def _table(rows: list[list[str]]) -> list[str]:
    head = ["topic", "schema", "count", "rate Hz", "first s", "last s", "compression", "chunks"]
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    right = {2, 3, 4, 5, 7}
    return [
        "  " + "  ".join(c.rjust(w) if i in right else c.ljust(w)
                         for i, (c, w) in enumerate(zip(r, widths, strict=True))).rstrip()
        for r in [head, *rows]
    ]


def _checks_line(info: LogInfo) -> str:
    if info.problems:
        n = len(info.problems)
        return f"checks:     FAILED: {n} problem{'s' if n > 1 else ''} (listed on stderr)"
    if info.checked:
        return ("checks:     passed (chunk CRCs, records, message and chunk indexes, "
                "statistics, session)")
    return ("checks:     skipped (--fast); summary CRC, statistics against message indexes and "
            "session metadata passed")


def format_info(info: LogInfo) -> str:
    """The text ``kflog info`` prints for one inspected file."""
    lines = [f"log:        {info.path}"]
    if not info.mcap:
        return "\n".join([*lines, _checks_line(info)])
    lines.append(f"size:       {info.size:,} bytes")
    if info.finalised:
        lines.append("finalised:  yes")
    else:
        lines.append(
            f"finalised:  NO (recording stopped abruptly): {info.message_count} messages "
            f"readable, last {info.bytes_dropped:,} bytes lost; repair with `kflog recover`"
        )
    lines.append(_checks_line(info))
    if info.start_ns is None or info.end_ns is None:
        lines.append("time range: (no messages)")
    else:
        s0, s1 = info.start_ns, info.end_ns
        lines.append(f"time range: {s0} .. {s1} ns ({_seconds(s0)} .. {_seconds(s1)}, "
                     f"duration {_seconds(s1 - s0)})")
    lines.append(f"messages:   {info.message_count:,} in {info.chunk_count:,} chunks "
                 f"({', '.join(info.compression) or 'none'})")
    if info.session is None:
        lines.append("session:    (none)")
    else:
        lines.append("session:")
        lines += [f"  {k}: {v}" for k, v in info.session.model_dump().items()]
    kflog = [t for t in info.topics if t.kflog]
    foreign = [t for t in info.topics if not t.kflog]
    lines.append("topics:")
    rows = [_row(t, f"{t.schema_name} v{t.schema_version}")
            for t in sorted(kflog, key=lambda t: t.topic)]
    rows += [_row(t, f"{t.schema_name or '(no schema)'} [{t.encoding}]") for t in foreign]
    table = _table(rows)
    lines += table[: len(kflog) + 1]
    if foreign:
        lines.append("foreign channels (not decoded by kflog):")
        lines += table[len(kflog) + 1 :]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Inspect every file ``args.logs`` names; print them; 1 if any is bad."""
    files, errors = expand(args.logs)
    infos = [inspect_log(f, check=not args.fast) for f in files]
    if args.json:
        docs = [i.to_json() for i in infos]
        single = len(args.logs) == 1 and len(docs) == 1 and Path(args.logs[0]).is_file()
        print(json.dumps(docs[0] if single else docs, indent=2))
    elif infos:
        print(printable("\n\n".join(format_info(i) for i in infos)))  # names from the files
        if len(infos) > 1:
            bad = sum(not i.ok for i in infos)
            print(f"\n{len(infos)} files: {len(infos) - bad} fine, {bad} corrupt or unreadable")
    for e in errors:
        print(f"kflog info: {printable(str(e))}", file=sys.stderr)
    for i in infos:
        for p in i.problems:
            print(f"kflog info: {printable(p.describe(i.path))}", file=sys.stderr)
        if i.mcap and not i.finalised:
            print(f"kflog info: warning: {i.path} was not finalised (the recording stopped "
                  f"abruptly): {i.message_count} messages readable; `kflog recover` rewrites "
                  "it as a valid log", file=sys.stderr)
    return 1 if errors or any(not i.ok for i in infos) else 0
