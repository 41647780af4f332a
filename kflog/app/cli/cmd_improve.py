"""``kflog improve``: repair a skill in simulation with BO-PI2, PI2-ES-Cov, CMA-ES or random
search, logging everything."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from kflog.app.cli import _types as ty
from kflog.app.cli._camera import add_camera_noise_argument
from kflog.app.cli._grammar import (
    EXIT_CODES,
    add_alias,
    add_json,
    add_out,
    add_overwrite,
    add_quiet,
)
from kflog.app.cli._live import add_live_argument, live_file, live_session
from kflog.constants import (
    CAMERA_HEIGHT,
    CAMERA_WIDTH,
    DEFAULT_PERTURB,
    PERTURB_HELP,
    RESET_MODES,
)
from kflog.errors import InputError
from learners.policy_search import defaults as _DEFAULTS
from learners.policy_search.defaults import DEFAULT_RULES, RULE_NAMES
from learners.policy_search.methods import DEFAULT_METHOD, SETTINGS, library_defaults
from learners.policy_search.methods import METHODS as PRESETS

METHODS = tuple(PRESETS)


def _tuned(name: str, methods: list[str] | None = None) -> str:
    """The default of one setting per method (its preset's), as help text."""
    library = library_defaults()
    vals = [(m, PRESETS[m].settings.get(name, library[name])) for m in (methods or METHODS)
            if PRESETS[m].has_setting(name)]
    if len(vals) == 1:
        return str(vals[0][1])
    return " and ".join(f"{v} for {m}" for m, v in vals)


def setting_item(text: str) -> tuple[str, float]:
    """``--set NAME=VALUE`` -> (name, number), NAME one of ``learners.policy_search.SETTINGS``."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or name not in SETTINGS:
        raise argparse.ArgumentTypeError(
            f"expected NAME=VALUE with NAME one of {', '.join(SETTINGS)} (got {text!r})")
    try:
        number = (int if SETTINGS[name] is int else float)(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r} is not a number (in {text!r})") from None
    return name, number


EXAMPLE = """\
examples:
  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/
  kflog learn demos/*.mcap --out skill.json
  kflog improve skill.json --perturb paper --method bo-pi2 --seed 0 --out bo.mcap
  kflog improve skill.json --perturb paper --method pi2-es-cov --seed 0 --out pi2.mcap --json
  kflog improve skill.json --perturb '4:0,0,0.06' --max-episodes 0 --out check.mcap

The task is the skill's. On a robot, add --robot MODULE:CLASS (your class implementing
kflog.robot.ResettableRobot, built as CLASS(task=TASK)); its rollouts reach their window
by --reset replay.

""" + EXIT_CODES + ".\nkflog improve exits 0 whether or not the repair succeeded (the " \
    "report and --json say which).\n"


def method_name(text: str) -> str:
    """A policy-search method name, a key of ``learners.policy_search.METHODS`` ('bo_pi2' is
    read as 'bo-pi2')."""
    name = text.strip().lower().replace("_", "-")
    if name not in METHODS:
        raise argparse.ArgumentTypeError(f"must be one of {', '.join(METHODS)} (got {text!r})")
    return name


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``improve`` subcommand."""
    p = subparsers.add_parser(
        "improve",
        help="repair a (perturbed) skill by policy search, in simulation or on a robot",
        description=(
            "Perturb a learned skill, find its failed sub-goals (paper Alg. 1) and repair "
            "them with BO-PI2 or PI2-ES-Cov (or the baselines CMA-ES and random search), "
            "in the built-in simulation or on a robot "
            "(--robot), logging every rollout, reward, belief, update, failure, episode "
            "summary and model snapshot to an MCAP file."
        ),
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("skill", type=Path, nargs="?", metavar="SKILL",
                   help="skill file (JSON) from kflog learn")
    add_alias(p, "--skill", new="the positional SKILL", dest="skill_option")
    p.add_argument("--task", default=None,
                   help="the task (default: the skill's); another task than the skill's is "
                        "refused, as by kflog execute")
    p.add_argument("--perturb", default=DEFAULT_PERTURB,
                   help=PERTURB_HELP + f" (default: {DEFAULT_PERTURB}; 'paper' to try the "
                                       "paper's failure-inducing offsets)")
    p.add_argument("--method", type=method_name, choices=METHODS, default=DEFAULT_METHOD,
                   help="policy search method, a preset of learners.policy_search.METHODS "
                        f"(its sampler and settings) (default {DEFAULT_METHOD})")
    p.add_argument("--rules", choices=RULE_NAMES, default=DEFAULT_RULES,
                   help="the loop's rules: 'kflog' (upstream states, flat-episode holding, "
                        "widening, leaving a flat sub-goal, the goal-return stop), 'paper' "
                        "(s <-> e switching only, exploration from the demonstrations' "
                        "spread) or 'lean' (kflog's, and a rollout that meets the sub-goal "
                        "ends its episode); docs/algorithms.md §9 "
                        f"(default {DEFAULT_RULES})")
    p.add_argument("--reset", choices=RESET_MODES, default=None,
                   help="how a rollout reaches the start of its window: 'snapshot' restores "
                        "the simulator state saved during the mean execution; 'replay' resets "
                        "the scene and re-executes the mean skill up to it, as a real robot "
                        "must (default: snapshot in simulation, replay with --robot)")
    p.add_argument("--robot", default=None, metavar="MODULE:CLASS",
                   help="run on this robot instead of the built-in simulation: a class "
                        "implementing kflog.robot.ResettableRobot, built as CLASS(task=TASK) "
                        "(--width and --height are the simulation's and do not apply)")
    p.add_argument("--seed", type=ty.seed, default=0, help="seed of the environment and sampler "
                   "(default 0)")
    add_out(p, help="MCAP log to write", metavar="LOG", required=True)
    add_overwrite(p)
    p.add_argument("--rollouts", type=ty.int_in(1, 1000), default=None,
                   help=f"rollouts per episode K (default {_DEFAULTS.ROLLOUTS_PER_EPISODE})")
    p.add_argument("--max-episodes", type=ty.int_in(0, 10_000), default=None,
                   help=f"episode budget per sub-goal (default {_DEFAULTS.MAX_EPISODES}; 0 "
                        "only executes and assesses the perturbed skill)")
    p.add_argument("--position-std", type=ty.float_in(1e-4, 1.0), default=None,
                   metavar="M",
                   help="initial exploration std of the positions, m (default: the method's "
                        f"tuned value, {_tuned('position_std')}; docs/results/tuning.md)")
    p.add_argument("--h", type=ty.float_in(1e-3, 1e3), default=None, metavar="H",
                   help="PI2 weight temperature h (default: the method's tuned value, "
                        f"{_tuned('h')})")
    p.add_argument("--candidates", type=ty.int_in(1, ty.MAX_COUNT), default=None,
                   help=f"BO-PI2 UCB candidates N (default {_tuned('candidates', ['bo-pi2'])})")
    p.add_argument("--alpha", type=ty.nonneg_float, default=None,
                   help=f"BO-PI2 UCB weight (default {_tuned('alpha', ['bo-pi2'])})")
    p.add_argument("--set", dest="settings", action="append", default=[], type=setting_item,
                   metavar="NAME=VALUE",
                   help="override one setting of the method's preset (repeatable; NAME one "
                        f"of {', '.join(SETTINGS)}); the flags above do the same")
    p.add_argument("--width", type=ty.int_in(1, ty.MAX_CAMERA_PX), default=CAMERA_WIDTH,
                   help=f"camera width in pixels (default {CAMERA_WIDTH})")
    p.add_argument("--height", type=ty.int_in(1, ty.MAX_CAMERA_PX), default=CAMERA_HEIGHT,
                   help=f"camera height in pixels (default {CAMERA_HEIGHT})")
    add_camera_noise_argument(p)
    add_json(p)
    add_quiet(p)
    p.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)
    add_live_argument(p)
    p.set_defaults(func=run)


def overrides(args: argparse.Namespace) -> dict[str, float]:
    """The settings the command line gives over the method's preset (``--set``, then the
    flags); the preset itself is applied by :func:`kflog.repair.improve`, as from Python."""
    out: dict[str, float] = {}
    for name, value in args.settings:
        if name in out:
            raise InputError(f"--set gives {name} twice")
        out[name] = value
    flags = {"position_std": args.position_std, "h": args.h,
             "rollouts_per_episode": args.rollouts, "candidates": args.candidates,
             "alpha": args.alpha}
    out.update({k: v for k, v in flags.items() if v is not None})
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``kflog improve``."""
    from kflog._files import check_outputs
    from kflog.execution.perturbation import resolve
    from kflog.repair.session import improve
    from kflog.sim.camera import CameraConfig
    from kflog.sim.tasks import TASKS
    from kflog.skill import load_skill

    args.skill = args.skill or getattr(args, "skill_option", None)
    if args.skill is None:
        raise InputError("give the skill file to repair: kflog improve SKILL --out LOG.mcap")
    check_outputs([("the skill file", args.skill)],
                  [("--out", args.out), ("--live", live_file(args))])
    skill = load_skill(args.skill)  # once: the task check, random draws and the repair
    if args.task is not None and args.task != skill.task:
        raise InputError(f"{args.skill}: the skill was learned for {skill.task!r}, not "
                         f"{args.task!r} (leave out --task to use the skill's)")
    args.task = skill.task
    if args.robot is None and args.task not in TASKS:
        raise InputError(f"{args.skill}: the skill's task {args.task!r} is not a simulation "
                         f"task ({', '.join(TASKS)}); to repair on your own robot give "
                         "--robot MODULE:CLASS")
    perturbations, drawn = resolve(args.perturb, args.task, skill, args.seed, width=args.width,
                                   height=args.height, robot=args.robot is not None,
                                   noise_std=args.camera_noise)
    if drawn is not None:
        print(drawn.describe(), file=sys.stderr)
    reset = args.reset or ("replay" if args.robot is not None else RESET_MODES[0])
    settings = overrides(args)
    if args.live is not None and args.out is None:
        raise InputError("--live streams the log as it is written: give --out LOG.mcap")
    robot = None
    if args.robot is not None:
        from kflog.robot import load_robot

        robot = load_robot(args.robot, args.task)  # improve() refuses snapshot resets
        # on a robot that cannot snapshot before it writes anything; closed below
    try:
        with live_session(args, label=args.method):  # the run label of `kflog view`
            result = improve(skill, args.task, perturbations, args.method, args.seed,
                             out=args.out,
                             camera=CameraConfig(width=args.width, height=args.height,
                                                 noise_std=args.camera_noise),
                             settings=settings, rules=args.rules,
                             max_episodes=args.max_episodes,
                             show_progress=not args.quiet,
                             reset=reset, robot=robot, overwrite=args.overwrite)
    finally:
        close = getattr(robot, "close", None)
        if callable(close):
            close()
    if args.json:
        out = result.to_json()
        if drawn is not None:
            out["perturbation"] = drawn.to_json()
        print(json.dumps(out))
    else:
        verdict = "repaired" if result.assessed_success else "NOT repaired"
        if result.episodes == 0 and not result.initial_pairs:
            verdict = "nothing to repair (no failed sub-goal; --perturb paper tries the " \
                      "paper's failure-inducing offsets), 0 episodes"
            print(f"{args.method} on {args.task} (seed {args.seed}): {verdict}; task success "
                  f"(ground truth) {result.task_success}; log {args.out}")
            return 0
        print(f"{args.method} ({args.rules} rules, {reset} resets) on {args.task} "
              f"(seed {args.seed}): "
              f"{verdict} after "
              f"{result.episodes} episodes; return {result.initial_return:.1f} -> "
              f"{result.final_return:.1f} / 250; task success (ground truth) "
              f"{result.task_success}, progress {result.progress:.2f}; displacement "
              f"{100 * result.euclidean_displacement:.1f} cm / "
              f"{result.angular_displacement * 57.2958:.1f} deg (summed change of the "
              f"action-state means); log {args.out}")
    return 0
