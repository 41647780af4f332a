"""Wall time of the experiment pipeline: one case stage by stage, and a sweep at --jobs 1 vs 2.

Usage::

    .venv/bin/python benchmarks/bench_experiment.py                 # one case + 2-case sweep
    .venv/bin/python benchmarks/bench_experiment.py --suite-seeds 10  # the full expert suite

Prints markdown tables. Targets (issue 7): one (task, method, seed) run <= 60 s; the
ratio column compares with that target. The sweep table compares --jobs 2 with a
--jobs 1 baseline run in the same process on the same cases.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from kflog.app import pipeline
from kflog.app.experiment import ALL_TASKS, ExperimentConfig, run_sweep
from kflog.constants import CAMERA_HEIGHT, CAMERA_WIDTH, N_DEMOS

TARGET_S = 60.0


def one_case(task: str, seed: int, root: Path) -> list[tuple[str, float]]:
    """Time each stage of one case."""
    rows = []
    t = time.perf_counter()
    logs = pipeline.record_demonstrations(task=task, teacher="expert", n_demos=N_DEMOS,
                                          seed=seed, out_dir=root / "demos", show_progress=False)
    rows.append((f"record {N_DEMOS} demonstrations", time.perf_counter() - t))
    t = time.perf_counter()
    pipeline.learn_skill_from_logs(logs, out=root / "skill.json", learn_log=root / "learn.mcap",
                                   random_state=seed)
    rows.append(("learn (features + DBN + learn log)", time.perf_counter() - t))
    t = time.perf_counter()
    pipeline.check_skill(root / "skill.json", task=task, seed=seed)
    rows.append(("check the learned skill", time.perf_counter() - t))
    for method in ("bo-pi2", "pi2-es-cov"):
        t = time.perf_counter()
        r = pipeline.repair_skill(skill_path=root / "skill.json", task=task, method=method,
                                  seed=seed, out=root / f"{method}.mcap")
        rows.append((f"repair with {method} ({r['episodes']} episodes, "
                     f"success {r['success']})", time.perf_counter() - t))
    return rows


def sweep(seeds: int, tasks: tuple[str, ...], jobs: int, root: Path) -> float:
    """Wall time of a sweep into a fresh directory."""
    config = ExperimentConfig(tasks=tasks, seeds=tuple(range(seeds)))
    t = time.perf_counter()
    run_sweep(config, root, jobs=jobs, show_progress=False)
    return time.perf_counter() - t


def main() -> None:
    """Run the benchmark and print the tables."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--task", default="close-box-1")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--suite-seeds", type=int, default=0,
                   help="also time the full expert suite with this many seeds (--jobs 2)")
    args = p.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        rows = one_case(args.task, args.seed, root / "case")
        print(f"### One case: {args.task}, seed {args.seed}, "
              f"camera {CAMERA_WIDTH}x{CAMERA_HEIGHT}\n")
        print("| stage | wall s | vs 60 s target |\n|---|---:|---:|")
        for name, s in rows:
            print(f"| {name} | {s:.1f} | {s / TARGET_S:.2f}x |")
        setup = sum(s for n, s in rows[:3])
        for name, s in rows[3:]:
            print(f"| one run = setup + {name.split(' (')[0]} | {setup + s:.1f} | "
                  f"{(setup + s) / TARGET_S:.2f}x |")
        tasks = ALL_TASKS[:2]
        t1 = sweep(1, tasks, 1, root / "sweep1")
        t2 = sweep(1, tasks, 2, root / "sweep2")
        print(f"\n### Sweep of {len(tasks)} cases (x 2 methods), expert suite\n")
        print("| jobs | wall s | speed-up vs --jobs 1 |\n|---|---:|---:|")
        print(f"| 1 | {t1:.1f} | 1.00x |\n| 2 | {t2:.1f} | {t1 / t2:.2f}x |")
        if args.suite_seeds:
            ts = sweep(args.suite_seeds, ALL_TASKS, 2, root / "suite")
            n = args.suite_seeds * len(ALL_TASKS)
            print(f"\n### Full expert suite: {n} cases x 2 methods, --jobs 2\n")
            print(f"| wall s | per case s | per run s |\n|---:|---:|---:|\n"
                  f"| {ts:.0f} | {ts / n:.1f} | {ts / n / 2:.1f} |")
    print(f"\nload average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
