"""``kflog compare``: the pre-registered paired tests between methods or results folders.

The same table as a sweep's results.md (docs/algorithms.md §10.8), from one or more
results folders (or their results.json), so old results can be re-scored and several
sweeps put under one Holm correction.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from kflog.errors import InputError

EXAMPLE = """\
examples:
  kflog experiment --suite expert --seeds 10 --jobs 2 --out results/   # ~17 min on 2 cores
  kflog compare results/                  # every pair of methods of one sweep
  kflog compare results/ --power --json   # and the cases needed for a 20% difference

Two folders compare each method they share, A:method against B:method, case by case
(e.g. the same sweep under --rules kflog and --rules paper: kflog compare kflog/ paper/).
--within tests the pairs of methods inside each folder instead, all under one Holm
correction (the headline report: kflog compare --within paper/ random/ equal/).
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``compare`` subcommand."""
    from kflog.app.experiment.protocol import ALPHA, EFFECT, POWER

    p = sub.add_parser(
        "compare", help="paired tests of methods or results folders (executions to success)",
        description="Compare the methods of a results folder, or two results folders case by "
        "case, on the primary metric (robot executions to physical success; a run that never "
        "succeeds counts its budget plus one): Wilcoxon signed-rank, Holm-corrected, median "
        "paired difference with a bootstrap 95% CI, seed-for-seed counts; --power sizes a "
        "sweep from them as a pilot.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("folders", nargs="+", type=Path, metavar="DIR",
                   help="results folders of kflog experiment (or their results.json)")
    p.add_argument("--methods", default=None, metavar="M1,M2,...",
                   help="only these methods, in this order (default: every method found)")
    p.add_argument("--within", action="store_true",
                   help="pair the methods inside each folder (the default with one folder), "
                        "not the folders against each other")
    p.add_argument("--power", action="store_true",
                   help=f"also print the cases needed to detect a {EFFECT * 100:g}%% "
                        f"difference of the primary metric with {POWER * 100:g}%% power at "
                        f"alpha {ALPHA:g}, from each test as a pilot")
    p.add_argument("--json", action="store_true", help="print the tests as one JSON object")
    p.set_defaults(func=run)


def load_sweep(path: Path) -> tuple[str, list[dict], int | None]:
    """(label, runs, episode budget per sub-goal) of a results folder or results.json.

    A folder's results.json is read when it exists (so a report made by an older version
    is re-scored from its runs), else its runs/ and config.json.
    """
    from kflog.app.experiment.config import ExperimentConfig
    from kflog.app.experiment.report import load_runs

    file = path if path.is_file() else path / "results.json"
    if file.is_file():
        try:
            data = json.loads(file.read_text())
        except json.JSONDecodeError as exc:
            raise InputError(f"{file}: not JSON ({exc})") from None
        if not isinstance(data, dict) or "runs" not in data:
            raise InputError(f"{file}: not a results.json of kflog experiment (no 'runs')")
        folder = file.parent
        return (f"{folder.name}/{data.get('suite', '?')}", list(data["runs"]),
                data.get("max_episodes"))
    config = path / "config.json"
    if not config.is_file():
        raise InputError(f"{path}: neither results.json nor config.json: not a results "
                         "folder of kflog experiment")
    cfg = ExperimentConfig.from_json(config.read_text())
    runs, _ = load_runs(path, cfg.suite)
    return f"{path.name}/{cfg.suite}", runs, cfg.max_episodes


def _methods_arg(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [t.strip().lower().replace("_", "-") for t in text.split(",") if t.strip()]
    if len(names) < 1:
        raise InputError(f"--methods {text!r}: give a comma list of methods")
    return names


def collect_tests(folders: list[Path], methods: list[str] | None, within: bool):
    """The tests of ``kflog compare`` (with Holm's correction over all of them)."""
    from kflog.app.experiment.stats import pair_test, tests_of, with_holm

    sweeps = [load_sweep(f) for f in folders]
    labels = [s[0] for s in sweeps]
    if len(set(labels)) != len(labels):  # two folders of the same name
        sweeps = [(f"{f}", *s[1:]) for f, s in zip(folders, sweeps, strict=True)]
    if len(sweeps) == 1 or within:
        return tests_of({label: (runs, budget) for label, runs, budget in sweeps}, methods)
    if len(sweeps) != 2:
        raise InputError(f"comparing folders against each other takes two (got "
                         f"{len(sweeps)}); add --within to test the methods inside each")
    (la, ra, ba), (lb, rb, bb) = sweeps
    have = [[r["method"] for r in runs] for runs in (ra, rb)]
    shared = [m for m in dict.fromkeys(have[0]) if m in have[1]]
    if methods is not None:
        shared = [m for m in methods if m in shared]
    if not shared:
        raise InputError(f"{folders[0]} and {folders[1]} share no method (they ran "
                         f"{sorted(set(have[0]))} and {sorted(set(have[1]))})")
    tests = []
    for m in shared:
        a = [{**r, "max_episodes": r.get("max_episodes", ba)} for r in ra if r["method"] == m]
        b = [{**r, "max_episodes": r.get("max_episodes", bb)} for r in rb if r["method"] == m]
        tests.append(pair_test(f"{la} vs {lb}", f"{la}:{m}", f"{lb}:{m}", a, b))
    return with_holm(tests)


def run(args: argparse.Namespace) -> int:
    """Print the tests (and the power plans)."""
    from kflog.app.experiment.stats import format_tests, power_plan

    for f in args.folders:
        if not f.exists():
            raise InputError(f"{f}: no such results folder")
    tests = collect_tests(args.folders, _methods_arg(args.methods), args.within)
    if not tests:
        raise InputError("nothing to compare: fewer than two methods with runs (give two "
                         "folders, or a folder whose sweep ran two methods or more)")
    plans: list[dict | str] = []
    if args.power:
        for t in tests:
            try:
                plans.append(power_plan(t).to_json())
            except ValueError as exc:
                plans.append(f"{t.a} vs {t.b}: {exc}")
    if args.json:
        out = {"tests": [t.to_json() for t in tests]}
        if args.power:
            out["power"] = plans
        print(json.dumps(out, indent=2))
        return 0
    print(format_tests(tests))
    for t in tests:
        print(f"Seed for seed ({t.sweep}): {t.a} ahead on {t.ahead}, tied on {t.tied}, "
              f"behind on {t.behind} cases against {t.b}.")
    for t, plan in zip(tests, plans, strict=False):
        if isinstance(plan, str):
            print(f"power: {plan}")
            continue
        print(f"power: {t.a} vs {t.b}: {plan['n']} paired cases to detect "
              f"{plan['effect']:.0%} of {t.b}'s mean ({plan['reference_mean']:.1f} executions, "
              f"delta {plan['delta']:.1f}) with {plan['power']:.0%} power at alpha "
              f"{plan['alpha']:g} (pilot n {plan['pilot_n']}, sd of the differences "
              f"{plan['sd']:.1f}; simulated power at that n "
              f"{plan['simulated_power']:.2f})")
    return 0
