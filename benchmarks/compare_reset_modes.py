"""Compare two expert sweeps that differ only in ``--reset`` (snapshot vs replay).

Run the two sweeps side by side on the same seeds, so that both see the same machine
load, then compare::

    kflog experiment --suite expert --seeds 5 --first-seed 700 --jobs 1 --reset snapshot --out A &
    kflog experiment --suite expert --seeds 5 --first-seed 700 --jobs 1 --reset replay --out B
    .venv/bin/python benchmarks/compare_reset_modes.py A/results.json B/results.json \\
        --json docs/results/reset_modes.json

Prints a markdown table per method: physical success (Wilson 95% CI), episodes (t 95%
CI) and the wall time of the runs, replay as a ratio of snapshot (the sum over the same
cases). Target (issue 15): success and episodes within the snapshot CI, wall time at
most 2.5x.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from kflog.app.experiment.stats import mean_ci, wilson


def _load(path: Path) -> dict:
    data = json.loads(path.read_text())
    return {(r["case"], r["method"]): r for r in data["runs"]}, data


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("snapshot", type=Path, help="results.json of the --reset snapshot sweep")
    p.add_argument("replay", type=Path, help="results.json of the --reset replay sweep")
    p.add_argument("--json", type=Path, default=None, help="write both sweeps' runs here")
    args = p.parse_args()
    snap, snap_all = _load(args.snapshot)
    rep, rep_all = _load(args.replay)
    if snap_all["reset"] != "snapshot" or rep_all["reset"] != "replay":
        raise SystemExit("give the snapshot sweep first and the replay sweep second")
    keys = sorted(set(snap) & set(rep))
    print("| method | mode | runs | success % | episodes | wall s (sum) | wall ratio |")
    print("|---|---|---|---|---|---|---|")
    rows = []
    for method in sorted({m for _, m in keys}):
        ks = [k for k in keys if k[1] == method]
        base = sum(snap[k]["wall_seconds"] for k in ks)
        for mode, runs in (("snapshot", snap), ("replay", rep)):
            rs = [runs[k] for k in ks]
            ok = wilson(sum(bool(r["success"]) for r in rs), len(rs))
            ep = mean_ci([r["episodes"] for r in rs])
            wall = sum(r["wall_seconds"] for r in rs)
            print(f"| {method} | {mode} | {len(rs)} | {ok.fmt(100, 0)} | {ep.fmt(1, 1)} | "
                  f"{wall:.0f} | {wall / base:.2f}x |")
            rows.append({"method": method, "mode": mode, "runs": len(rs),
                         "success": ok.value, "episodes": ep.value, "wall_seconds": wall,
                         "wall_ratio": wall / base})
    per_episode = (sum(rep[k]["wall_seconds"] for k in keys) / sum(rep[k]["episodes"] + 1
                   for k in keys)) / (sum(snap[k]["wall_seconds"] for k in keys)
                                      / sum(snap[k]["episodes"] + 1 for k in keys))
    print(f"\nwall time per episode (the initial execution counted as one), replay / snapshot: "
          f"{per_episode:.2f}x over {len(keys)} runs of each")
    if args.json is not None:
        args.json.write_text(json.dumps({"table": rows, "per_episode_ratio": per_episode,
                                         "snapshot": snap_all, "replay": rep_all}, indent=1))


if __name__ == "__main__":
    main()
