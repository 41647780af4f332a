"""Run a sweep of cases in parallel, resumably, isolating crashes.

Every case runs in its own worker process (``python -m kflog.app.experiment.worker``), so a
crash, even a segfault in the simulator, is reported and does not stop the others. A
case's method is finished once its ``<method>.json`` exists; re-running the same command
skips finished work. ``--backend ray`` runs the same worker function as Ray tasks.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from kflog.app.experiment.config import JOBS, Backend, Case, ExperimentConfig
from kflog.errors import InputError


@dataclass(frozen=True)
class CaseOutcome:
    """What happened to one case in this invocation."""

    case: Case
    status: str  # "done", "skipped" (already finished), "crashed"
    seconds: float
    detail: str = ""


def cases_of(config: ExperimentConfig) -> list[Case]:
    """Every case of the sweep, in a stable order."""
    return [Case(config.suite, t, s) for t in config.tasks for s in config.seeds]


def is_finished(case: Case, config: ExperimentConfig, out: Path) -> bool:
    """True when every method of ``case`` has a result, or the case was excluded."""
    d = case.directory(out)
    meta = d / "case.json"
    if meta.exists():
        try:
            if json.loads(meta.read_text()).get("excluded"):
                return True
        except json.JSONDecodeError:
            return False
    return all((d / f"{m}.json").exists() for m in config.methods)


def prepare_output(config: ExperimentConfig, out: Path) -> None:
    """Create ``out`` and store the config; refuse to resume with a different one."""
    out.mkdir(parents=True, exist_ok=True)
    cfg = out / "config.json"
    if cfg.exists():
        old = ExperimentConfig.from_json(cfg.read_text())
        same = {k: v for k, v in vars(old).items() if k not in ("tasks", "seeds")}
        new = {k: v for k, v in vars(config).items() if k not in ("tasks", "seeds")}
        if same != new:
            raise InputError(
                f"{cfg}: this results directory was made with other settings "
                f"({old.to_json()}); use another --out or the same settings"
            )
        merged = ExperimentConfig(
            **{
                **vars(config),
                "tasks": tuple(dict.fromkeys(old.tasks + config.tasks)),
                "seeds": tuple(sorted(set(old.seeds) | set(config.seeds))),
            }
        )
        cfg.write_text(merged.to_json())
    else:
        cfg.write_text(config.to_json())


def worker_env(jobs: int) -> dict[str, str]:
    """Environment of a worker: native thread pools sized to this worker's share of cores.

    numpy/scipy (OpenBLAS), scikit-learn and open3d (OpenMP) otherwise each start one
    thread per core in every worker, and ``--jobs 2`` on 2 cores ran slower than 1.
    """
    threads = str(max(1, (os.cpu_count() or 1) // max(1, jobs)))
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, threads)
    return env


def _run_subprocess(case: Case, out: Path, jobs: int) -> CaseOutcome:
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "kflog.app.experiment.worker", str(out), case.suite, case.task,
           str(case.seed)]
    log = case.directory(out) / "worker.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as fh:
        proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, check=False,
                              env=worker_env(jobs))
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = log.read_text(errors="replace").strip().splitlines()[-1:] or [""]
        return CaseOutcome(case, "crashed", dt, f"exit {proc.returncode}: {tail[0]} (see {log})")
    return CaseOutcome(case, "done", dt)


def _run_ray(cases: list[Case], out: Path, on_done: Callable[[CaseOutcome], None]) -> None:
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - depends on the optional extra
        msg = "--backend ray needs the optional extra: pip install 'kflog[ray]'"
        raise InputError(msg) from exc
    from kflog.app.experiment.worker import run_case_safely

    if not ray.is_initialized():
        ray.init(include_dashboard=False, log_to_driver=False)
    remote = ray.remote(run_case_safely)
    pending = {remote.remote(str(out), c.suite, c.task, c.seed): c for c in cases}
    t0 = time.perf_counter()
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            case = pending.pop(ref)
            try:
                err = ray.get(ref)
                status = "crashed" if err else "done"
            except Exception as exc:  # noqa: BLE001 - a crashed task is reported, not raised
                status, err = "crashed", repr(exc)
            on_done(CaseOutcome(case, status, time.perf_counter() - t0, err or ""))


def run_sweep(
    config: ExperimentConfig,
    out: Path,
    *,
    jobs: int = JOBS,
    backend: Backend = "local",
    progress: bool = True,
) -> list[CaseOutcome]:
    """Run every unfinished case of ``config``, writing results below ``out``.

    Returns the outcome of each case (finished ones as ``skipped``).
    """
    prepare_output(config, out)
    all_cases = cases_of(config)
    todo = [c for c in all_cases if not is_finished(c, config, out)]
    outcomes = [CaseOutcome(c, "skipped", 0.0) for c in all_cases if c not in todo]
    bar = tqdm(total=len(all_cases), initial=len(outcomes), desc="sweep", unit="case",
               disable=not progress)

    def done(o: CaseOutcome) -> None:
        outcomes.append(o)
        bar.set_postfix_str(f"{o.case.name} {o.status} {o.seconds:.0f}s")
        bar.update(1)
        if o.status == "crashed":
            tqdm.write(f"case {o.case.name} crashed: {o.detail}")

    if backend == "ray":
        _run_ray(todo, out, done)
    else:
        _run_local(todo, out, jobs, done)
    bar.close()
    return outcomes


def _run_local(
    cases: Iterable[Case], out: Path, jobs: int, on_done: Callable[[CaseOutcome], None]
) -> None:
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = [pool.submit(_run_subprocess, c, out, jobs) for c in cases]
        for f in as_completed(futures):
            on_done(f.result())
