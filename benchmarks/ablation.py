"""Ablation (issue 16): both methods under both rule presets and both perturbation protocols.

Four sweeps on the same fresh expert cases: ``--rules paper`` and ``--rules kflog``,
each with ``--perturbation paper`` and ``random`` (docs/algorithms.md §9.3, §10.4).
A case's demonstrations, skill and skill check are made once and shared by the four
(the random protocol then draws its own perturbation for each case, in the sweep's
workers), so the sweeps differ only in what they name. Each method runs with the
settings chosen by ``benchmarks/tune_methods.py`` when ``--tuning`` is given.

Writes ``OUT/ablation.json`` (every run and case, per sweep) and prints, per sweep and
method, physical success, assessed success, episodes (method's stop), episodes to
physical success and the cumulative return, then BO-PI2 against PI2-ES-Cov seed for
seed. Example (about 1 h on 2 cores)::

    .venv/bin/python benchmarks/ablation.py --out ablation/ --tuning tuning/tuning.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tune_methods import copy_cases, defaults  # the sibling script (benchmarks/ is on sys.path)

from kflog.app.experiment import ExperimentConfig, run_sweep
from kflog.app.experiment.config import ALL_TASKS, METHODS
from kflog.app.experiment.report import load_runs, seed_for_seed
from kflog.app.experiment.stats import mean_ci, wilson

SWEEPS = [(rules, pert) for rules in ("kflog", "paper") for pert in ("paper", "random")]


def table(name: str, runs: list[dict]) -> list[str]:
    """Markdown rows of one sweep, one per method."""
    rows = []
    for method in METHODS:
        rs = [r for r in runs if r["method"] == method]
        ok = wilson(sum(bool(r["success"]) for r in rs), len(rs))
        assessed = wilson(sum(bool(r["subgoal_success"]) for r in rs), len(rs))
        to = mean_ci([r["episodes_to_task_success"] for r in rs
                      if r.get("episodes_to_task_success") is not None])
        rows.append(f"| {name} | {method} | {len(rs)} | {ok.fmt(100, 0)} | "
                    f"{assessed.fmt(100, 0)} | {mean_ci([r['episodes'] for r in rs]).fmt(1, 1)}"
                    f" | {to.fmt(1, 1)} | "
                    f"{mean_ci([r['cumulative_return'] for r in rs]).fmt(1, 0)} |")
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--suite", choices=["expert", "naive"], default="expert",
                   help="naive: one sweep, kflog's rules, no perturbation (the naive suite)")
    p.add_argument("--first-seed", type=int, default=1000)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--tasks", nargs="+", default=list(ALL_TASKS))
    p.add_argument("--tuning", type=Path, default=None,
                   help="tuning.json of benchmarks/tune_methods.py: its chosen settings")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--report-only", action="store_true")
    p.add_argument("--prepare-only", action="store_true",
                   help="only record, learn and check the cases (no tuning needed yet)")
    args = p.parse_args()
    settings = {}
    if args.tuning is not None:
        tuned = json.loads(args.tuning.read_text())["chosen"]
        base = defaults()
        settings = {m: {k: v for k, v in vals.items() if v != base[m][k]}
                    for m, vals in tuned.items()}
        settings = {m: v for m, v in settings.items() if v}
    seeds = tuple(range(args.first_seed, args.first_seed + args.seeds))
    common = dict(suite=args.suite, tasks=tuple(args.tasks), seeds=seeds,
                  method_settings=settings)
    sweeps = SWEEPS if args.suite == "expert" else [("kflog", "paper")]
    shared = args.out / "_cases"
    if not args.report_only:
        run_sweep(ExperimentConfig(**{**common, "method_settings": {}}, methods=()), shared,
                  jobs=args.jobs)
        if args.prepare_only:
            return
    summary: dict = {"suite": args.suite, "seeds": list(seeds), "tasks": args.tasks,
                     "settings": settings,
                     "sweeps": {}}
    lines = ["| sweep (rules, perturbation) | method | runs | success % | assessed % "
             "| episodes (method's stop) | episodes to phys. success | cum. return |",
             "|---|---|---|---|---|---|---|---|"]
    h2h = []
    for rules, pert in sweeps:
        name = (f"rules={rules} perturbation={pert}" if args.suite == "expert"
                else f"naive, rules={rules}")
        out = args.out / f"{rules}_{pert}"
        config = ExperimentConfig(**common, rules=rules, perturbation=pert)
        if not args.report_only:
            copy_cases(shared, out)
            run_sweep(config, out, jobs=args.jobs)
        runs, cases = load_runs(out, args.suite)
        summary["sweeps"][name] = {"rules": rules, "perturbation": pert, "runs": runs,
                                   "cases": cases}
        lines += table(name, runs)
        excluded = sum(bool(c.get("excluded")) for c in cases)
        h2h.append(f"- {name}: {len(cases)} cases, {excluded} excluded; "
                   + seed_for_seed(runs, config.max_episodes, name).strip())
    print("\n".join(lines))
    print("\n" + "\n".join(h2h))
    (args.out / "ablation.json").write_text(json.dumps(summary, indent=2, sort_keys=True))


if __name__ == "__main__":
    main()
