"""``kflog replay``: re-execute a recorded demonstration or rollout in the simulation."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

from kflog.app.cli import _types as ty
from kflog.app.cli._live import add_live_argument, live_file
from kflog.errors import InputError

EXAMPLE = """\
examples:
  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/
  kflog replay demos/close-box-1_expert_s0_d00.mcap --in-sim --check   # exit 3 if it differs
  kflog learn demos/*.mcap --out skill.json
  kflog improve --skill skill.json --perturb paper --method bo-pi2 --seed 0 --out bo.mcap
  kflog replay bo.mcap --in-sim --episode 1 --rollout 0 --save replay.rrd   # a rollout

Episodes are numbered from 1 and rollouts within an episode from 0, as the improve
log numbers them.
"""

#: Exit code of ``--check`` when the replayed outcome differs from the logged one.
EXIT_MISMATCH = 3


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``replay`` subcommand."""
    p = subparsers.add_parser(
        "replay",
        help="re-execute a logged demonstration or rollout in the simulation and compare",
        description="Re-execute a demonstration's keyframes (or, with --episode/--rollout, a "
        "rollout's commanded poses) in the simulation of the log's task, and report the "
        "end-effector deviation from the log and whether the outcome (the simulator's "
        "success test) matches the logged ground truth.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", type=Path, metavar="LOG", help="demonstration or improve log")
    p.add_argument(
        "--in-sim",
        action="store_true",
        required=True,
        help="re-execute in the built-in simulation (the only target so far)",
    )
    p.add_argument("--episode", type=ty.nonneg_int, default=None,
                   help="episode of the rollout to replay")
    p.add_argument("--rollout", type=ty.nonneg_int, default=None,
                   help="rollout index within --episode")
    p.add_argument("--seed", type=ty.seed, default=None, help="override the session's seed")
    p.add_argument(
        "--save",
        type=Path,
        default=None,
        metavar="OUT.rrd",
        help="also save the logged and the replayed paths to a Rerun .rrd",
    )
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing --save file (default: refuse)")
    p.add_argument(
        "--check",
        action="store_true",
        help=f"exit with code {EXIT_MISMATCH} if the outcome differs from the log",
    )
    add_live_argument(p)
    p.set_defaults(func=run)


def _segment(args: argparse.Namespace):  # -> replay.reexecute.Segment
    from kflog.log import LogReader, RecoveredLogWarning
    from replay.reexecute import demonstration_segment, rollout_segment

    if not args.log.is_file():
        raise InputError(f"log file {args.log} does not exist (check the path)")
    if (args.episode is None) != (args.rollout is None):
        raise InputError("give both --episode and --rollout to replay a rollout (or neither)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecoveredLogWarning)
        reader = LogReader(args.log)
    if args.episode is None:
        seg = demonstration_segment(reader)
    else:
        seg = rollout_segment(reader, args.episode, args.rollout)
    if args.seed is not None:
        from dataclasses import replace

        seg = replace(seg, seed=args.seed)
    return seg


def run(args: argparse.Namespace) -> int:
    """Re-execute and print the report."""
    from kflog._files import check_new, check_outputs
    from replay.reexecute import reexecute

    check_outputs([("the log", args.log)], [("--save", args.save), ("--live", live_file(args))])
    seg = _segment(args)
    if args.save is not None:  # before the re-execution, not after it
        check_new(args.save, overwrite=args.overwrite, what="recording")
    live = _live_start(args) if args.live is not None else None
    print(f"re-executing {seg.source} of {args.log} in the simulation ...", flush=True)
    report = reexecute(seg)
    if live is not None:
        _live_end(args, live, report)
    print(report.format())
    if args.save is not None:
        _save(args, report)
    if args.check and report.outcome_matches is False:
        return EXIT_MISMATCH
    return 0


def _live_start(args: argparse.Namespace):  # -> (LiveTarget, RunSummary)
    """--live: the log is shown at once; the re-execution joins it when it ends."""
    import sys

    from replay.live import SERVE, open_target
    from replay.view import log_files

    opened = open_target(args.live)
    where = f"web viewer at {opened.url}" if opened.kind == SERVE else opened.url or opened.kind
    print(f"live: {where}", file=sys.stderr, flush=True)
    viewed = log_files(opened.rec, [args.log])
    return opened, viewed[0].summary


def _live_end(args: argparse.Namespace, live, report) -> None:
    from kflog.app.cli._live import _linger
    from replay.blueprint import build_blueprint
    from replay.live import SERVE
    from replay.log_to_rerun import log_session

    opened, summary = live
    replayed = log_session(opened.rec, report.messages(), run="replayed", label="replayed")
    opened.rec.send_blueprint(build_blueprint([summary, replayed]))
    opened.rec.flush(timeout_sec=5.0)
    if opened.kind == SERVE:
        _linger(args.live_linger, opened.url)
    opened.close()


def _save(args: argparse.Namespace, report) -> None:
    from kflog.app.cli._rrd import RrdFile
    from replay.blueprint import build_blueprint
    from replay.log_to_rerun import log_session
    from replay.view import log_files, new_stream

    rec = new_stream()
    rrd = RrdFile(rec)  # written at the end, atomically
    viewed = log_files(rec, [args.log])
    replayed = log_session(rec, report.messages(), run="replayed", label="replayed")
    rec.send_blueprint(build_blueprint([viewed[0].summary, replayed]))
    rrd.write(args.save, overwrite=args.overwrite)
    print(
        f"saved {args.save}: the log as '{viewed[0].summary.label}', the re-execution as 'replayed'"
    )
