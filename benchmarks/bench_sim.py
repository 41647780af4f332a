"""Benchmark the simulation: teacher success rates, simulation speed, camera cost, recording time.

Run: ``.venv/bin/python benchmarks/bench_sim.py [--seeds 20]``. Prints markdown tables.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from kflog.record import record_demonstrations
from kflog.sim import (
    PAPER_PERTURBATIONS,
    TASKS,
    CameraConfig,
    PandaTaskEnv,
    expert_keyframes,
    naive_keyframes,
    perturb,
)

RESOLUTIONS = ((80, 60), (160, 120), (320, 240), (640, 480))


def _poses(kind: str, task: str, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if kind == "naive":
        return naive_keyframes(task, rng)[0]
    poses = expert_keyframes(task, rng)[0]
    return perturb(poses, PAPER_PERTURBATIONS[task]) if kind == "expert+perturbation" else poses


def success_rates(n_seeds: int) -> tuple[dict[tuple[str, str], float], float, float]:
    """Success rate per (task, teacher); also total simulated and wall seconds."""
    rates, sim_s, wall_s = {}, 0.0, 0.0
    for task in TASKS:
        with PandaTaskEnv(task) as env:
            for kind in ("expert", "naive", "expert+perturbation"):
                ok = 0
                for seed in range(n_seeds):
                    env.reset(seed=seed)
                    poses = _poses(kind, task, seed)
                    t = time.perf_counter()
                    ex = env.execute(poses, capture_clouds=False, capture_keyframe_clouds=False)
                    wall_s += time.perf_counter() - t
                    sim_s += (ex.t_ns[-1] - ex.t_ns[0]) / 1e9
                    ok += ex.ground_truth[-1].success
                rates[(task, kind)] = ok / n_seeds
    return rates, sim_s, wall_s


def speed_with_clouds(task: str = "close-box-1", seeds: int = 3) -> float:
    """Simulated seconds per wall second with the 160x120 camera at 10 Hz."""
    sim_s = wall_s = 0.0
    with PandaTaskEnv(task) as env:
        for seed in range(seeds):
            env.reset(seed=seed)
            poses = _poses("expert", task, seed)
            t = time.perf_counter()
            ex = env.execute(poses)
            wall_s += time.perf_counter() - t
            sim_s += (ex.t_ns[-1] - ex.t_ns[0]) / 1e9
    return sim_s / wall_s


def camera_times(task: str = "close-box-2", frames: int = 10) -> list[tuple[str, float, float]]:
    """(resolution, render ms, render + segmentation ms) per resolution."""
    out = []
    for w, h in RESOLUTIONS:
        with PandaTaskEnv(task, camera=CameraConfig(width=w, height=h)) as env:
            env.reset(seed=0)
            t = time.perf_counter()
            for _ in range(frames):
                env.camera.capture()
            render = (time.perf_counter() - t) / frames
            t = time.perf_counter()
            for _ in range(frames):
                env.object_cloud()
            total = (time.perf_counter() - t) / frames
        out.append((f"{w}x{h}", render * 1e3, total * 1e3))
    return out


def record_time(task: str = "close-box-1", n: int = 6) -> float:
    """Wall seconds to record ``n`` expert demonstrations (160x120 camera) to MCAP."""
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        record_demonstrations(task, "expert", n, 0, tmp)
        return time.perf_counter() - t


def main() -> None:
    """Run every measurement and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    rates, sim_s, wall_s = success_rates(args.seeds)
    kinds = ("expert", "naive", "expert+perturbation")
    print(f"### Success rate over {args.seeds} seeds\n")
    print("| task | " + " | ".join(kinds) + " |")
    print("|---|" + "---|" * len(kinds))
    for task in TASKS:
        print(f"| {task} | " + " | ".join(f"{rates[(task, k)]:.0%}" for k in kinds) + " |")
    print("\n### Speed\n")
    print("| measurement | value |\n|---|---|")
    print(f"| simulated s per wall s, no camera | {sim_s / wall_s:.1f} |")
    print(f"| simulated s per wall s, 160x120 camera at 10 Hz | {speed_with_clouds():.1f} |")
    print(f"| record 6 expert demos of close-box-1 (s) | {record_time():.1f} |")
    print("\n### Camera frame time (close-box-2)\n")
    print("| resolution | render (ms) | render + segmentation (ms) |\n|---|---|---|")
    for res, render, total in camera_times():
        print(f"| {res} | {render:.1f} | {total:.1f} |")


if __name__ == "__main__":
    main()
