"""Aggregate a sweep's run results into results.json, results.md and return-curve plots.

Per (task, method): skill success (Wilson 95% CI), final return (t 95% CI), termination
time in episodes (episodes used until success, the budget when never successful), and
Euclidean (cm) / angular (deg) displacement of the updated means, beside the paper's.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from kflog.app.experiment.config import METHODS, ExperimentConfig
from kflog.app.experiment.paper import PAPER_EXPERT, PAPER_EXPERT_AVG, PAPER_NAIVE_AVG
from kflog.app.experiment.stats import Interval, mean_ci, wilson

RESULT_FIELDS = {
    "success": "skill success after repair: the simulator's physical test (bool)",
    "subgoal_success": "the method's own test: the sub-goal assessment finds no failure (bool)",
    "episodes": "episodes used: until success, or the budget when never successful",
    "final_return": "return of the final mean skill, normalised to [0, 250]",
    "returns_per_episode": "return of the mean skill after each episode (list)",
    "euclidean_displacement_cm": "distance of the updated means from their initial values (cm)",
    "angular_displacement_deg": "angle between the updated and initial orientations (deg)",
    "wall_seconds": "wall time of the run (s)",
    "rules": "the repair loop's rule preset, 'kflog' or 'paper' (docs/algorithms.md §9.3)",
    "reset": "how rollouts reached their window: 'snapshot' or 'replay' (kflog.robot)",
    "robot": "what ran the skill (SessionInfo.robot)",
}


def load_runs(out: Path, suite: str) -> tuple[list[dict], list[dict]]:
    """Return (run results, case records) found below ``out/runs/<suite>``."""
    root = out / "runs" / suite
    runs, cases = [], []
    for p in sorted(root.glob("*/s*/*.json")):
        data = json.loads(p.read_text())
        if p.name == "case.json":
            cases.append(data)
        elif p.stem in METHODS:
            runs.append(data)
    return runs, cases


def summarise(runs: list[dict]) -> dict[str, dict[str, Interval]]:
    """Intervals of each metric for one group of runs (one task and method)."""
    succ = [bool(r["success"]) for r in runs]
    assessed = [bool(r.get("subgoal_success", r["success"])) for r in runs]
    return {
        "success": wilson(sum(succ), len(succ)),
        "assessed": wilson(sum(assessed), len(assessed)),
        "return": mean_ci([r["final_return"] for r in runs]),
        "episodes": mean_ci([r["episodes"] for r in runs]),
        "euc": mean_ci([r.get("euclidean_displacement_cm", np.nan) for r in runs]),
        "ang": mean_ci([r.get("angular_displacement_deg", np.nan) for r in runs]),
        "wall": mean_ci([r.get("wall_seconds", np.nan) for r in runs]),
    }


def _group(runs: list[dict]) -> dict[tuple[str, str], list[dict]]:
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in runs:
        groups[(r["task"], r["method"])].append(r)
        groups[("all", r["method"])].append(r)
    return groups


def _paper(suite: str, task: str, method: str) -> tuple[float, float, float] | None:
    if task == "all":
        return (PAPER_EXPERT_AVG if suite == "expert" else PAPER_NAIVE_AVG).get(method)
    if suite == "expert":
        return PAPER_EXPERT.get(task, {}).get(method)
    return None


def results_table(suite: str, runs: list[dict], tasks: list[str]) -> str:
    """Markdown table of our numbers (95% CI) beside the paper's."""
    groups = _group(runs)
    head = ("| task | method | n | success % | paper | assessed % | return | paper "
            "| term. episodes | paper | euc. cm | ang. deg |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for task in [*tasks, "all"]:
        for method in METHODS:
            g = groups.get((task, method), [])
            if not g:
                continue
            s = summarise(g)
            p = _paper(suite, task, method)
            ps = [f"{v:g}" for v in p] if p else ["-"] * 3
            rows.append(
                f"| {task} | {method} | {len(g)} | {s['success'].fmt(100, 0)} | {ps[0]} | "
                f"{s['assessed'].fmt(100, 0)} | "
                f"{s['return'].fmt(1, 0)} | {ps[1]} | {s['episodes'].fmt(1, 1)} | {ps[2]} | "
                f"{s['euc'].fmt(1, 1)} | {s['ang'].fmt(1, 1)} |"
            )
    return head + "\n".join(rows) + "\n"


#: Returns closer than this (on the [0, 250] scale) are a tie in :func:`head_to_head`:
#: two repairs that both reach the goal end at 250 minus float noise (249.99999 vs 250.0).
RETURN_TIE = 0.5


def head_to_head(runs: list[dict]) -> str:
    """Seed-for-seed comparison: on how many cases BO-PI2 beat, tied or lost to PI2-ES-Cov.

    Success first, then fewer episodes, then the return (a tie within ``RETURN_TIE``).
    """
    by_case: dict[str, dict[str, dict]] = defaultdict(dict)
    for r in runs:
        by_case[r["case"]][r["method"]] = r
    win = tie = loss = 0
    for methods in by_case.values():
        if len(methods) < 2:
            continue
        a, b = methods["bo-pi2"], methods["pi2-es-cov"]
        ra, rb = a["final_return"], b["final_return"]
        if abs(ra - rb) <= RETURN_TIE:
            ra = rb
        ka = (a["success"], -a["episodes"], ra)
        kb = (b["success"], -b["episodes"], rb)
        win, tie, loss = win + (ka > kb), tie + (ka == kb), loss + (ka < kb)
    return (f"Seed for seed (success, then fewer episodes, then return within {RETURN_TIE:g}): "
            f"BO-PI2 ahead on {win}, tied on {tie}, behind on {loss} cases.\n")


def plot_returns(runs: list[dict], tasks: list[str], path: Path) -> None:
    """Return of the mean skill per episode, mean and one std per method (paper Fig. 4)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = _group(runs)
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.2), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        for method in METHODS:
            curves = [r["returns_per_episode"] for r in groups.get((task, method), [])
                      if r.get("returns_per_episode")]
            if not curves:
                continue
            n = max(len(c) for c in curves)
            # a run that stopped early keeps its last return (it is done)
            arr = np.array([c + [c[-1]] * (n - len(c)) for c in curves], dtype=float)
            x = np.arange(1, n + 1)
            m, s = arr.mean(0), arr.std(0)
            ax.plot(x, m, label=method)
            ax.fill_between(x, m - s, m + s, alpha=0.25)
        ax.set_title(task)
        ax.set_xlabel("episode")
        ax.set_ylabel("return [0, 250]")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_report(out: Path, config: ExperimentConfig, command: str, wall_seconds: float,
                 crashed: list[str]) -> Path:
    """Write results.md, results.json and the plot; return the path of results.md."""
    runs, cases = load_runs(out, config.suite)
    tasks = [t for t in config.tasks if any(r["task"] == t for r in runs)] or list(config.tasks)
    if runs:
        plot_returns(runs, tasks, out / f"returns_{config.suite}.png")
    excluded = [c for c in cases if c.get("excluded")]
    md = [f"# kflog results: {config.suite} suite\n\n",
          f"Command: `{command}`  \nRules: {config.rules}; reset: {config.reset}; episode "
          f"budget per sub-goal: {config.max_episodes}  \nWall time: {wall_seconds:.0f} s  \n"
          f"Runs: {len(runs)}; cases excluded: {len(excluded)}; crashed: {len(crashed)}\n\n",
          "Ours: simulation, 95% confidence intervals in brackets; success is the simulator's "
          "physical test, assessed is the method's own test (the sub-goal assessment). "
          "Paper: real robot, 5 repeats.\n\n",
          results_table(config.suite, runs, tasks), "\n", head_to_head(runs)]
    if runs:
        md.append(f"\n![returns](returns_{config.suite}.png)\n")
    if excluded:
        md.append("\nExcluded cases:\n")
        md.extend(f"- {c['case']}: {c['reason']}\n" for c in excluded)
    if crashed:
        md.append("\nCrashed cases (re-run the command to retry):\n"
                  + "".join(f"- {c}\n" for c in crashed))
    (out / "results.md").write_text("".join(md))
    summary = {
        "suite": config.suite, "rules": config.rules, "reset": config.reset,
        "max_episodes": config.max_episodes,
        "command": command, "wall_seconds": wall_seconds,
        "fields": RESULT_FIELDS, "runs": runs, "cases": cases, "crashed": crashed,
    }
    (out / "results.json").write_text(json.dumps(summary, indent=2, sort_keys=True))
    return out / "results.md"
