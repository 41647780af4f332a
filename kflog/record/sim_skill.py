"""A skill learned from demonstrations recorded in memory (no log files): tests, benchmarks.

``kflog record`` + ``kflog learn`` are the logged route; :func:`learn_sim_skill` gives the
skill those two would learn from the same task, teacher, seed and count.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from kflog.constants import N_DEMOS
from kflog.record.demonstrations import _check_counts, _demonstrate, _kept_demos
from kflog.sim.camera import CameraConfig, learning_camera
from kflog.sim.env import PandaTaskEnv
from kflog.skill import Skill


@dataclass(frozen=True)
class _SimDemo:
    """One demonstration of :func:`learn_sim_skill` (nothing written)."""

    demo_index: int
    poses: np.ndarray
    clouds: list[np.ndarray]
    task_success: bool


def learn_sim_skill(task: str, *, seed: int, n_demos: int = N_DEMOS,
                    camera: CameraConfig | None = None, teacher: str = "expert",
                    redo_failed: int = 0) -> Skill:
    """Record demonstrations in simulation (no log files) and learn a skill from them.

    For tests and benchmarks; ``kflog record`` + ``kflog learn`` are the logged route.
    The demonstrations are those :func:`record_demonstrations` records with the same
    ``task``, ``teacher``, ``n_demos``, ``seed`` and ``redo_failed``: demonstration ``d``
    resets the environment and seeds the teacher with ``demo_seed(seed, d)``, and a
    failed one is repeated as there (its spare indices, ``n_demos + k``, included).

    Parameters
    ----------
    task : str
    seed : int
        The recording's seed, also the ``random_state`` of the fit.
    n_demos : int
        Default ``kflog.constants.N_DEMOS``.
    camera : CameraConfig, optional
        Default :func:`kflog.sim.camera.learning_camera` (80 x 60). The keyframes do not
        depend on it; the keyframe clouds, and so the goal features, do.
    teacher : {"expert", "naive"}
    redo_failed : int
        As in :func:`record_demonstrations` (default 0: every demonstration is kept).

    Returns
    -------
    Skill
        Its ``demos`` reference each demonstration by the sha256 of its keyframe poses.
    """
    from kflog.skill.learn import fit_skill
    from schemas.skill import DemoRef

    _check_counts(n_demos, redo_failed, teacher)
    cam = camera or learning_camera()
    # with depth noise every capture draws from the environment's generator: capture the
    # whole stream, as a recording does, so that the keyframe clouds are the recorded ones
    stream = cam.noise_std > 0
    with PandaTaskEnv(task, camera=cam) as env:

        def attempt(d: int) -> _SimDemo:
            ex, _, _, _ = _demonstrate(env, teacher, seed, d, capture_clouds=stream)
            final = ex.final_ground_truth
            return _SimDemo(d, ex.commanded, ex.keyframe_clouds,
                            bool(final is not None and final.success))

        demos = list(_kept_demos(n_demos, redo_failed, attempt, lambda _r: None))
    # no log files: each demo is referenced by the sha256 of its keyframe poses
    refs = [DemoRef(file=f"sim:{task}/seed{seed}/demo{r.demo_index}", n_keyframes=len(r.poses),
                    sha256=hashlib.sha256(np.ascontiguousarray(r.poses).tobytes()).hexdigest())
            for r in demos]
    skill, _ = fit_skill(task, [r.poses for r in demos], [r.clouds for r in demos], refs,
                         random_state=seed,
                         notes=f"learned in simulation by learn_sim_skill, {teacher}")
    return skill
