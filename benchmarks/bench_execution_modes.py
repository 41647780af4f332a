"""Learned expert skills executed two ways: as one motion, and as the executor runs them.

Before the shared executor (``kflog/execution/executor.py``), ``kflog execute`` and the
experiment's skill check sent a skill's whole trajectory as one ``execute`` call, while
the repair ran it one keyframe per chunk, each segment starting from the pose the arm
reached. Now every execution is chunked. This measures, per task and seed, whether the
learned skill (6 expert demonstrations, 80 x 60 camera) passes the physical test
either way, and what the sub-goal assessment says of the chunked run
(docs/algorithms.md §10.1).

Run: ``.venv/bin/python benchmarks/bench_execution_modes.py [--seeds 10] [--json OUT]``.
Prints a markdown table; about 3 minutes for 10 seeds on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from kflog.app.pipeline import learn_skill_from_logs, record_demonstrations
from kflog.execution.execute import execute_skill
from kflog.sim import PandaTaskEnv, learning_camera
from kflog.skill import load_skill

TASKS = ("close-box-1", "close-box-2", "open-box-2", "open-drawer")


def measure(task: str, seed: int) -> dict:
    """Learn the expert skill of (task, seed) and execute it both ways."""
    with tempfile.TemporaryDirectory() as d:
        logs = record_demonstrations(task=task, teacher="expert", n_demos=6, seed=seed,
                                     out_dir=Path(d) / "demos", show_progress=False)
        learn_skill_from_logs(logs, out=Path(d) / "skill.json", random_state=seed)
        skill = load_skill(Path(d) / "skill.json")
    with PandaTaskEnv(task, camera=learning_camera()) as env:
        env.reset(seed=seed)
        one = env.execute(skill.trajectory().poses, capture_clouds=False).final_ground_truth
    chunked = execute_skill(skill, seed=seed)
    return {"task": task, "seed": seed, "one_call_success": bool(one.success),
            "one_call_progress": float(one.progress), "chunked_success": chunked.task_success,
            "chunked_progress": chunked.progress,
            "chunked_assessed_success": chunked.assessment.success}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--json", type=Path, default=None, help="write the raw rows here")
    args = p.parse_args()
    rows = []
    for task in TASKS:
        for seed in range(args.seeds):
            rows.append(measure(task, seed))
            print(f"  {task} s{seed}: {rows[-1]}", flush=True)
    print("\n| task | seeds | one call: success | chunked: success | chunked: progress "
          "| chunked: assessed success |\n|---|---|---|---|---|---|")
    for task in TASKS:
        r = [x for x in rows if x["task"] == task]
        prog = [x["chunked_progress"] for x in r]
        print(f"| {task} | {len(r)} | {sum(x['one_call_success'] for x in r)}/{len(r)} | "
              f"{sum(x['chunked_success'] for x in r)}/{len(r)} | "
              f"{min(prog):.2f}-{max(prog):.2f} | "
              f"{sum(x['chunked_assessed_success'] for x in r)}/{len(r)} |")
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": rows}, indent=1))


if __name__ == "__main__":
    main()
