"""``kflog view``: show logs in Rerun (save an .rrd, serve the web viewer, or spawn one)."""

from __future__ import annotations

import argparse
import sys
import time
import urllib.parse
from pathlib import Path

from kflog.errors import InputError

EXAMPLE = """examples:
  kflog view demos/demo_000.mcap --save demo.rrd
  kflog view runs/bo_pi2.mcap runs/pi2_es_cov.mcap --web      # compare the methods
  kflog view runs/bo_pi2.mcap --spawn
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``view`` subcommand."""
    p = subparsers.add_parser(
        "view",
        help="inspect logs in Rerun (3D scene, returns, beliefs, events)",
        description="Log one or more kflog logs (or foreign MCAP files) to Rerun. Several "
        "logs with rollouts are laid out as a comparison of their methods.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("logs", nargs="+", type=Path, metavar="LOG", help="MCAP log file(s)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--save", type=Path, metavar="OUT.rrd", help="write a Rerun .rrd file")
    out.add_argument("--web", action="store_true", help="serve the web viewer on localhost")
    out.add_argument("--spawn", action="store_true", help="spawn the native Rerun viewer")
    p.add_argument("--web-port", type=int, default=9090, help="web viewer port (default 9090)")
    p.add_argument("--grpc-port", type=int, default=9876, help="gRPC port for --web")
    p.add_argument(
        "--serve-seconds",
        type=float,
        default=None,
        help="with --web, stop after this many seconds (default: until Ctrl-C)",
    )
    p.set_defaults(func=run)


def _check(args: argparse.Namespace) -> Path | None:
    for log in args.logs:
        if not log.is_file():
            raise InputError(f"log file {log} does not exist (check the path)")
    if args.save is None and not (args.web or args.spawn):
        return Path(args.logs[0].stem + ".rrd")
    if args.save is not None and args.save.suffix != ".rrd":
        raise InputError(f"--save needs a .rrd path (got {args.save})")
    return args.save


def web_address(web_port: int, grpc_uri: str) -> str:
    """The URL that opens the local web viewer connected to ``grpc_uri``.

    >>> web_address(9090, "rerun+http://127.0.0.1:9876/proxy")
    'http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy'
    """
    return f"http://localhost:{web_port}/?url={urllib.parse.quote(grpc_uri, safe='')}"


def run(args: argparse.Namespace) -> int:
    """Log the files to the chosen output."""
    import rerun as rr

    from replay.view import log_files, new_stream

    save = _check(args)
    rec = new_stream()
    uri = None
    if save is not None:
        rec.save(save)
    elif args.spawn:
        rec.spawn()
    else:
        uri = rec.serve_grpc(grpc_port=args.grpc_port)
    start = time.perf_counter()
    viewed = log_files(rec, args.logs, progress=lambda s: print(s, file=sys.stderr))
    rec.flush()
    for v in viewed:
        s = v.summary
        shown = ", ".join(f"{n} {k}" for k, n in sorted(s.counts.items()))
        print(f"{v.path}: {s.kind} log shown as '{s.label}': {shown}")
        for f in v.foreign:
            print(
                f"  not decoded: {f.topic} ({f.schema_name or 'no schema'}, {f.encoding}, "
                f"{f.count} messages)"
            )
        if s.unreadable_snapshots:
            print(f"  {s.unreadable_snapshots} model snapshots had no readable action emissions")
    print(f"logged in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    if save is not None:
        rec.disconnect()
        print(f"saved {save}; open it with: rerun {save}")
    elif uri is not None:
        rr.serve_web_viewer(web_port=args.web_port, open_browser=False, connect_to=uri)
        print(f"web viewer: {web_address(args.web_port, uri)}  (Ctrl-C to stop)", flush=True)
        _wait(args.serve_seconds)
    return 0


def _wait(seconds: float | None) -> None:
    deadline = None if seconds is None else time.monotonic() + seconds
    while deadline is None or time.monotonic() < deadline:
        time.sleep(0.2)
