"""``kflog execute``: run a learned skill in simulation and report success."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from kflog.app.cli import _types as ty
from kflog.app.cli._camera import add_camera_noise_argument
from kflog.app.cli._grammar import EXIT_CODES, add_json, add_out, add_overwrite
from kflog.app.cli._live import add_live_argument, live_file, live_session
from kflog.constants import CAMERA_HEIGHT, CAMERA_WIDTH, DEFAULT_PERTURB, PERTURB_HELP
from kflog.errors import InputError

EXAMPLE = """\
examples:
  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/
  kflog learn demos/*.mcap --out skill.json
  kflog execute skill.json --out exec.mcap      # on the skill's task (close-box-1)
  kflog execute skill.json --perturb paper || echo "exit $?: the perturbed skill fails"
  kflog execute skill.json --perturb '3:0,0,0.09' --json   # keyframe 3 (counted from 1)
  kflog execute skill.json --perturb random --seed 1 || true  # paper magnitudes, random directions

""" + EXIT_CODES + "\n"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``execute`` subcommand."""
    p = sub.add_parser(
        "execute", help="run a skill's generated trajectory in simulation",
        description="Execute the skill's generated keyframe trajectory in the built-in "
        "simulation, log it, assess its sub-goals and report the physical success test.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("skill", type=Path, metavar="SKILL", help="skill file (.json) from kflog learn")
    p.add_argument("--task", default=None, help="task (default: the skill's)")
    p.add_argument("--seed", type=ty.seed, default=0, help="seed of the start state (default 0)")
    p.add_argument("--perturb", default=DEFAULT_PERTURB,
                   help=PERTURB_HELP + f" (default: {DEFAULT_PERTURB})")
    add_out(p, help="execution log to write (.mcap)", metavar="LOG", aliases=("--log",))
    add_overwrite(p)
    p.add_argument("--width", type=ty.int_in(1, ty.MAX_CAMERA_PX), default=CAMERA_WIDTH,
                   help=f"camera width in pixels (default {CAMERA_WIDTH})")
    p.add_argument("--height", type=ty.int_in(1, ty.MAX_CAMERA_PX), default=CAMERA_HEIGHT,
                   help=f"camera height in pixels (default {CAMERA_HEIGHT})")
    add_camera_noise_argument(p)
    add_json(p, "the result (task_success, progress, pairs, return, keyframes; named as "
                "kflog improve --json's initial fields)")
    add_live_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute and print the report; exit 0 on success, 3 when the task failed."""
    from kflog._files import check_outputs
    from kflog.execution.execute import execute_skill, format_result
    from kflog.execution.perturbation import resolve
    from kflog.skill import load_skill

    check_outputs([("the skill file", args.skill)],
                  [("--out", args.out), ("--live", live_file(args))])
    skill = load_skill(args.skill)
    task = args.task or skill.task
    offsets, drawn = resolve(args.perturb, task, skill, args.seed, width=args.width,
                             height=args.height, noise_std=args.camera_noise)
    if args.live is not None and args.out is None:
        raise InputError("--live streams the log as it is written: give --out LOG.mcap")
    with live_session(args):  # --live streams the --out log as it is written
        result = execute_skill(skill, task=task, seed=args.seed, width=args.width,
                               height=args.height, perturbations=offsets, log_path=args.out,
                               overwrite=args.overwrite, noise_std=args.camera_noise)
    if args.json:
        out = result.to_json()
        if drawn is not None:
            out["perturbation"] = drawn.to_json()
        print(json.dumps(out))
    else:
        if drawn is not None:
            print(drawn.describe())
        print(format_result(result))
    return 0 if result.task_success else 3
