"""Keyframe teachers: a scripted expert per task and a naive user, plus the paper's perturbations.

The expert marks the keyframes a person would mark (approach, contact, push or pull,
retreat; see ``TaskSpec.labels``) at the task's nominal poses with small noise (5 mm
per axis, 2 degrees). The naive user is noisier (15 mm, 6 degrees) and sometimes
forgets the first or last keyframe or adds an extra, hesitant one between two others.
Keyframe indices are 0-based (the paper's state 3 is index 2).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from kflog.sim._geometry import canonical_quat
from kflog.sim.tasks import TASKS, TaskSpec, get_task

EXPERT_POS_STD = 0.005
EXPERT_ROT_STD_DEG = 2.0
NAIVE_POS_STD = 0.015
NAIVE_ROT_STD_DEG = 6.0
NAIVE_P_MISSING = 0.25
NAIVE_P_EXTRA = 0.25

#: The paper's failure-inducing perturbations (docs/algorithms.md §10.4) per task:
#: (0-based keyframe index, offset (3,) in metres, object frame).
PAPER_PERTURBATIONS: dict[str, list[tuple[int, np.ndarray]]] = {
    name: [(i, np.asarray(off, dtype=float)) for i, off in spec.perturbations]
    for name, spec in TASKS.items()
}


def _spec(task: str | TaskSpec) -> TaskSpec:
    return get_task(task) if isinstance(task, str) else task


def _noisy(poses: np.ndarray, rng: np.random.Generator, pos_std: float,
           rot_std_deg: float) -> np.ndarray:
    out = np.array(poses, dtype=float)
    out[:, :3] += rng.normal(0.0, pos_std, (len(out), 3))
    rotvec = rng.normal(0.0, np.deg2rad(rot_std_deg), (len(out), 3))
    q = (Rotation.from_rotvec(rotvec) * Rotation.from_quat(out[:, 3:])).as_quat()
    out[:, 3:] = canonical_quat(q)
    return out


def expert_keyframes(task: str | TaskSpec,
                     rng: np.random.Generator) -> tuple[np.ndarray, list[str]]:
    """An expert's keyframe demonstration.

    Parameters
    ----------
    task : str or TaskSpec
    rng : numpy.random.Generator

    Returns
    -------
    poses : array of shape (m, 7)
        Keyframe poses (object frame).
    labels : list of str
        The name of each keyframe.
    """
    spec = _spec(task)
    return _noisy(spec.keyframes, rng, EXPERT_POS_STD, EXPERT_ROT_STD_DEG), list(spec.labels)


def naive_keyframes(task: str | TaskSpec,
                    rng: np.random.Generator) -> tuple[np.ndarray, list[str]]:
    """A naive user's keyframe demonstration: noisier, sometimes a missing or extra keyframe.

    Returns
    -------
    poses : array of shape (m, 7)
    labels : list of str
        ``"extra"`` marks an inserted keyframe.
    """
    spec = _spec(task)
    poses = list(np.array(spec.keyframes, dtype=float))
    labels = list(spec.labels)
    if rng.random() < NAIVE_P_EXTRA:
        i = int(rng.integers(0, len(poses) - 1))
        mid = 0.5 * (poses[i] + poses[i + 1])
        mid[3:] /= np.linalg.norm(mid[3:])
        mid[:3] += rng.normal(0.0, 0.01, 3)
        poses.insert(i + 1, mid)
        labels.insert(i + 1, "extra")
    if rng.random() < NAIVE_P_MISSING:
        drop = 0 if rng.random() < 0.5 else len(poses) - 1
        del poses[drop], labels[drop]
    return _noisy(np.stack(poses), rng, NAIVE_POS_STD, NAIVE_ROT_STD_DEG), labels


def perturb(poses: np.ndarray, perturbations: list[tuple[int, np.ndarray]]) -> np.ndarray:
    """Return a copy of a demonstration's ``poses`` (m, 7) with position offsets added.

    For teachers' keyframe poses (the simulation benchmarks and tests); a learned skill is
    perturbed through its action-state means by :func:`kflog.execution.perturb_skill`.
    ``perturbations`` holds (0-based index, offset (3,)) pairs, as :data:`PAPER_PERTURBATIONS`.
    Raises ``IndexError`` naming the keyframe (counted from 1) when one is out of range.
    """
    out = np.array(poses, dtype=float)
    for i, off in perturbations:
        if not 0 <= i < len(out):
            raise IndexError(f"perturbation of keyframe {i + 1} (counted from 1) is out of "
                             f"range for {len(out)} keyframes")
        out[i, :3] += np.asarray(off, dtype=float)
    return out


TEACHERS = {"expert": expert_keyframes, "naive": naive_keyframes}
