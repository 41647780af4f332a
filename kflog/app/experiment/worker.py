"""One case of a sweep, run in its own process: demos -> skill -> check -> repair per method.

``python -m kflog.app.experiment.worker OUT SUITE TASK SEED``. Files of the case (below
``OUT/runs/SUITE/TASK/sNNN``): ``demos/*.mcap``, ``skill.json``, ``learn.mcap``,
``case.json`` (skill check, exclusion), ``<method>.mcap`` (the improve log) and
``<method>.json`` (the run's result; written last, atomically, so it marks the run done).
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback
from pathlib import Path

from kflog.app.experiment.config import Case, ExperimentConfig


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
    os.replace(tmp, path)


def _prepare_skill(case: Case, config: ExperimentConfig, d: Path) -> dict:
    """Record, learn and check the skill of a case (once); return case.json's content."""
    meta_path = d / "case.json"
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        if (case.suite == "expert" and not meta["excluded"]
                and meta.get("perturbation", "paper") != config.perturbation):
            # a case prepared under the other protocol (its skill shared, e.g. by
            # benchmarks/ablation.py): draw this protocol's perturbation for it
            meta.update(perturbation=config.perturbation, **_perturbation(case, config, d))
            _write_json(meta_path, meta)
        return meta
    from kflog.app.pipeline import check_skill, learn_skill_from_logs, record_demonstrations

    t0 = time.perf_counter()
    teacher = "expert" if case.suite == "expert" else "naive"
    demos = record_demonstrations(
        task=case.task, teacher=teacher, n_demos=config.n_demos, seed=case.seed,
        out_dir=d / "demos", width=config.camera_width, height=config.camera_height,
        noise_std=config.camera_noise, show_progress=False,
        redo_failed=config.redo_failed_demos,
        overwrite=True,  # a case without case.json is redone from scratch (resume)
    )
    learn_skill_from_logs(demos, out=d / "skill.json", learn_log=d / "learn.mcap",
                          random_state=case.seed, overwrite=True)
    check = check_skill(d / "skill.json", task=case.task, seed=case.seed,
                        width=config.camera_width, height=config.camera_height,
                        noise_std=config.camera_noise)
    if case.suite == "expert":
        excluded = not check["success"]
        reason = "the learned skill fails before perturbation" if excluded else ""
    else:
        excluded = bool(check["success"])
        reason = "the learned skill already succeeds (the paper kept only failures)"
        reason = reason if excluded else ""
    meta = {"case": case.name, "suite": case.suite, "skill_success": check["success"],
            "skill_progress": check["progress"], "excluded": excluded, "reason": reason,
            "perturbation": config.perturbation if case.suite == "expert" else "none"}
    if case.suite == "expert" and not excluded:
        meta.update(_perturbation(case, config, d))
    meta["prepare_seconds"] = time.perf_counter() - t0
    _write_json(meta_path, meta)
    return meta


def _perturbation(case: Case, config: ExperimentConfig, d: Path) -> dict:
    """The case's perturbation (docs/algorithms.md §10.4): the paper's, or the first
    random draw that makes the skill fail; a case with no failing draw is excluded."""
    if config.perturbation == "paper":
        return {"perturb": "paper"}
    from kflog.execution.perturbation import draw_failing, paper_offsets, sim_fails
    from kflog.skill import load_skill

    drawn = draw_failing(paper_offsets(case.task), case.seed,
                         sim_fails(load_skill(d / "skill.json"), case.task, case.seed,
                                   width=config.camera_width, height=config.camera_height,
                                   noise_std=config.camera_noise))
    if drawn.offsets is None:
        return {"perturb": None, "perturbation_draws": drawn.draws, "excluded": True,
                "reason": f"no random perturbation of {drawn.draws} draws makes the skill fail"}
    return {"perturb": drawn.text, "perturbation_draws": drawn.draws}


def run_case(out: str | Path, suite: str, task: str, seed: int) -> None:
    """Run one case of the sweep stored in ``out`` (see module docstring)."""
    out = Path(out)
    config = ExperimentConfig.from_json((out / "config.json").read_text())
    case = Case(suite, task, int(seed))  # type: ignore[arg-type]
    d = case.directory(out)
    d.mkdir(parents=True, exist_ok=True)
    meta = _prepare_skill(case, config, d)
    if meta["excluded"]:
        return
    from kflog.app.pipeline import repair_skill

    perturb = meta.get("perturb") or ("paper" if suite == "expert" else "none")
    for method in config.methods:
        result_path = d / f"{method}.json"
        if result_path.exists():
            continue
        t0 = time.perf_counter()
        result = repair_skill(
            skill_path=d / "skill.json", task=task, method=method, seed=case.seed,
            perturb=perturb, out=d / f"{method}.mcap",
            width=config.camera_width, height=config.camera_height,
            max_episodes=config.max_episodes, rules=config.rules, reset=config.reset,
            overwrite=True,  # no <method>.json: the log is an unfinished run's (resume)
            settings=config.method_settings.get(method), noise_std=config.camera_noise,
        )
        result.update(case=case.name, suite=suite, task=task, seed=case.seed, method=method,
                      wall_seconds=time.perf_counter() - t0, log=f"{method}.mcap",
                      perturb=perturb)
        _write_json(result_path, result)


def run_case_safely(out: str, suite: str, task: str, seed: int) -> str | None:
    """Run a case; return None, or the traceback text when it failed (for Ray)."""
    try:
        run_case(out, suite, task, seed)
    except Exception:  # noqa: BLE001 - reported to the sweep, which goes on
        return traceback.format_exc()
    return None


def main(argv: list[str] | None = None) -> int:
    """Command-line entry of the worker process."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 4:
        print("usage: python -m kflog.app.experiment.worker OUT SUITE TASK SEED", file=sys.stderr)
        return 2
    from kflog.app.experiment.safety import die_with_parent

    die_with_parent()  # no orphan keeps writing the case when the sweep is killed
    err = run_case_safely(args[0], args[1], args[2], int(args[3]))
    if err:
        print(err, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
