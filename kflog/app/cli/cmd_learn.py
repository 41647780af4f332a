"""``kflog learn``: learn a skill offline from demonstration logs."""

from __future__ import annotations

import argparse
from pathlib import Path

from kflog.errors import InputError

EXAMPLE = """\
example:
  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/
  kflog learn demos/*.mcap --out skill.json
  kflog learn demos/*.mcap --out skill.json --goal-states 4 --learn-log learn.mcap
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
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Learn and save the skill."""
    from kflog.demos import read_demonstrations
    from kflog.learn import format_summary, learn_skill, write_learn_log
    from kflog.skill import save_skill

    if args.out.suffix != ".json":
        raise InputError(f"--out must be a .json skill file (got {args.out})")
    demos = read_demonstrations(args.logs)
    skill, summary = learn_skill(demos, n_goal_states=args.goal_states, random_state=args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_skill(args.out, skill)
    learn_log = args.learn_log or args.out.with_suffix(".learn.mcap")
    write_learn_log(learn_log, skill, demos, summary)
    print(f"learned {skill.task} from {len(demos)} demonstrations")
    print(format_summary(summary))
    print(f"skill: {args.out}\nlearn log: {learn_log}")
    return 0
