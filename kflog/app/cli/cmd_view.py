"""``kflog view``: show logs in Rerun (save an .rrd, serve the web viewer, or spawn one)."""

from __future__ import annotations

import argparse
import sys
import time
import urllib.parse
from pathlib import Path
from typing import TYPE_CHECKING

from kflog.app.cli import _types as ty
from kflog.app.cli._rrd import RrdFile
from kflog.errors import InputError, printable

if TYPE_CHECKING:
    from rerun import RecordingStream

    from replay.view import ViewerServer

EXAMPLE = """\
examples:
  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/
  kflog view demos/close-box-1_expert_s0_d00.mcap --save demo.rrd   # then: rerun demo.rrd
  kflog learn demos/*.mcap --out skill.json
  kflog improve --skill skill.json --perturb paper --method bo-pi2 --seed 0 --out bo.mcap
  kflog improve --skill skill.json --perturb paper --method pi2-es-cov --seed 0 --out pi2.mcap \\
      --json
  kflog view bo.mcap pi2.mcap --save compare.rrd                    # compare the methods

Instead of --save, --web serves the web viewer (on 127.0.0.1; --bind 0.0.0.0 opens it to
the network, with a warning) and --spawn starts the native viewer, e.g.
kflog view bo.mcap pi2.mcap --web.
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
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing .rrd (default: refuse)")
    out.add_argument("--web", action="store_true",
                     help="serve the web viewer (on 127.0.0.1 unless --bind is given)")
    out.add_argument("--spawn", action="store_true", help="spawn the native Rerun viewer")
    p.add_argument("--web-port", type=ty.port, default=9090, help="web viewer port (default 9090)")
    p.add_argument("--grpc-port", type=ty.port, default=9876,
                   help="gRPC (data) port of --web and --spawn (default 9876)")
    p.add_argument("--bind", default="127.0.0.1", metavar="ADDR",
                   help="address the --web and --spawn servers listen on (default 127.0.0.1: "
                        "this machine only; a warning is printed for any other address, the "
                        "servers have no authentication). They are started with the rerun "
                        "binary's --bind, as rerun-sdk's serve_grpc/serve_web_viewer cannot bind")
    p.add_argument(
        "--serve-seconds",
        type=ty.positive_float,
        default=None,
        help="with --web, stop after this many seconds (default: until Ctrl-C)",
    )
    p.set_defaults(func=run)


def _check(args: argparse.Namespace) -> Path | None:
    for log in args.logs:
        if not log.is_file():
            raise InputError(f"log file {log} does not exist (check the path)")
    from kflog._files import check_new, check_outputs

    save = args.save
    if save is None and not (args.web or args.spawn):
        save = Path(args.logs[0].stem + ".rrd")
    if save is not None and save.suffix != ".rrd":
        raise InputError(f"--save needs a .rrd path (got {save})")
    if save is not None:
        check_outputs([("the log", log) for log in args.logs],
                      [("--save" if args.save else "recording (default --save)", save)])
        check_new(save, overwrite=args.overwrite, what="recording")
    return save


def web_address(web_port: int, grpc_uri: str, host: str = "localhost") -> str:
    """The URL that opens the web viewer on ``host`` connected to ``grpc_uri``.

    >>> web_address(9090, "rerun+http://127.0.0.1:9876/proxy")
    'http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy'
    """
    host = f"[{host}]" if ":" in host else host
    return f"http://{host}:{web_port}/?url={urllib.parse.quote(grpc_uri, safe='')}"


def check_bind(bind: str) -> None:
    """Warn (stderr) when ``bind`` is not a loopback address: the servers are then open to
    the network, without authentication."""
    from replay.view import is_loopback

    if not is_loopback(bind):
        print(f"kflog view: warning: --bind {bind} is not a loopback address: the viewer's "
              "servers (no authentication) are reachable from the network", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Log the files to the chosen output."""
    from replay.view import is_loopback, new_stream, serve_web, spawn_viewer

    save = _check(args)
    rec = new_stream()
    server = None
    if save is None:
        check_bind(args.bind)
    rrd = None
    try:
        if save is not None:
            rrd = RrdFile(rec)
        elif args.spawn:
            spawn_viewer(rec, bind=args.bind, port=args.grpc_port)
        else:
            server = serve_web(rec, bind=args.bind, grpc_port=args.grpc_port,
                               web_port=args.web_port)
    except (OSError, RuntimeError) as exc:
        raise InputError(f"cannot start the Rerun viewer on {args.bind} ({exc})") from exc
    try:
        _log_and_serve(args, rec, rrd, save, server, is_loopback(args.bind))
    finally:
        if server is not None:
            server.close()
    return 0


def _log_and_serve(args: argparse.Namespace, rec: RecordingStream, rrd: RrdFile | None,
                   save: Path | None, server: ViewerServer | None, local: bool) -> None:
    from replay.view import log_files

    start = time.perf_counter()
    viewed = log_files(rec, args.logs, progress=lambda s: print(s, file=sys.stderr))
    rec.flush()
    for v in viewed:
        s = v.summary
        shown = ", ".join(f"{n} {k}" for k, n in sorted(s.counts.items()))
        print(f"{v.path}: {s.kind} log shown as '{s.label}': {shown}")
        for f in v.foreign:  # names from the file: escaped
            print(printable(
                f"  not decoded: {f.topic} ({f.schema_name or 'no schema'}, {f.encoding}, "
                f"{f.count} messages)"
            ))
        if s.unreadable_snapshots:
            print(f"  {s.unreadable_snapshots} model snapshots had no readable action emissions")
    print(f"logged in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    if rrd is not None and save is not None:
        rrd.write(save, overwrite=args.overwrite)
        print(f"saved {save}; open it with: rerun {save}")
    elif server is not None:
        host = "localhost" if local else server.host
        print(f"web viewer: {web_address(server.web_port, server.grpc_uri, host)}  "
              "(Ctrl-C to stop)", flush=True)
        _wait(args.serve_seconds)


def _wait(seconds: float | None) -> None:
    deadline = None if seconds is None else time.monotonic() + seconds
    while deadline is None or time.monotonic() < deadline:
        time.sleep(0.2)
