"""The whole loop as library calls: record -> learn -> check -> repair -> view.

Each step reads and writes real files (logs, skill files), exactly as the CLI does, so
``make demo`` and ``kflog experiment`` exercise the same code a user runs by hand.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from kflog.constants import CAMERA_HEIGHT, CAMERA_NOISE_STD, CAMERA_WIDTH


def record_demonstrations(
    *, task: str, teacher: str, n_demos: int, seed: int, out_dir: str | Path,
    width: int = CAMERA_WIDTH, height: int = CAMERA_HEIGHT, show_progress: bool = True,
    redo_failed: int = 0, overwrite: bool = False, noise_std: float = CAMERA_NOISE_STD,
) -> list[Path]:
    """Record ``n_demos`` demonstrations in simulation; return their log paths.

    ``redo_failed``, ``overwrite``: see :func:`kflog.record.record_demonstrations`;
    ``noise_std``: the camera's depth noise (m at 1 m; 0 noise-free).
    """
    from kflog.progress_bar import progress_bar
    from kflog.record import record_demonstrations as _record
    from kflog.sim import CameraConfig

    with progress_bar(enabled=None if show_progress else False, total=n_demos,
                      desc=f"record {task}", unit="demo") as bar:
        results = _record(task, teacher, n_demos, seed, out_dir,
                          camera=CameraConfig(width=width, height=height,
                                              noise_std=noise_std),
                          on_demo=lambda _r: bar.update(1), redo_failed=redo_failed,
                          overwrite=overwrite)
    return [r.path for r in results]


def learn_skill_from_logs(
    logs: Sequence[str | Path], *, out: str | Path, learn_log: str | Path | None = None,
    random_state: int = 0, n_goal_states: int | str = "auto", overwrite: bool = False,
):
    """Learn a skill from demonstration logs, save it to ``out``; return the summary.

    An existing ``out`` or ``learn_log`` raises InputError (before learning) unless
    ``overwrite``.
    """
    from kflog._files import check_new
    from kflog.skill import save_skill
    from kflog.skill.demos import read_demonstrations
    from kflog.skill.learn import learn_skill, write_learn_log

    check_new(out, overwrite=overwrite, what="skill file")
    if learn_log is not None:
        check_new(learn_log, overwrite=overwrite, what="log")
    demos = read_demonstrations(logs)
    skill, summary = learn_skill(demos, n_goal_states=n_goal_states, random_state=random_state)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    save_skill(out, skill, overwrite=overwrite)
    if learn_log is not None:
        write_learn_log(learn_log, skill, demos, summary, overwrite=overwrite)
    return summary


def check_skill(skill_path: str | Path, *, task: str, seed: int, width: int = CAMERA_WIDTH,
                height: int = CAMERA_HEIGHT, log_path: str | Path | None = None,
                overwrite: bool = False, noise_std: float = CAMERA_NOISE_STD) -> dict:
    """Execute an unperturbed skill once; return success, progress and failed sub-goals.

    An existing ``log_path`` raises InputError unless ``overwrite``; ``noise_std`` is the
    camera's depth noise.
    """
    from kflog.execution.execute import execute_skill
    from kflog.skill import load_skill

    r = execute_skill(load_skill(skill_path), task=task, seed=seed, width=width, height=height,
                      log_path=log_path, overwrite=overwrite, noise_std=noise_std)
    return {"success": r.task_success, "progress": r.progress,
            "failed_pairs": [list(p) for p in r.assessment.pairs]}


def repair_skill(
    *, skill_path: str | Path, task: str, method: str, seed: int, perturb: str = "paper",
    out: str | Path | None = None, width: int = CAMERA_WIDTH, height: int = CAMERA_HEIGHT,
    max_episodes: int | None = None, rules: str | None = None, reset: str = "snapshot",
    show_progress: bool = False, overwrite: bool = False, settings: dict[str, float] | None = None,
    noise_std: float = CAMERA_NOISE_STD,
) -> dict:
    """Perturb and repair a skill with one method; return the result as a JSON-able dict.

    An existing ``out`` raises InputError unless ``overwrite``.

    The dict has the fields documented in :data:`kflog.app.experiment.report.RESULT_FIELDS`.
    ``max_episodes`` (the episode budget per sub-goal) defaults to ``SearchConfig``'s;
    ``rules`` names the loop's rule preset (``learners.policy_search.RULES``; default
    ``DEFAULT_RULES``); ``reset`` how rollouts reach their window (``--reset``);
    ``settings`` overrides of the method's preset (:data:`learners.policy_search.METHODS`;
    unset ones keep the preset's); ``noise_std`` the camera's depth noise (m at 1 m).
    """
    import numpy as np

    from kflog.execution import parse_perturbations
    from kflog.repair.session import improve
    from kflog.sim import CameraConfig
    from kflog.sim.teachers import PAPER_PERTURBATIONS
    from kflog.skill import load_skill

    perturbations = parse_perturbations(perturb, dict(PAPER_PERTURBATIONS.get(task, [])))
    r = improve(load_skill(skill_path), task, perturbations, method, seed,
                settings=settings, rules=rules, max_episodes=max_episodes,
                out=None if out is None else str(out),
                camera=CameraConfig(width=width, height=height, noise_std=noise_std),
                show_progress=show_progress, reset=reset, overwrite=overwrite)
    d = r.to_json()
    d.update(
        success=bool(r.task_success), subgoal_success=bool(r.assessed_success),
        euclidean_displacement_cm=100.0 * r.euclidean_displacement,
        angular_displacement_deg=float(np.degrees(r.angular_displacement)),
        returns_per_episode=_episode_returns(out) if out is not None else [],
    )
    return json.loads(json.dumps(d, default=float))


def _episode_returns(log: str | Path) -> list[float]:
    """Return of the mean skill after each episode, read back from an improve log."""
    from kflog.constants import Topic
    from kflog.log import LogReader

    return [float(m.message.mean_return)
            for m in LogReader(log).messages(Topic.EPISODE_SUMMARY) if m.message.episode > 0]


def combine_rrd(logs: Sequence[str | Path], out: str | Path) -> Path | None:
    """Write one Rerun recording with every log; None when there is nothing to show."""
    from replay.view import log_files, new_stream

    if not logs:
        return None
    rec = new_stream()
    rec.save(Path(out))
    log_files(rec, [Path(p) for p in logs])
    rec.flush()
    rec.disconnect()
    return Path(out)
