"""``kflog experiment``: the paper's protocol as one resumable, parallel sweep."""

from __future__ import annotations

import argparse
import shlex
from contextlib import nullcontext
from pathlib import Path

from kflog.app.cli import _types as ty
from kflog.app.cli._camera import add_camera_noise_argument
from kflog.app.cli._grammar import add_quiet
from kflog.errors import InputError

EXAMPLE = """\
examples:
  kflog experiment --suite expert --seeds 10 --jobs 2 --out results/   # ~17 min on 2 cores

--suite naive learns from a naive teacher's demonstrations and repairs the skills that
fail, unperturbed (e.g. --suite naive --seeds 5 --tasks open-drawer --out results-naive/).
On a Ray cluster, add --backend ray --ray-address HEAD:6379 (HOST:PORT of its head).
Re-running the same command resumes: finished runs are not redone. One run at a time per
--out (a lock file); workers stop when the command is killed; results.md reports the wall
time summed over every invocation.
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``experiment`` subcommand."""
    from kflog.constants import MAX_PERTURBATION_DRAWS as MAX_DRAWS
    from kflog.constants import N_DEMOS, RESET_MODES
    from kflog.constants import PERTURBATION_PROTOCOLS as PROTOCOLS
    from kflog.constants import SWEEP_JOBS as JOBS
    from kflog.constants import SWEEP_SEEDS as N_SEEDS
    from kflog.constants import TASK_NAMES as ALL_TASKS
    from learners.policy_search.defaults import MAX_EPISODES
    from learners.policy_search.defaults import RULE_NAMES as RULE_PRESETS
    from learners.policy_search.methods import METHODS as PRESETS
    from learners.policy_search.methods import PAPER_METHODS as METHODS

    ALL_METHODS = tuple(PRESETS)

    p = sub.add_parser(
        "experiment", help="run the paper's experiments (demos, learn, perturb, repair)",
        description="Record demonstrations, learn the skill, check it, perturb it (expert "
        "suite) and repair it with BO-PI2 and PI2-ES-Cov (--methods: also CMA-ES, random "
        "search) on the same seeds; write "
        "results.md, results.json, plots, every run's log and one .rrd.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--suite", choices=["expert", "naive"], default="expert")
    p.add_argument("--seeds", type=ty.positive_int, default=N_SEEDS,
                   help=f"number of seeds, 0..N-1 (default {N_SEEDS})")
    p.add_argument("--first-seed", type=ty.seed, default=0, help="first seed (default 0)")
    p.add_argument("--tasks", nargs="+", choices=ALL_TASKS, default=list(ALL_TASKS))
    p.add_argument("--methods", type=method_list, default=METHODS, metavar="M1,M2,...",
                   help=f"comma-separated methods to run on every case, of "
                        f"{', '.join(ALL_METHODS)} (default {','.join(METHODS)}, the "
                        "paper's two); the config records them")
    add_camera_noise_argument(p)
    p.add_argument("--jobs", type=ty.int_in(1, 256), default=JOBS,
                   help=f"parallel worker processes (default {JOBS})")
    p.add_argument("--backend", choices=["local", "ray"], default="local",
                   help="'local' worker processes, or Ray tasks (default local; ray starts a "
                        "node on 127.0.0.1 unless --ray-address is given)")
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="with --backend ray, join this existing cluster (HOST:PORT of its "
                        "head's GCS); no shared filesystem is needed, the tasks send their "
                        "files back to this machine")
    p.add_argument("--max-episodes", type=ty.positive_int, default=None,
                   help="episode budget per sub-goal (default "
                   f"{MAX_EPISODES}, learners.policy_search.SearchConfig's)")
    p.add_argument("--demos", type=ty.int_in(2, 1000), default=N_DEMOS,
                   help=f"demonstrations per case (default {N_DEMOS})")
    p.add_argument("--redo-failed-demos", type=ty.int_in(0, 100), default=0, metavar="N",
                   help="repeat a demonstration that fails the physical test up to N times, as "
                   "a teacher who sees the result would (default 0: keep every one)")
    p.add_argument("--rules", choices=RULE_PRESETS, default=RULE_PRESETS[0],
                   help="the repair loop's rules for every method: 'kflog', the paper's "
                        "or 'lean' (kflog's, and accepting a rollout that meets the sub-goal) "
                        f"(docs/algorithms.md §9.3; default {RULE_PRESETS[0]})")
    p.add_argument("--reset", choices=RESET_MODES, default=RESET_MODES[0],
                   help="how rollouts reach their window: restore a simulator 'snapshot' or "
                        "'replay' the mean skill after a reset, as on a real robot "
                        f"(default {RESET_MODES[0]})")
    p.add_argument("--perturbation", choices=PROTOCOLS, default=PROTOCOLS[0],
                   help="expert suite: perturb each skill by the paper's fixed offsets, or by "
                        "their magnitudes in random directions drawn from the case seed (up "
                        f"to {MAX_DRAWS} draws until the skill fails; a case with no failing "
                        f"draw is excluded); docs/algorithms.md §10.4 (default {PROTOCOLS[0]})")
    p.add_argument("--set", dest="settings", action="append", default=[],
                   metavar="METHOD.NAME=VALUE",
                   help="override one setting of a method's preset, e.g. 'pi2-es-cov.h=5' or "
                        "'bo-pi2.alpha=2' (repeatable; NAME one of position_std, "
                        "quaternion_std, h, rollouts_per_episode, and for bo-pi2 alpha, "
                        "candidates; docs/algorithms.md §10.7; default: the presets of "
                        "learners.policy_search.METHODS, bo-pi2 h=5 and pi2-es-cov "
                        "position_std=0.08, chosen as in docs/results/tuning.md)")
    p.add_argument("--out", type=Path, required=True, help="results directory")
    p.add_argument("--no-rrd", action="store_true", help="skip the combined .rrd")
    add_quiet(p)
    p.set_defaults(func=run)


def method_list(text: str) -> tuple[str, ...]:
    """``--methods bo-pi2,cma-es`` -> ("bo-pi2", "cma-es"), each a known method, once."""
    from kflog.app.experiment.config import ALL_METHODS

    names = [t.strip().lower().replace("_", "-") for t in text.split(",") if t.strip()]
    unknown = [n for n in names if n not in ALL_METHODS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"expected a comma list of {', '.join(ALL_METHODS)} "
                                         f"(got {text!r})")
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"a method is named twice in {text!r}")
    return tuple(names)


def parse_settings(items: list[str]) -> dict[str, dict[str, float]]:
    """``--set METHOD.NAME=VALUE`` items -> ``ExperimentConfig.method_settings``."""
    from kflog.app.experiment.config import check_method_settings
    from learners.policy_search import SETTINGS as METHOD_SETTINGS

    out: dict[str, dict[str, float]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        method, dot, name = key.strip().rpartition(".")
        method = method.lower().replace("_", "-")  # 'bo_pi2' is read as 'bo-pi2'
        if not sep or not dot:
            raise InputError(f"--set {item!r}: expected METHOD.NAME=VALUE, e.g. "
                             "'pi2-es-cov.h=5'")
        try:
            number = (int if METHOD_SETTINGS.get(name) is int else float)(value)
        except ValueError:
            raise InputError(f"--set {item!r}: {value!r} is not a number") from None
        if name in out.get(method, {}):
            raise InputError(f"--set gives {method}.{name} twice")
        out.setdefault(method, {})[name] = number
    try:
        check_method_settings(out)
    except ValueError as exc:
        raise InputError(f"--set: {exc}") from None
    return out


def run(args: argparse.Namespace) -> int:
    """Run the sweep and write the report."""
    from kflog.app.experiment import ExperimentConfig, run_sweep, write_report
    from kflog.app.experiment.runner import ray_connection
    from kflog.app.experiment.safety import sweep_lock, wall_times

    # --seeds, --jobs, --redo-failed-demos, --max-episodes: range-checked by their types
    if args.ray_address is not None and args.backend != "ray":
        raise InputError(f"--ray-address {args.ray_address} needs --backend ray")
    config = ExperimentConfig(
        suite=args.suite, tasks=tuple(args.tasks),
        seeds=tuple(range(args.first_seed, args.first_seed + args.seeds)),
        n_demos=args.demos, redo_failed_demos=args.redo_failed_demos, rules=args.rules,
        reset=args.reset, perturbation=args.perturbation, methods=tuple(args.methods),
        method_settings=parse_settings(args.settings), camera_noise=args.camera_noise,
    )
    if args.max_episodes is not None:  # else SearchConfig's budget
        import dataclasses

        config = dataclasses.replace(config, max_episodes=args.max_episodes)
    command = "kflog " + shlex.join(args.argv)
    # Ray first: an unreachable --ray-address fails (within 30 s) before --out is touched
    ray = ray_connection(args.ray_address, args.jobs) if args.backend == "ray" else nullcontext()
    with ray, sweep_lock(args.out, command=command):  # the report too is written by one run
        outcomes = run_sweep(config, args.out, jobs=args.jobs, backend=args.backend,
                             ray_address=args.ray_address, show_progress=not args.quiet)
        crashed = [f"{o.case.name}: {o.detail}" for o in outcomes if o.status == "crashed"]
        segments = [s["seconds"] for s in wall_times(args.out)]
        md = write_report(args.out, config, command, sum(segments), crashed,
                          wall_segments=segments)
        if not args.no_rrd:
            from kflog.app.pipeline import combine_rrd

            rrd = combine_rrd(sorted(args.out.glob(f"runs/{config.suite}/*/s*/*.mcap")),
                              args.out / f"all_runs_{config.suite}.rrd")
            if rrd:
                print(f"all runs in one recording: {rrd} (open with: rerun {rrd})")
    print(md.read_text())
    return 1 if crashed else 0
