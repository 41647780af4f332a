"""``kflog reupdate``: recompute every policy update of an improve log from its rollouts."""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``reupdate`` subcommand."""
    p = subparsers.add_parser(
        "reupdate",
        help="recompute the policy updates of an improve log and compare them bitwise",
        description=(
            "Recompute every PolicyUpdate of a `kflog improve` log from the logged rollout "
            "parameters and step rewards alone; exit 0 when all means, covariances and "
            "weights are reproduced bit for bit, 1 otherwise."
        ),
        epilog="examples:\n"
        "  kflog record --task close-box-1 --teacher expert --demos 6 --seed 0 --out demos/\n"
        "  kflog learn demos/*.mcap --out skill.json\n"
        "  kflog improve skill.json --perturb paper --method bo-pi2 --seed 0 "
        "--out bo.mcap\n"
        "  kflog reupdate bo.mcap --json\n",
    )
    p.add_argument("log", metavar="LOG", help="MCAP log written by kflog improve")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``kflog reupdate``."""
    from kflog.repair.reupdate import reupdate

    report = reupdate(args.log)
    if args.json:
        print(json.dumps(report.to_json()))
    else:
        for c in report.checks:
            status = "equal" if c.equal else f"DIFFERS (max |mean diff| {c.max_abs_mean_diff:.3g})"
            print(f"episode {c.episode:3d} state {c.state:2d}: {status}")
        verdict = "reproduced bitwise" if report.equal else "NOT reproduced"
        print(f"{len(report.checks)} updates {verdict}")
    return 0 if report.equal else 1
