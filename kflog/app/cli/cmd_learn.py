"""``kflog learn``: learn a skill offline from demonstration logs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from kflog.app.cli import _types as ty
from kflog.errors import InputError, OutputError

if TYPE_CHECKING:
    from collections.abc import Sequence

    from kflog.skill import Skill
    from kflog.skill.demos import Demonstration
    from kflog.skill.learn import LearnSummary

EXAMPLE = """\
examples:
  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/
  kflog learn demos/*.mcap --out skill.json            # also writes skill.learn.mcap
  kflog learn demos/*.mcap --out skill4.json --goal-states 4 --learn-log learn4.mcap
  kflog learn demos/*.mcap --out kept.json --keep-flagged --json   # one JSON object

A demonstration that ends where most do not, or whose likelihood is an outlier, is
flagged, named and dropped (the skill is refitted on the rest when at least 2 remain);
--keep-flagged keeps it in the fit (docs/algorithms.md §11).
"""


def _goal_states(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        value = int(text)
    except ValueError:
        msg = f"--goal-states takes an integer or 'auto' (got {text!r})"
        raise argparse.ArgumentTypeError(msg) from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"--goal-states must be >= 1 (got {value})")
    return value


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``learn`` subcommand."""
    p = sub.add_parser(
        "learn", help="learn a skill (goal features + DBN) from demonstration logs",
        description="Learn goal features and the two-chain DBN from keyframe demonstration "
        "logs; write the skill file and a learn log (per-demo Viterbi estimates, model "
        "snapshot).", epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("logs", nargs="+", type=Path, help="demonstration logs (.mcap)")
    p.add_argument("--out", type=Path, required=True, help="skill file to write (.json)")
    p.add_argument("--goal-states", type=_goal_states, default="auto",
                   help="number of goal states l_G, or 'auto' (BIC; default)")
    p.add_argument("--learn-log", type=Path, default=None,
                   help="learn log to write (default: next to --out, <name>.learn.mcap)")
    p.add_argument("--seed", type=ty.seed, default=0, help="random seed (default 0)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing skill file or learn log (default: refuse)")
    p.add_argument("--keep-flagged", action="store_true",
                   help="keep flagged demonstrations in the fit (default: drop them)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (flagged_demos, states, output paths)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Learn and save the skill."""
    from kflog._files import STAGED_SUFFIX, check_new, check_outputs
    from kflog.skill.demos import read_demonstrations
    from kflog.skill.learn import format_summary, learn_skill

    if args.out.suffix != ".json":
        raise InputError(f"--out must be a .json skill file (got {args.out})")
    ty.unique_paths(args.logs, "demonstration logs")
    learn_log = args.learn_log or args.out.with_suffix(".learn.mcap")
    check_outputs([("the demonstration log", p) for p in args.logs],
                  [("--out", args.out), ("--learn-log", learn_log)],
                  temporaries=(".partial", STAGED_SUFFIX, STAGED_SUFFIX + ".partial"))
    check_new(args.out, overwrite=args.overwrite, what="skill file")  # before learning
    check_new(learn_log, overwrite=args.overwrite, what="log")
    demos = read_demonstrations(args.logs)
    skill, summary = learn_skill(demos, n_goal_states=args.goal_states, random_state=args.seed,
                                 keep_flagged=args.keep_flagged)
    save_both(args.out, learn_log, skill, demos, summary, overwrite=args.overwrite)
    if args.json:
        print(json.dumps(learn_report(skill, summary, args.out, learn_log)))
        return 0
    print(f"learned {skill.task} from {len(skill.demos)} of {len(demos)} demonstrations")
    print(format_summary(summary))
    print(f"skill: {args.out}\nlearn log: {learn_log}")
    return 0


def save_both(out: Path, learn_log: Path, skill: Skill, demos: Sequence[Demonstration],
              summary: LearnSummary, *, overwrite: bool = False) -> None:
    """Write the learn log, then the skill file; publish the log only once both are written.

    The learn log is written as ``NAME.part`` first, so a write that fails (a full disk)
    leaves neither a new skill file without its log nor a log without its skill, and
    any earlier files under both names as they were.
    """
    from kflog._files import output_error, publish, staged_path
    from kflog.skill import save_skill
    from kflog.skill.learn import write_learn_log

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise output_error(out, exc, what="skill file") from exc
    staged = staged_path(learn_log)
    try:
        write_learn_log(staged, skill, demos, summary, overwrite=overwrite)
    except OutputError as exc:  # named by its final name, not NAME.part
        raise OutputError(learn_log, exc.what, exc.reason) from exc
    try:
        save_skill(out, skill, overwrite=overwrite)
    except BaseException:
        staged.unlink(missing_ok=True)  # written just now
        raise
    publish(staged, learn_log, overwrite=overwrite, what="log")


def learn_report(skill: Skill, summary: LearnSummary, out: Path, learn_log: Path) -> dict:
    """The ``--json`` object: counts, states, flagged demonstrations, output paths."""
    return {
        "task": skill.task,
        "n_demos": summary.n_demos,
        "n_used": len(skill.demos),
        "used": [d.file for d in skill.demos],
        "n_action_states": summary.n_action_states,
        "n_goal_states": summary.n_goal_states,
        "final_goal_states": list(summary.final_goal_states),
        "trajectory_goal_states": [int(g) for g in summary.trajectory_goal_states],
        "log_likelihood": summary.log_likelihood,
        "flagged_demos": [f.model_dump() for f in summary.flagged],
        "skill": str(out),
        "learn_log": str(learn_log),
    }
