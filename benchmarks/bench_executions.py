"""Robot executions to physical success, per method and rule preset, on the tuning seeds.

Every method (BO-PI2, PI2-ES-Cov, CMA-ES, random search) repairs the same expert cases
under each rule preset given (default ``kflog``, the rules of today, and ``lean``, with
the rules that save executions, docs/algorithms.md §9.2.7), under both perturbation
protocols. The cases are prepared once per protocol and shared by every preset (the case
folder is copied), so the presets differ only in the repair. Only tuning seeds are used
(default 800-801 on all four tasks); never a seed of a reported table.

The table gives, per protocol, method and preset: runs, physical success (%), mean and
median robot executions to physical success (the primary metric of §10.8: a run that
never succeeds scores its budget plus one), mean executions made, and the ratio of the
preset's mean to the first preset's (``kflog``, the baseline, run in the same process).
Raw results go to ``OUT/executions.json``. Example (about 40 min on 2 cores)::

    .venv/bin/python benchmarks/bench_executions.py --out bench-exec/ --jobs 2
    .venv/bin/python benchmarks/bench_executions.py --out bench-exec/ --report-only
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from tune_methods import copy_cases  # benchmarks/ is on sys.path when run as a script

from kflog.app.experiment import ExperimentConfig, run_sweep
from kflog.app.experiment.config import ALL_METHODS
from kflog.app.experiment.report import load_runs
from kflog.app.experiment.stats import primary_metric, run_executions

#: The tuning seeds (docs/algorithms.md §10.7); no reported table uses them.
TUNING_SEEDS = (800, 801)
TASKS = ("close-box-1", "close-box-2", "open-box-2", "open-drawer")


def summary(runs: list[dict], max_episodes: int) -> dict:
    """Runs, success %, mean and median primary metric, mean executions made."""
    primary = [primary_metric(r, max_episodes) for r in runs]
    primary = [p for p in primary if p is not None]
    return {
        "runs": len(runs),
        "success_pct": 100.0 * sum(bool(r.get("success")) for r in runs) / max(len(runs), 1),
        "mean_primary": statistics.fmean(primary) if primary else float("nan"),
        "median_primary": statistics.median(primary) if primary else float("nan"),
        "mean_executions": statistics.fmean(run_executions(r) for r in runs) if runs
        else float("nan"),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seeds", type=int, nargs="+", default=list(TUNING_SEEDS))
    p.add_argument("--tasks", nargs="+", default=list(TASKS))
    p.add_argument("--methods", nargs="+", choices=ALL_METHODS, default=list(ALL_METHODS))
    p.add_argument("--rules", nargs="+", default=["kflog", "lean"],
                   help="rule presets; the first is the baseline of the ratio")
    p.add_argument("--perturbations", nargs="+", choices=["paper", "random"],
                   default=["paper", "random"])
    p.add_argument("--camera-noise", type=float, default=0.0015)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--report-only", action="store_true", help="tabulate finished runs only")
    args = p.parse_args()
    if set(args.seeds) & set(range(2000, 2005)) or any(s >= 3000 for s in args.seeds):
        p.error("--seeds: use tuning seeds (e.g. 800 801), never pilot or headline seeds")
    results: dict = {"seeds": args.seeds, "tasks": args.tasks, "methods": args.methods,
                     "rules": args.rules, "camera_noise": args.camera_noise, "table": []}
    print("| perturbation | method | rules | runs | success % | executions to phys. success "
          "(mean) | (median) | executions made | ratio to " + args.rules[0] + " |")
    print("|---|---|---|---|---|---|---|---|---|")
    for perturbation in args.perturbations:
        base = ExperimentConfig(suite="expert", tasks=tuple(args.tasks),
                                seeds=tuple(args.seeds), perturbation=perturbation,
                                methods=tuple(args.methods), camera_noise=args.camera_noise)
        cases = args.out / perturbation / "_cases"
        if not args.report_only:
            run_sweep(ExperimentConfig(**{**vars(base), "methods": ()}), cases,
                      jobs=args.jobs, show_progress=True)
        baseline: dict[str, float] = {}
        for rules in args.rules:
            config = ExperimentConfig(**{**vars(base), "rules": rules})
            out = args.out / perturbation / rules
            if not args.report_only:
                copy_cases(cases, out)
                run_sweep(config, out, jobs=args.jobs, show_progress=True)
            runs = load_runs(out, config.suite)[0]
            for method in args.methods:
                row = summary([r for r in runs if r["method"] == method], config.max_episodes)
                baseline.setdefault(method, row["mean_primary"])
                ratio = row["mean_primary"] / baseline[method]
                results["table"].append({"perturbation": perturbation, "method": method,
                                         "rules": rules, **row, "ratio": ratio,
                                         "raw": [r for r in runs if r["method"] == method]})
                print(f"| {perturbation} | {method} | {rules} | {row['runs']} | "
                      f"{row['success_pct']:.0f} | {row['mean_primary']:.1f} | "
                      f"{row['median_primary']:.0f} | {row['mean_executions']:.1f} | "
                      f"{ratio:.2f} |")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "executions.json").write_text(json.dumps(_finite(results), indent=1,
                                                         allow_nan=False))


def _finite(value):
    """``value`` with every NaN float replaced by None (strict JSON)."""
    if isinstance(value, float) and value != value:
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


if __name__ == "__main__":
    main()
