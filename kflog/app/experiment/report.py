"""Aggregate a sweep's run results into results.json, results.md and return-curve plots.

Per (task, method): skill success (Wilson 95% CI), final return (t 95% CI), termination
time in episodes (episodes used until success, the budget when never successful), and
Euclidean (cm) / angular (deg) displacement of the updated means, beside the paper's;
then the pre-registered comparison (docs/algorithms.md §10.8): the primary metric, robot
executions to physical success, per (task, method), and the paired tests of every pair
of methods (:mod:`kflog.app.experiment.stats`).
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from kflog.app.experiment.config import ALL_METHODS, ExperimentConfig
from kflog.app.experiment.paper import PAPER_EXPERT, PAPER_EXPERT_AVG, PAPER_NAIVE_AVG
from kflog.app.experiment.stats import (
    Interval,
    format_tests,
    mean_ci,
    scored,
    tests_of,
    wilson,
)

RESULT_FIELDS = {
    "success": "skill success after repair: the simulator's physical test (bool)",
    "subgoal_success": "the method's own test: the sub-goal assessment finds no failure (bool)",
    "episodes": "episodes the method ran before it stopped: its own end test passed (the "
                "sub-goal assessment, or kflog's goal-return stop), or every failed sub-goal "
                "used its budget or was left; 0 when the perturbed skill already passes the "
                "method's test (docs/algorithms.md §10.6)",
    "episodes_to_task_success": "evaluation only: the first episode after which the mean "
                                "skill passes the simulator's physical test (0: before any "
                                "update); null when it never does",
    "task_success_per_episode": "the physical test of the mean skill after each episode, "
                                "from episode 0 (list of bool)",
    "final_return": "return of the final mean skill, 250 r_T (the last step's reward), "
                    "normalised to [0, 250]",
    "initial_return": "return of the perturbed skill before any update, 250 r_T",
    "cumulative_return": "the paper's cumulative reward of the final mean skill: "
                         "250 * mean_t r_t, in [0, 250]",
    "initial_cumulative_return": "the same of the perturbed skill before any update",
    "perturb": "the perturbation, as --perturb text ('paper', 'none' or K:dx,dy,dz;...)",
    "returns_per_episode": "return of the mean skill after each episode (list)",
    "euclidean_displacement_cm": "distance of the updated means from their initial values (cm)",
    "angular_displacement_deg": "angle between the updated and initial orientations (deg)",
    "wall_seconds": "wall time of the run (s)",
    "rules": "the repair loop's rule preset, 'kflog' or 'paper' (docs/algorithms.md §9.3)",
    "reset": "how rollouts reached their window: 'snapshot' or 'replay' (kflog.robot)",
    "robot": "what ran the skill (SessionInfo.robot)",
    "rollouts_per_episode": "K, rollouts per episode the run had",
    "rollouts_run": "rollouts each episode ran (K, or fewer when the lean rules accepted one)",
    "max_episodes": "the run's episode budget per sub-goal",
    "camera_noise": "the simulated camera's depth noise (m, std at 1 m; 0 noise-free)",
    "executions": "every robot execution the run made: 1 + episodes (K + 1) (the first "
                  "execution, then K rollouts and one mean execution per episode)",
    "executions_to_task_success": "executions up to and including the first mean execution "
                                  "that passes the physical test, 1 + e (K + 1); null when "
                                  "none does",
    "execution_budget": "most executions the run could make on the sub-goals of its first "
                        "assessment: 1 + max_episodes * len(initial_pairs) * (K + 1)",
    "primary_executions": "the primary metric (docs/algorithms.md §10.8): "
                          "executions_to_task_success, or max(execution_budget, executions) "
                          "+ 1 for a run that never passes the physical test",
}


def load_runs(out: Path, suite: str) -> tuple[list[dict], list[dict]]:
    """Return (run results, case records) found below ``out/runs/<suite>``."""
    root = out / "runs" / suite
    runs, cases = [], []
    for p in sorted(root.glob("*/s*/*.json")):
        data = json.loads(p.read_text())
        if p.name == "case.json":
            cases.append(data)
        elif p.stem in ALL_METHODS:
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
        "cumulative": mean_ci([r.get("cumulative_return", np.nan) for r in runs]),
        "to_success": _to_success(runs),
        "euc": mean_ci([r.get("euclidean_displacement_cm", np.nan) for r in runs]),
        "ang": mean_ci([r.get("angular_displacement_deg", np.nan) for r in runs]),
        "wall": mean_ci([r.get("wall_seconds", np.nan) for r in runs]),
    }


def _to_success(runs: list[dict]) -> Interval:
    """Mean episodes to physical success over the runs that reach it (NaN when none or
    when the runs predate the field)."""
    vals = [r["episodes_to_task_success"] for r in runs
            if r.get("episodes_to_task_success") is not None]
    return mean_ci(vals) if vals else mean_ci([np.nan])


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
    head = ("| task | method | n | success % | paper | assessed % | return 250 r_T "
            "| cum. return | paper | episodes (method's stop) | paper "
            "| episodes to phys. success | euc. cm | ang. deg |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for task in [*tasks, "all"]:
        for method in _methods(runs):
            g = groups.get((task, method), [])
            if not g:
                continue
            s = summarise(g)
            p = _paper(suite, task, method)
            ps = [f"{v:g}" for v in p] if p else ["-"] * 3
            rows.append(
                f"| {task} | {method} | {len(g)} | {s['success'].fmt(100, 0)} | {ps[0]} | "
                f"{s['assessed'].fmt(100, 0)} | "
                f"{s['return'].fmt(1, 0)} | {s['cumulative'].fmt(1, 0)} | {ps[1]} | "
                f"{s['episodes'].fmt(1, 1)} | {ps[2]} | {s['to_success'].fmt(1, 1)} | "
                f"{s['euc'].fmt(1, 1)} | {s['ang'].fmt(1, 1)} |"
            )
    return head + "\n".join(rows) + "\n"


def _methods(runs: list[dict]) -> list[str]:
    """The methods of ``runs``, in the order of :data:`ALL_METHODS` (unknown ones last)."""
    seen = list(dict.fromkeys(r["method"] for r in runs))
    return [m for m in ALL_METHODS if m in seen] + [m for m in seen if m not in ALL_METHODS]


def primary_table(runs: list[dict], tasks: list[str]) -> str:
    """Markdown table of the primary metric per (task, method): its median and quartiles,
    the runs that never pass the physical test (counted at their budget + 1), and the mean
    of every execution the runs made. ``runs`` must be scored
    (:func:`kflog.app.experiment.stats.scored`)."""
    groups = _group(runs)
    head = ("| task | method | n | executions to phys. success, median [q1, q3] "
            "| never succeed | executions made, mean [95% CI] |\n|---|---|---|---|---|---|\n")
    rows = []
    for task in [*tasks, "all"]:
        for method in _methods(runs):
            g = groups.get((task, method), [])
            vals = [r["primary_executions"] for r in g if r.get("primary_executions") is not None]
            if not g:
                continue
            q = (f"{np.median(vals):g} [{np.percentile(vals, 25):g}, "
                 f"{np.percentile(vals, 75):g}]") if vals else "-"
            never = sum(r.get("executions_to_task_success") is None for r in g)
            rows.append(f"| {task} | {method} | {len(g)} | {q} | {never} | "
                        f"{mean_ci([r['executions'] for r in g]).fmt(1, 1)} |")
    return head + "\n".join(rows) + "\n"


def head_to_head(tests) -> str:
    """One line per paired test: seed for seed, on how many cases A needed fewer, as many
    or more robot executions to physical success than B (no tie-break)."""
    return "".join(f"Seed for seed ({t.sweep}): {t.a} ahead on {t.ahead}, tied on {t.tied}, "
                   f"behind on {t.behind} cases against {t.b}.\n" for t in tests)


def seed_for_seed(runs: list[dict], max_episodes: int | None = None, sweep: str = "") -> str:
    """:func:`head_to_head` of every pair of the methods of ``runs`` (result dicts with
    ``case`` and ``method``; ``max_episodes`` for runs that do not carry their budget)."""
    return head_to_head(tests_of({sweep or "sweep": (runs, max_episodes)}))


def _curve(run: dict, with_start: bool) -> list[float]:
    """Mean-skill return per episode, from episode 0 (the perturbed skill) ``with_start``."""
    after = [float(v) for v in run.get("returns_per_episode") or []]
    return ([float(run["initial_return"])] if with_start else []) + after


def returns_figure(runs: list[dict], tasks: list[str]):
    """The figure of :func:`plot_returns` (a ``matplotlib.figure.Figure``, not saved).

    Per task, the mean and one standard deviation over seeds of each method's mean-skill
    return per episode, episode 0 being the perturbed skill. The band is clipped to the
    return's range [0, ``RETURN_SCALE``] and episodes are integer ticks.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from learners.reward import RETURN_SCALE

    groups = _group(runs)
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.2), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        for method in _methods(runs):
            group = groups.get((task, method), [])
            with_start = all(r.get("initial_return") is not None for r in group)
            curves = [c for r in group if (c := _curve(r, with_start))]
            if not curves:
                continue
            n = max(len(c) for c in curves)
            # a run that stopped early keeps its last return (it is done)
            arr = np.array([c + [c[-1]] * (n - len(c)) for c in curves], dtype=float)
            x = np.arange(n) + (0 if with_start else 1)
            m, s = arr.mean(0), arr.std(0)
            (line,) = ax.plot(x, m, label=method, marker="o", markersize=3)
            lo, hi = np.clip(m - s, 0.0, RETURN_SCALE), np.clip(m + s, 0.0, RETURN_SCALE)
            ax.fill_between(x, lo, hi, alpha=0.25, color=line.get_color())
        ax.set_title(task)
        ax.set_xlabel("episode (0: perturbed skill)")
        ax.set_ylabel(f"return [0, {RETURN_SCALE:g}]")
        ax.set_ylim(-0.03 * RETURN_SCALE, 1.05 * RETURN_SCALE)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
    fig.tight_layout()
    return fig


def plot_returns(runs: list[dict], tasks: list[str], path: Path) -> None:
    """Return of the mean skill per episode, mean and one std per method (paper Fig. 4)."""
    import matplotlib.pyplot as plt

    fig = returns_figure(runs, tasks)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _segments_text(segments: list[float] | None) -> str:
    """`` (3 invocations: 10 + 20 + 5 s)`` for a resumed sweep, else nothing."""
    if not segments or len(segments) < 2:
        return ""
    return f" ({len(segments)} invocations: {' + '.join(f'{s:.0f}' for s in segments)} s)"


def write_report(out: Path, config: ExperimentConfig, command: str, wall_seconds: float,
                 crashed: list[str], wall_segments: list[float] | None = None) -> Path:
    """Write results.md, results.json and the plot; return the path of results.md.

    ``wall_seconds`` is the sweep's total wall time; ``wall_segments``, when given, that of
    each invocation that worked on ``out`` (a resumed sweep has several; they sum to it).
    """
    runs, cases = load_runs(out, config.suite)
    runs = [scored(r, config.max_episodes) for r in runs]
    sweep = f"{out.name or out.resolve().name}/{config.suite}"
    tests = tests_of({sweep: (runs, config.max_episodes)}, list(config.methods))
    tasks = [t for t in config.tasks if any(r["task"] == t for r in runs)] or list(config.tasks)
    if runs:
        plot_returns(runs, tasks, out / f"returns_{config.suite}.png")
    excluded = [c for c in cases if c.get("excluded")]
    md = [f"# kflog results: {config.suite} suite\n\n",
          f"Command: `{command}`  \nMethods: {', '.join(config.methods)}; camera noise: "
          f"{config.camera_noise:g} m at 1 m  \nRules: {config.rules}; reset: {config.reset}; "
          f"perturbation: {config.perturbation if config.suite == 'expert' else 'none'}; episode "
          f"budget per sub-goal: {config.max_episodes}  \nWall time: {wall_seconds:.0f} s"
          f"{_segments_text(wall_segments)}  \n"
          f"Runs: {len(runs)}; cases excluded: {len(excluded)}; crashed: {len(crashed)}\n\n",
          "Ours: simulation, 95% confidence intervals in brackets; success is the simulator's "
          "physical test, assessed is the method's own test (the sub-goal assessment). "
          "Return is 250 r_T of the final mean skill, cum. return the paper's cumulative "
          "reward (250 mean_t r_t); episodes are those the method ran until its own stop, "
          "episodes to phys. success the first episode after which the physical test passes "
          "(mean over the runs that reach it; evaluation only). "
          "Paper: real robot, 5 repeats.\n\n",
          results_table(config.suite, runs, tasks), "\n",
          "## Primary metric: robot executions to physical success\n\n"
          "Every rollout and every mean-skill execution counts, from the first execution "
          "(1) to the first mean execution that passes the physical test (1 + e (K + 1) "
          "after episode e); a run that never passes counts its budget plus one, "
          "max(1 + max_episodes * P * (K + 1), executions) + 1 with P the sub-goals of its "
          "first assessment (docs/algorithms.md §10.8).\n\n",
          primary_table(runs, tasks), "\n",
          "Paired tests on the primary metric (cases both methods ran): Wilcoxon signed-rank, "
          "two-sided, Holm-corrected over the pairs of this sweep (a report over several "
          "sweeps: `kflog compare --within DIR...`); median paired difference A - B with a "
          "seeded bootstrap 95% CI (negative: A needs fewer executions).\n\n",
          format_tests(tests) if tests else "(fewer than two methods: no test)\n", "\n",
          head_to_head(tests)]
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
        "perturbation": config.perturbation, "methods": list(config.methods),
        "camera_noise": config.camera_noise, "method_settings": config.method_settings,
        "max_episodes": config.max_episodes,
        "tests": [t.to_json() for t in tests],
        "command": command, "wall_seconds": wall_seconds, "wall_segments": wall_segments,
        "fields": RESULT_FIELDS, "runs": runs, "cases": cases, "crashed": crashed,
    }
    (out / "results.json").write_text(json.dumps(summary, indent=2, sort_keys=True))
    return out / "results.md"
