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
  kflog replay bo.mcap --in-sim --all --check --json    # every execution of the repair

Episode 0 is the perturbed skill's first execution; the search's episodes are 1, 2, ...
Rollouts within an episode are numbered from 0, and the episode's mean-skill execution
has rollout K (the rollouts per episode), as the improve log numbers them. A repair log's
executions are re-executed with the reset seeds, windows and commanded poses it records,
so in snapshot mode the replay equals the log (same path, same return).

exit codes: 0 the replay matches (or no --check), 1 error, 2 usage, 3 --check found a
difference (success, progress beyond 0.005 or return beyond 1e-6).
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
                   help="repair log: episode of the execution to replay")
    p.add_argument("--rollout", type=ty.nonneg_int, default=None,
                   help="repair log: rollout index within --episode (K: its mean execution)")
    p.add_argument("--all", action="store_true",
                   help="repair log: replay every rollout and mean execution (the default "
                        "for a repair log without --episode/--rollout)")
    p.add_argument("--json", action="store_true",
                   help="repair log: print one JSON object with a 'rollouts' list")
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
        help=f"exit with code {EXIT_MISMATCH} if the outcome differs from the log (repair "
        "logs: success, progress beyond 0.005 or return beyond 1e-6)",
    )
    add_live_argument(p)
    p.set_defaults(func=run)


def _segment(args: argparse.Namespace):  # -> replay.reexecute.Segment
    """The demonstration of a demonstration log, to re-execute."""
    from kflog.log import LogReader, RecoveredLogWarning
    from replay.reexecute import demonstration_segment

    if not args.log.is_file():
        raise InputError(f"log file {args.log} does not exist (check the path)")
    if args.episode is not None or args.rollout is not None:
        raise InputError(f"{args.log}: --episode and --rollout select an execution of a repair "
                         "log (kflog improve --out); this log's keyframes replay as a whole")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecoveredLogWarning)
        reader = LogReader(args.log)
    seg = demonstration_segment(reader)
    if args.seed is not None:
        from dataclasses import replace

        seg = replace(seg, seed=args.seed)
    return seg


def _is_repair_log(path: Path) -> bool:
    from kflog.log import LogReader, RecoveredLogWarning

    if not path.is_file():
        raise InputError(f"log file {path} does not exist (check the path)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecoveredLogWarning)
        session = LogReader(path).session
    return session is not None and session.kind == "improve"


def run(args: argparse.Namespace) -> int:
    """Re-execute and print the report."""
    from kflog._files import check_new, check_outputs
    from replay.reexecute import reexecute

    check_outputs([("the log", args.log)], [("--save", args.save), ("--live", live_file(args))])
    if _is_repair_log(args.log):
        return _run_repair(args)
    if args.all or args.json:
        raise InputError(f"{args.log}: --all and --json apply to repair logs (kflog improve "
                         "--out); a demonstration log replays its keyframes")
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
        _save(args, report.messages())
    if args.check and report.outcome_matches is False:
        return EXIT_MISMATCH
    return 0


def _run_repair(args: argparse.Namespace) -> int:
    """Replay executions of a repair log exactly (replay.repair_replay)."""
    import json
    import sys

    from kflog._files import check_new
    from kflog.log import LogReader, RecoveredLogWarning
    from replay.repair_replay import replay_repair

    if (args.episode is None) != (args.rollout is None):
        raise InputError("give both --episode and --rollout to replay one execution (or "
                         "neither, or --all)")
    if args.all and args.episode is not None:
        raise InputError("--all replays every execution: leave out --episode/--rollout")
    if args.seed is not None:
        raise InputError("--seed does not apply to a repair log: its resets' seeds are in it")
    if args.live is not None:
        raise InputError("--live does not apply to a repair log's replay yet; use --save")
    if args.save is not None:
        check_new(args.save, overwrite=args.overwrite, what="recording")
    select = None if args.episode is None else [(args.episode, args.rollout)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecoveredLogWarning)
        reader = LogReader(args.log)
    print(f"re-executing {'every execution' if select is None else 'one execution'} of "
          f"{args.log} in the simulation ...", file=sys.stderr, flush=True)
    checks = replay_repair(reader, select=select,
                           progress=None if args.json else print)
    ok = all(c.matches for c in checks)
    if args.json:
        print(json.dumps({"log": str(args.log), "matches": ok,
                          "rollouts": [c.to_json() for c in checks]}))
    else:
        worst = max((c.max_deviation_mm for c in checks), default=0.0)
        print(f"{len(checks)} executions replayed: {sum(c.matches for c in checks)} match the "
              f"log, largest path deviation {worst:.4f} mm")
    if args.save is not None:
        _save(args, _replayed_messages(checks))
    return EXIT_MISMATCH if args.check and not ok else 0


def _replayed_messages(checks) -> list:
    """The replayed end-effector paths of repair executions, one after the other (10 Hz)."""
    from kflog.constants import STREAM_PERIOD_NS, Topic
    from schemas import EndEffectorPose, Pose

    msgs, t = [], 0
    for c in checks:
        for p in c.replayed_ee:
            t += STREAM_PERIOD_NS
            msgs.append((Topic.EE_POSE, t, EndEffectorPose(pose=Pose.from_array(p))))
    return msgs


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


def _save(args: argparse.Namespace, messages) -> None:
    """Save the log and the re-execution (``(topic, time, message)`` triples) to --save."""
    from kflog.app.cli._rrd import RrdFile
    from replay.blueprint import build_blueprint
    from replay.log_to_rerun import log_session
    from replay.view import log_files, new_stream

    rec = new_stream()
    rrd = RrdFile(rec)  # written at the end, atomically
    viewed = log_files(rec, [args.log])
    replayed = log_session(rec, messages, run="replayed", label="replayed")
    rec.send_blueprint(build_blueprint([viewed[0].summary, replayed]))
    rrd.write(args.save, overwrite=args.overwrite)
    print(
        f"saved {args.save}: the log as '{viewed[0].summary.label}', the re-execution as 'replayed'"
    )
