"""``kflog experiment``: the paper's protocol as one resumable, parallel sweep."""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import time
from pathlib import Path

from kflog.errors import InputError

EXAMPLE = """\
example:
  kflog experiment --suite expert --seeds 10 --jobs 2 --out results/
  kflog experiment --suite naive --seeds 5 --tasks open-drawer close-box-2 --out results-naive/
Re-running the same command resumes: finished runs are not redone.
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``experiment`` subcommand."""
    from kflog.app.experiment.config import ALL_TASKS, JOBS, N_SEEDS, RULE_PRESETS
    from kflog.constants import N_DEMOS
    from kflog.robot import RESET_MODES

    p = sub.add_parser(
        "experiment", help="run the paper's experiments (demos, learn, perturb, repair)",
        description="Record demonstrations, learn the skill, check it, perturb it (expert "
        "suite) and repair it with BO-PI2 and PI2-ES-Cov on the same seeds; write "
        "results.md, results.json, plots, every run's log and one .rrd.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--suite", choices=["expert", "naive"], default="expert")
    p.add_argument("--seeds", type=int, default=N_SEEDS,
                   help=f"number of seeds, 0..N-1 (default {N_SEEDS})")
    p.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--tasks", nargs="+", choices=ALL_TASKS, default=list(ALL_TASKS))
    p.add_argument("--jobs", type=int, default=JOBS,
                   help=f"parallel worker processes (default {JOBS})")
    p.add_argument("--backend", choices=["local", "ray"], default="local")
    p.add_argument("--max-episodes", type=int, default=None,
                   help="episode budget per sub-goal (default: that of "
                   "learners.policy_search.SearchConfig)")
    p.add_argument("--demos", type=int, default=N_DEMOS,
                   help=f"demonstrations per case (default {N_DEMOS})")
    p.add_argument("--redo-failed-demos", type=int, default=0, metavar="N",
                   help="repeat a demonstration that fails the physical test up to N times, as "
                   "a teacher who sees the result would (default 0: keep every one)")
    p.add_argument("--rules", choices=RULE_PRESETS, default=RULE_PRESETS[0],
                   help="the repair loop's rules for both methods: 'kflog' or the paper's "
                        f"(docs/algorithms.md §9.3; default {RULE_PRESETS[0]})")
    p.add_argument("--reset", choices=RESET_MODES, default=RESET_MODES[0],
                   help="how rollouts reach their window: restore a simulator 'snapshot' or "
                        "'replay' the mean skill after a reset, as on a real robot "
                        f"(default {RESET_MODES[0]})")
    p.add_argument("--out", type=Path, required=True, help="results directory")
    p.add_argument("--no-rrd", action="store_true", help="skip the combined .rrd")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the sweep and write the report."""
    from kflog.app.experiment import ExperimentConfig, run_sweep, write_report

    if args.seeds < 1 or args.jobs < 1:
        raise InputError(f"--seeds and --jobs must be >= 1 (got {args.seeds}, {args.jobs})")
    if args.redo_failed_demos < 0:
        raise InputError(f"--redo-failed-demos must be >= 0 (got {args.redo_failed_demos})")
    if args.max_episodes is not None and args.max_episodes < 1:
        raise InputError(f"--max-episodes must be >= 1 (got {args.max_episodes})")
    config = ExperimentConfig(
        suite=args.suite, tasks=tuple(args.tasks),
        seeds=tuple(range(args.first_seed, args.first_seed + args.seeds)),
        n_demos=args.demos, redo_failed_demos=args.redo_failed_demos, rules=args.rules,
        reset=args.reset,
    )
    if args.max_episodes is not None:  # else SearchConfig's budget
        config = dataclasses.replace(config, max_episodes=args.max_episodes)
    t0 = time.perf_counter()
    outcomes = run_sweep(config, args.out, jobs=args.jobs, backend=args.backend)
    crashed = [f"{o.case.name}: {o.detail}" for o in outcomes if o.status == "crashed"]
    command = "kflog " + shlex.join(args.argv)
    md = write_report(args.out, config, command, time.perf_counter() - t0, crashed)
    if not args.no_rrd:
        from kflog.app.pipeline import combine_rrd

        rrd = combine_rrd(sorted(args.out.glob(f"runs/{config.suite}/*/s*/*.mcap")),
                          args.out / f"all_runs_{config.suite}.rrd")
        if rrd:
            print(f"all runs in one recording: {rrd} (open with: rerun {rrd})")
    print(md.read_text())
    return 1 if crashed else 0
