"""``kflog execute``: run a learned skill in simulation and report success."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from kflog.constants import CAMERA_HEIGHT, CAMERA_WIDTH
from kflog.execution import PERTURB_HELP

EXAMPLE = """\
example:
  kflog execute skill.json --task close-box-1 --log exec.mcap
  kflog execute skill.json --perturb paper      # the paper's failure-inducing offsets
  kflog execute skill.json --perturb '3:0,0,0.09' --json   # keyframe 3 (counted from 1)
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``execute`` subcommand."""
    p = sub.add_parser(
        "execute", help="run a skill's generated trajectory in simulation",
        description="Execute the skill's generated keyframe trajectory in the built-in "
        "simulation, log it, assess its sub-goals and report the physical success test.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("skill", type=Path, help="skill file (.json) from kflog learn")
    p.add_argument("--task", default=None, help="task (default: the skill's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--perturb", default="none", help=PERTURB_HELP + " (default: none)")
    p.add_argument("--log", type=Path, default=None, help="execution log to write (.mcap)")
    p.add_argument("--width", type=int, default=CAMERA_WIDTH,
                   help=f"camera width in pixels (default {CAMERA_WIDTH})")
    p.add_argument("--height", type=int, default=CAMERA_HEIGHT,
                   help=f"camera height in pixels (default {CAMERA_HEIGHT})")
    p.add_argument("--json", action="store_true",
                   help="print the result as one JSON object (task_success, progress, pairs, "
                        "return, keyframes), named as kflog improve --json's initial fields")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute and print the report; exit 0 on success, 3 when the task failed."""
    from kflog.execute import execute_skill, format_result
    from kflog.execution import parse_perturbations
    from kflog.sim.teachers import PAPER_PERTURBATIONS
    from kflog.skill import load_skill

    skill = load_skill(args.skill)
    task = args.task or skill.task
    paper = dict(PAPER_PERTURBATIONS.get(task, []))
    result = execute_skill(skill, task=task, seed=args.seed, width=args.width,
                           height=args.height, perturbations=parse_perturbations(
                               args.perturb, paper), log_path=args.log)
    print(json.dumps(result.to_json()) if args.json else format_result(result))
    return 0 if result.success else 3
