"""``make demo``: one task end to end on the built-in simulation.

Record 6 expert demonstrations of ``close-box-1``, learn the skill, check it, perturb
it by the paper's offsets, repair it with BO-PI2 and with PI2-ES-Cov on the same seed,
print the comparison and save one Rerun recording of everything.

Run ``python -m kflog.app.demo --help`` for the options (task, seed, output directory).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def _parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m kflog.app.demo", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="close-box-1")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/demo"))
    p.add_argument("--max-episodes", type=int, default=None,
                   help="episode budget per sub-goal (default: SearchConfig's)")
    return p.parse_args(argv)


def _step(msg: str) -> None:
    print(f"\n== {msg}", flush=True)


def main(argv: list[str] | None = None) -> int:
    """Run the demo; return the exit code."""
    from kflog.app import pipeline
    from kflog.constants import N_DEMOS

    args = _parse(argv)
    out: Path = args.out
    if out.is_dir() and any(out.iterdir()):  # the demo's own folder: redone, and said so
        print(f"replacing the files of an earlier demo in {out}/", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    _step(f"1/5 record {N_DEMOS} expert demonstrations of {args.task} -> {out}/demos/")
    logs = pipeline.record_demonstrations(task=args.task, teacher="expert", n_demos=N_DEMOS,
                                          seed=args.seed, out_dir=out / "demos",
                                          overwrite=True)
    _step("2/5 learn the skill (goal features + DBN)")
    from kflog.skill.learn import format_summary

    summary = pipeline.learn_skill_from_logs(logs, out=out / "skill.json",
                                             learn_log=out / "learn.mcap",
                                             random_state=args.seed, overwrite=True)
    print(format_summary(summary))
    _step("3/5 execute the learned skill")
    check = pipeline.check_skill(out / "skill.json", task=args.task, seed=args.seed,
                                 log_path=out / "execute.mcap", overwrite=True)
    print(f"learned skill success: {check['success']} (progress {check['progress']:.2f})")
    results = {}
    for i, method in enumerate(("bo-pi2", "pi2-es-cov")):
        _step(f"{4 + i}/5 perturb by the paper's offsets and repair with {method}")
        t = time.perf_counter()
        results[method] = r = pipeline.repair_skill(
            skill_path=out / "skill.json", task=args.task, method=method, seed=args.seed,
            perturb="paper", out=out / f"{method}.mcap", max_episodes=args.max_episodes,
            show_progress=sys.stderr.isatty(), overwrite=True)  # each method's preset
        print(f"{method}: success {r['success']}, {r['episodes']} episodes, return "
              f"{r['final_return']:.0f}/250, {time.perf_counter() - t:.0f} s")
    _step("comparison (same skill, same perturbation, same seed)")
    print("| method | skill success | episodes | final return | euc. disp. cm | ang. disp. deg |")
    print("|---|---|---|---|---|---|")
    for m, r in results.items():
        print(f"| {m} | {r['success']} | {r['episodes']} | {r['final_return']:.0f} | "
              f"{r['euclidean_displacement_cm']:.1f} | {r['angular_displacement_deg']:.1f} |")
    rrd = pipeline.combine_rrd([*logs[:1], out / "learn.mcap", out / "bo-pi2.mcap",
                                out / "pi2-es-cov.mcap"], out / "demo.rrd")
    print(f"\nall in one Rerun recording: {rrd}\nopen it with: .venv/bin/rerun {rrd}"
          f"   (or: .venv/bin/kflog view {out}/*.mcap --web)")
    print(f"demo finished in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
