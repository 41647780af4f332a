"""Choose each method's settings, and the shared rules, by one documented sweep (issue 16).

The protocol (docs/algorithms.md §10.7):

1. Tuning cases: the expert suite on seeds no reported table uses (default 800-801), on
   close-box-1, open-box-2 and open-drawer (close-box-2's expert skills fail the skill
   check under the shared executor, so it has no case), with the given perturbation
   protocol (default: the paper's). The demonstrations and skill of a case are made once
   and shared by every configuration (the case folder is copied), so configurations
   differ only in the repair.
2. Per method, one setting at a time: each value of its grid (the library default times
   0.5, 1 and 2; K in 4, 6, 8), the others at their defaults. BO-PI2 has two settings
   more (UCB alpha, candidates N). The chosen value of a setting is the one with the
   highest physical success, then the fewest robot executions to physical success, then
   the fewest executions (an episode is K rollouts and one mean-skill execution, so a
   larger K is charged for its rollouts). A value other than the default must need at
   least 10 % fewer executions to physical success, with no lower success; otherwise
   the default stays (a handful of tuning cases cannot tell smaller gaps from noise).
   When more than one setting of a method changed, the changes are run together, and
   kept together only if the combination passes the same test against the defaults;
   otherwise only the single change that scored best is kept (settings chosen one at a
   time on a handful of cases need not add up).
3. Shared rules: both methods, each with its chosen settings, under ``--rules kflog``
   and ``--rules paper``; the preset with the higher success summed over both methods
   (then fewer episodes) is the shared one.

Writes ``OUT/tuning.json`` (every run's raw result, the grids and the choices) and
prints markdown tables. Example (about 1 h on 2 cores)::

    .venv/bin/python benchmarks/tune_methods.py --out tuning/ --jobs 2
    .venv/bin/python benchmarks/tune_methods.py --out tuning/ --report-only

After a change to one method, ``--methods bo-pi2 --keep docs/results/tuning.json``
tunes that method again and keeps the other's runs and choices (step 3 runs both).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from kflog.app.experiment import ExperimentConfig, run_sweep
from kflog.app.experiment.config import METHODS
from kflog.app.experiment.report import load_runs
from kflog.app.experiment.stats import mean_ci, wilson

#: Multipliers of a float setting's default tried by the sweep.
SCALES = (0.5, 1.0, 2.0)
#: Rollouts per episode K tried.
K_VALUES = (4, 6, 8)


def defaults() -> dict[str, dict[str, float]]:
    """The library defaults of every method's settings."""
    from learners.policy_search import ALPHA, N_CANDIDATES, SearchConfig

    c = SearchConfig()
    shared = {"position_std": c.position_std, "h": c.h,
              "rollouts_per_episode": c.rollouts_per_episode}
    return {"bo-pi2": {**shared, "alpha": ALPHA, "candidates": N_CANDIDATES},
            "pi2-es-cov": dict(shared)}


def grid(name: str, default: float) -> list[float]:
    """Values of one setting the sweep tries."""
    if name == "rollouts_per_episode":
        return [float(k) for k in K_VALUES]
    if name == "candidates":
        return [float(max(1, round(default * s))) for s in SCALES]
    return [default * s for s in SCALES]


def executions_per_episode(run: dict) -> int:
    """Robot executions of one episode of ``run``: its K rollouts and the mean skill."""
    from learners.policy_search import SearchConfig

    k = run.get("settings", {}).get("rollouts_per_episode",
                                    SearchConfig().rollouts_per_episode)
    return int(k) + 1


def score(runs: list[dict]) -> tuple[float, float, float]:
    """(success rate, -mean executions to physical success, -mean executions): higher wins.

    Costs are counted in robot executions (episodes x (K + 1)), not episodes, so that a
    larger K, which buys fewer episodes with more rollouts each, is not favoured for it.
    A run that never passes the physical test counts its whole run plus one episode.
    """
    if not runs:
        return (-1.0, 0.0, 0.0)
    ok = sum(bool(r["success"]) for r in runs) / len(runs)
    to = [(r["episodes_to_task_success"] if r.get("episodes_to_task_success") is not None
           else r["episodes"] + 1) * executions_per_episode(r) for r in runs]
    used = [r["episodes"] * executions_per_episode(r) for r in runs]
    return (ok, -sum(to) / len(to), -sum(used) / len(used))


#: A value other than the default is chosen only if it needs this fraction fewer
#: executions to physical success (with no lower success): smaller gaps on a handful of
#: tuning cases are noise.
MIN_GAIN = 0.1


def choose(default: float, scored: list[tuple[float, tuple[float, float, float]]]) -> float:
    """The value of one setting the sweep keeps (module docstring, step 2)."""
    base = dict(scored)[default]
    best, best_score = default, base
    for value, sc in scored:
        better = sc[0] > best_score[0] or (
            sc[0] == best_score[0] and -sc[1] < (1 - MIN_GAIN) * -base[1] and sc[1] > best_score[1])
        if value != default and better:
            best, best_score = value, sc
    return best


def copy_cases(src: Path, dst: Path) -> None:
    """Share the cases prepared in the sweep folder ``src`` with the one in ``dst``: their
    case.json and skill.json (a case with a case.json is not prepared again)."""
    for case_dir in sorted(src.glob("runs/*/*/s*")):
        to = dst / case_dir.relative_to(src)
        if not (to / "case.json").exists():
            to.mkdir(parents=True, exist_ok=True)
            for f in ("case.json", "skill.json"):
                shutil.copy2(case_dir / f, to / f)


def _run(base: Path, name: str, config: ExperimentConfig, jobs: int) -> list[dict]:
    """Run one configuration in ``base/name`` (sharing the prepared cases); its runs."""
    out = base / name
    copy_cases(base / "_cases", out)
    run_sweep(config, out, jobs=jobs, show_progress=True)
    return load_runs(out, config.suite)[0]


def _combined(method: str, picked: dict[str, float], library: dict[str, float],
              singles: list, base: ExperimentConfig, args: argparse.Namespace,
              results: dict) -> dict[str, float]:
    """Step 2b: settings chosen one at a time are kept together only if together they
    pass the same test against the defaults (module docstring); otherwise the single
    change that scored best is kept alone."""
    changed = {k: v for k, v in picked.items() if v != library[k]}
    if len(changed) <= 1:
        return picked
    tag = f"{method}/combined"
    config = ExperimentConfig(**{**vars(base), "methods": (method,),
                                 "method_settings": {method: changed}})
    runs = (load_runs(args.out / tag, "expert")[0] if args.report_only
            else _run(args.out, tag, config, args.jobs))
    results["settings"][tag] = runs
    default_score = score(results["settings"][f"{method}/defaults"])
    together = score(runs)
    print(f"| {method} | combined {json.dumps(changed)} | | {len(runs)} | | | | "
          f"{-together[1]:.1f} |")
    if choose(0.0, [(0.0, default_score), (1.0, together)]) == 1.0:
        return picked
    # the one change with the fewest executions to physical success, alone
    name, value, _ = max(((n, v, sc) for n, v, scored in singles if v != library[n]
                          for val, sc in scored if val == v), key=lambda t: t[2])
    results.setdefault("combination_rejected", {})[method] = {
        "settings": changed, "executions_to_success": -together[1],
        "defaults_executions_to_success": -default_score[1], "kept": {name: value}}
    return {**library, name: value}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seeds", type=int, nargs="+", default=[800, 801])
    p.add_argument("--tasks", nargs="+", default=["close-box-1", "open-box-2", "open-drawer"])
    p.add_argument("--perturbation", choices=["paper", "random"], default="paper")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--report-only", action="store_true", help="tabulate finished runs only")
    p.add_argument("--methods", nargs="+", choices=list(METHODS), default=list(METHODS),
                   help="tune these methods' settings again (step 2); the others' runs and "
                        "choices come from --keep")
    p.add_argument("--keep", type=Path, default=None,
                   help="an earlier tuning.json: the step-2 runs and choices of the methods "
                        "not in --methods (step 3 always runs both)")
    args = p.parse_args()
    kept = json.loads(args.keep.read_text()) if args.keep is not None else None
    if set(args.methods) != set(METHODS) and kept is None:
        p.error("--methods without every method needs --keep (the others' choices)")
    base = ExperimentConfig(suite="expert", tasks=tuple(args.tasks), seeds=tuple(args.seeds),
                            perturbation=args.perturbation)
    if not args.report_only:  # demos, skill, check and perturbation of every case, once
        run_sweep(ExperimentConfig(**{**vars(base), "methods": ()}), args.out / "_cases",
                  jobs=args.jobs, show_progress=True)
    results: dict = {"seeds": args.seeds, "tasks": args.tasks,
                     "perturbation": args.perturbation, "scales": SCALES, "k_values": K_VALUES,
                     "settings": {}, "chosen": {}, "rules": {}}
    chosen: dict[str, dict[str, float]] = {}
    best_single: dict[str, list] = {}
    print("| method | setting | value | runs | success % | episodes to phys. success "
          "| episodes | executions to phys. success |\n|---|---|---|---|---|---|---|---|")
    for method, settings in defaults().items():
        if method not in args.methods:  # kept from an earlier sweep
            chosen[method] = kept["chosen"][method]
            results["settings"].update({tag: runs for tag, runs in kept["settings"].items()
                                        if tag.startswith(f"{method}/")})
            results.setdefault("kept", {})[method] = str(args.keep)
            continue
        chosen[method] = {}
        for name, default in settings.items():
            scored: list[tuple[float, tuple[float, float, float]]] = []
            for value in grid(name, default):
                # the default value of every setting is one run: the method's defaults
                tag = f"{method}/defaults" if value == default else f"{method}/{name}={value:g}"
                values = {} if value == default else {method: {name: value}}
                config = ExperimentConfig(**{**vars(base), "methods": (method,),
                                             "method_settings": values})
                if tag in results["settings"]:
                    runs = results["settings"][tag]
                elif args.report_only:
                    runs = load_runs(args.out / tag, "expert")[0]
                else:
                    runs = _run(args.out, tag, config, args.jobs)
                sc = score(runs)
                results["settings"][tag] = runs
                ok = wilson(sum(bool(r["success"]) for r in runs), len(runs))
                to = mean_ci([float("nan") if r.get("episodes_to_task_success") is None
                              else r["episodes_to_task_success"] for r in runs])
                ep = mean_ci([r["episodes"] for r in runs])
                print(f"| {method} | {name} | {value:g} | {len(runs)} | {ok.fmt(100, 0)} | "
                      f"{to.fmt(1, 1)} | {ep.fmt(1, 1)} | {-sc[1]:.1f} |")
                scored.append((value, sc))
            chosen[method][name] = choose(default, scored)
            best_single.setdefault(method, []).append((name, chosen[method][name], scored))
        chosen[method] = _combined(method, chosen[method], settings, best_single[method],
                                   base, args, results)
    results["chosen"] = chosen
    print("\n| rules | method | runs | success % | episodes |\n|---|---|---|---|---|")
    totals = {}
    for rules in ("kflog", "paper"):
        tag = f"rules={rules}"
        config = ExperimentConfig(**{**vars(base), "methods": METHODS, "rules": rules,
                                     "method_settings": chosen})
        runs = (load_runs(args.out / tag, "expert")[0] if args.report_only
                else _run(args.out, tag, config, args.jobs))
        results["rules"][rules] = runs
        totals[rules] = (sum(bool(r["success"]) for r in runs),
                         -sum(r["episodes"] for r in runs))
        for method in METHODS:
            rs = [r for r in runs if r["method"] == method]
            ok = wilson(sum(bool(r["success"]) for r in rs), len(rs))
            print(f"| {rules} | {method} | {len(rs)} | {ok.fmt(100, 0)} | "
                  f"{mean_ci([r['episodes'] for r in rs]).fmt(1, 1)} |")
    results["shared_rules"] = max(totals, key=lambda k: (totals[k], k == "kflog"))
    print(f"\nchosen settings: {json.dumps(chosen)}; shared rules: {results['shared_rules']}")
    (args.out / "tuning.json").write_text(json.dumps(results, indent=2, sort_keys=True))


if __name__ == "__main__":
    main()
