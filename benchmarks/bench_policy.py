"""Policy-search benchmark: BO-PI2 vs PI2-ES-Cov on the paper's four perturbed skills.

For each task and seed an expert skill is learned in simulation (6 demos), perturbed
by the paper's offsets (docs/algorithms.md §10.4) and repaired by both methods on the same
seed. Prints a markdown table beside the paper's real-robot figures.

``--reward`` instead validates the learned return against the simulator's true
progress (Spearman rho over executions with random keyframe offsets) and writes the
figure of docs/repair.md.

Examples::

    .venv/bin/python benchmarks/bench_policy.py --seeds 10 --workers 2
    .venv/bin/python benchmarks/bench_policy.py --reward --rollouts 24
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from kflog.constants import CAMERA_HEIGHT, CAMERA_WIDTH

TASKS = ("close-box-1", "close-box-2", "open-box-2", "open-drawer")
METHODS = ("bo-pi2", "pi2-es-cov")
#: Paper Table III (expert, real robot, 5 repeats): success %, return, termination episodes.
PAPER = {
    "close-box-1": {"bo-pi2": (100, 213, 3.2), "pi2-es-cov": (40, 76, 6.4)},
    "close-box-2": {"bo-pi2": (100, 198, 4.6), "pi2-es-cov": (20, 11, 5.8)},
    "open-box-2": {"bo-pi2": (100, 146, 5.6), "pi2-es-cov": (20, 25, 5.8)},
    "open-drawer": {"bo-pi2": (80, 171, 4.6), "pi2-es-cov": (80, 174, 4.8)},
}


def run_case(task: str, seed: int, width: int, height: int) -> list[dict]:
    """Learn the skill of (task, seed), check it unperturbed, repair it with both methods."""
    from kflog.record import learn_sim_skill
    from kflog.repair.session import improve
    from kflog.sim.camera import CameraConfig
    from kflog.sim.tasks import get_task

    cam = CameraConfig(width=width, height=height)
    skill = learn_sim_skill(task, seed=seed, camera=cam)
    check = improve(skill, task, {}, "bo-pi2", seed, camera=cam, show_progress=False)
    out = []
    for method in METHODS:
        t0 = time.perf_counter()
        r = improve(skill, task, dict(get_task(task).perturbations), method, seed, camera=cam,
                    show_progress=False)
        d = r.to_json()
        # this benchmark's tables count the method's own test as "success"
        d.update(wall_s=time.perf_counter() - t0, unperturbed_success=check.task_success,
                 success=r.assessed_success)
        out.append(d)
    return out


def _fmt(xs: list[float], pct: bool = False, digits: int = 1) -> str:
    if not xs:
        return "-"
    m = float(np.mean(xs)) * (100 if pct else 1)
    return f"{m:.0f}%" if pct else f"{m:.{digits}f}"


def table(rows: list[dict]) -> str:
    """Markdown table of the results beside the paper's."""
    lines = ["| task | method | runs | success (assessment) | success (ground truth) | "
             "term. episodes (all / successful) | return /250 | disp. cm / deg | "
             "paper success / return / episodes |", "|---|---|---|---|---|---|---|---|---|"]
    for task in TASKS:
        for method in METHODS:
            rs = [r for r in rows if r["task"] == task and r["method"] == method]
            if not rs:
                continue
            p = PAPER[task][method]
            lines.append(
                f"| {task} | {method} | {len(rs)} | {_fmt([r['success'] for r in rs], True)} | "
                f"{_fmt([r['task_success'] for r in rs], True)} | "
                f"{_fmt([r['episodes'] for r in rs])} / "
                f"{_fmt([r['episodes'] for r in rs if r['success']])} | "
                f"{_fmt([r['final_return'] for r in rs])} | "
                f"{_fmt([100 * r['euclidean_displacement'] for r in rs])} / "
                f"{_fmt([np.degrees(r['angular_displacement']) for r in rs])} | "
                f"{p[0]}% / {p[1]} / {p[2]} |")
    for method in METHODS:
        rs = [r for r in rows if r["method"] == method]
        if rs:
            lines.append(f"| **all** | {method} | {len(rs)} | "
                         f"{_fmt([r['success'] for r in rs], True)} | "
                         f"{_fmt([r['task_success'] for r in rs], True)} | "
                         f"{_fmt([r['episodes'] for r in rs])} / "
                         f"{_fmt([r['episodes'] for r in rs if r['success']])} | "
                         f"{_fmt([r['final_return'] for r in rs])} | - | "
                         f"{'95% / 182 / 4.5' if method == 'bo-pi2' else '40% / 71.5 / 5.7'} |")
    return "\n".join(lines)


def head_to_head(rows: list[dict]) -> str:
    """Seed-for-seed comparison, by the experiment report's rule: robot executions to
    physical success, no tie-break (docs/algorithms.md §10.8)."""
    from kflog.app.experiment.report import seed_for_seed

    return seed_for_seed([{**r, "case": f"{r['task']}/s{r['seed']:03d}"} for r in rows])


def reward_case(task: str, n: int, width: int,
                height: int) -> tuple[list[float], list[float], list[float]]:
    """Returns and true final progress of n full executions with random offsets.

    Returns
    -------
    returns : normalised returns of the reward as used (with its progress term)
    staircase : the same with the belief-weighted value alone (the paper's b . V)
    progress : the simulator's final progress (evaluation only)
    """
    from kflog.execution import expected_samples_per_keyframe, skill_reward
    from kflog.record import learn_sim_skill
    from kflog.sim.camera import CameraConfig
    from kflog.sim.env import PandaTaskEnv
    from learners.reward import normalised_return

    cam = CameraConfig(width=width, height=height)
    skill = learn_sim_skill(task, seed=0, camera=cam)
    traj = skill.trajectory()
    reward = skill_reward(skill, expected_samples_per_keyframe(traj.poses))
    staircase_reward = replace(reward, progress=None)
    rng = np.random.default_rng(1)
    returns, staircase, progress = [], [], []
    with PandaTaskEnv(task, camera=cam) as env:
        for i in range(n):
            poses = traj.poses.copy()
            scale = rng.uniform(0.0, 0.12)  # offsets of 0-12 cm (norm), every keyframe
            poses[:, :3] += rng.normal(0.0, 1.0, (len(poses), 3)) * scale / np.sqrt(3.0)
            env.reset(seed=i)
            ex = env.execute(poses)
            feats = skill.goal_model.transform(np.stack([skill.encoder.encode(c)
                                                         for c in ex.clouds]))
            beliefs = reward.beliefs(feats)
            returns.append(normalised_return(reward.rewards(beliefs, feats)))
            staircase.append(normalised_return(staircase_reward.rewards(beliefs)))
            progress.append(ex.final_ground_truth.progress)  # evaluation only
    return returns, staircase, progress


def reward_figure(results: dict, path: Path) -> None:
    """Scatter of learned return vs true progress per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.stats import spearmanr

    fig, axes = plt.subplots(1, len(results), figsize=(4 * len(results), 3.6), squeeze=False)
    for ax, (task, (ret, prog)) in zip(axes[0], results.items(), strict=True):
        rho = spearmanr(ret, prog).statistic
        ax.scatter(prog, ret, s=14)
        ax.set(title=f"{task}: Spearman rho {rho:.2f}", xlabel="true progress (ground truth)",
               ylabel="learned return /250", xlim=(-0.05, 1.05), ylim=(-5, 255))
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark (or the reward validation) and print a markdown table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--width", type=int, default=CAMERA_WIDTH)
    ap.add_argument("--height", type=int, default=CAMERA_HEIGHT)
    ap.add_argument("--jsonl", default="", help="append per-run results to this file")
    ap.add_argument("--reward", action="store_true", help="validate the reward instead")
    ap.add_argument("--rollouts", type=int, default=24, help="executions per task (--reward)")
    ap.add_argument("--figure", default="docs/repair_reward.png")
    ap.add_argument("--from-jsonl", default="", help="only print the tables of a results file")
    args = ap.parse_args(argv)
    if args.from_jsonl:
        rows = [json.loads(line) for line in Path(args.from_jsonl).read_text().splitlines()]
        print(table(rows) + "\n\n" + head_to_head(rows))
        return 0
    tasks = [t for t in args.tasks.split(",") if t]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        if args.reward:
            from scipy.stats import spearmanr

            futs = {t: pool.submit(reward_case, t, args.rollouts, args.width, args.height)
                    for t in tasks}
            out = {t: f.result() for t, f in futs.items()}
            print("| task | executions | Spearman rho, reward as used | rho, b . V alone |\n"
                  "|---|---|---|---|")
            for t, (ret, stair, prog) in out.items():
                print(f"| {t} | {len(ret)} | {spearmanr(ret, prog).statistic:.3f} | "
                      f"{spearmanr(stair, prog).statistic:.3f} |")
            reward_figure({t: (r[0], r[2]) for t, r in out.items()}, Path(args.figure))
            print(f"figure: {args.figure}; {time.perf_counter() - t0:.0f} s")
            return 0
        seeds = range(args.first_seed, args.first_seed + args.seeds)
        futs = [pool.submit(run_case, t, s, args.width, args.height) for s in seeds for t in tasks]
        rows = []
        for f in futs:
            rs = f.result()
            rows += rs
            if args.jsonl:
                with open(args.jsonl, "a") as fh:
                    fh.writelines(json.dumps(r) + "\n" for r in rs)
            print(f"done {rs[0]['task']} seed {rs[0]['seed']}: " + ", ".join(
                f"{r['method']} {'ok' if r['success'] else 'FAIL'} {r['episodes']} ep"
                for r in rs), file=sys.stderr, flush=True)
    print(table(rows))
    print()
    print(head_to_head(rows))
    print(f"\n{len(rows)} runs, {time.perf_counter() - t0:.0f} s wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())
