"""Learn a skill offline from demonstration logs (``kflog learn``), and write its learn log.

Pipeline (docs/algorithms.md §1-§2): keyframe clouds -> descriptor (``learners.features``) ->
PCA fitted on the demonstrations -> goal features Y; keyframe poses X; the two-chain
DBN fitted by EM on the (X, Y) pairs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kflog import __version__
from kflog.constants import Topic
from kflog.demos import Demonstration
from kflog.errors import InputError
from kflog.log import LogWriter
from kflog.skill import Skill, demo_ref, skill_to_json
from learners.dbn import DemoError, KeyframeDBN
from learners.features import GoalFeatureModel, make_encoder
from schemas import DBNStateEstimate, Keyframe, ModelSnapshot, Pose, SessionInfo
from schemas.skill import DemoRef


@dataclass(frozen=True)
class LearnSummary:
    """What ``learn_skill`` found.

    Attributes
    ----------
    n_action_states, n_goal_states : int
    log_likelihood : float, total over the demonstrations
    bic : dict of int to float, BIC per candidate l_G (when chosen automatically)
    viterbi : list of (action states (m,), goal states (m,)) per demonstration
    goal_features : list of arrays of shape (m, k) per demonstration
    trajectory_poses : array of shape (m, 7), the generated keyframe trajectory
    trajectory_action_states, trajectory_goal_states : arrays of shape (m,)
    """

    n_action_states: int
    n_goal_states: int
    log_likelihood: float
    bic: dict[int, float]
    viterbi: list[tuple[np.ndarray, np.ndarray]]
    goal_features: list[np.ndarray]
    trajectory_poses: np.ndarray
    trajectory_action_states: np.ndarray
    trajectory_goal_states: np.ndarray


def learn_skill(
    demos: Sequence[Demonstration],
    *,
    n_goal_states: int | str = "auto",
    random_state: int = 0,
    encoder: str = "grid-occupancy-v1",
    n_features: int = 8,
) -> tuple[Skill, LearnSummary]:
    """Fit goal features and the DBN on demonstrations read from logs.

    Raises
    ------
    InputError
        When a demonstration is unusable (names its file) or the list is empty.
    """
    if not demos:
        raise InputError("no demonstrations to learn from")
    for d in demos:  # before demo_ref, whose model also requires two keyframes
        if len(d.poses) < 2:
            raise InputError(f"{d.path}: has {len(d.poses)} keyframe(s); a demonstration "
                             "needs at least 2")
    try:
        return fit_skill(demos[0].task, [d.poses for d in demos], [d.clouds for d in demos],
                         [demo_ref(d.path, len(d.poses)) for d in demos],
                         n_goal_states=n_goal_states, random_state=random_state,
                         encoder=encoder, n_features=n_features)
    except DemoError as exc:
        raise InputError(f"{demos[exc.index].path}: {exc.reason}") from exc


def fit_skill(
    task: str,
    poses: Sequence[np.ndarray],
    clouds: Sequence[Sequence[np.ndarray]],
    refs: Sequence[DemoRef],
    *,
    n_goal_states: int | str = "auto",
    random_state: int = 0,
    encoder: str = "grid-occupancy-v1",
    n_features: int = 8,
    notes: str = "",
) -> tuple[Skill, LearnSummary]:
    """Fit a skill on arrays: the core of :func:`learn_skill`, also for in-memory demos.

    Parameters
    ----------
    task : str
    poses : list of arrays of shape (m_i, 7), keyframe poses per demonstration
    clouds : list of lists of m_i arrays of shape (n, 3), keyframe object clouds
    refs : list of DemoRef, where each demonstration came from

    Raises
    ------
    learners.dbn.DemoError
        For an unusable demonstration (``index`` is its position).
    """
    enc = make_encoder(encoder)
    descriptors = [np.stack([enc.encode(c) for c in demo]) for demo in clouds]
    goal_model = GoalFeatureModel(n_components=n_features).fit(np.concatenate(descriptors))
    ys = [goal_model.transform(dsc) for dsc in descriptors]
    pairs = [(x, y) for x, y in zip(poses, ys, strict=True)]
    dbn = KeyframeDBN(n_goal_states=n_goal_states, random_state=random_state)  # type: ignore[arg-type]
    dbn.fit(pairs)
    skill = Skill(task=task, dbn=dbn, goal_model=goal_model, encoder=enc, demos=list(refs),
                  generation_seed=random_state, notes=notes)
    traj = skill.trajectory()
    viterbi = [dbn.decode(x, y)[1:] for x, y in pairs]
    summary = LearnSummary(
        n_action_states=dbn.n_action_states_, n_goal_states=dbn.n_goal_states_,
        log_likelihood=float(dbn.score(pairs)), bic=dict(getattr(dbn, "bic_", {})),
        viterbi=viterbi, goal_features=ys, trajectory_poses=traj.poses,
        trajectory_action_states=traj.action_states, trajectory_goal_states=traj.goal_states,
    )
    return skill, summary


def write_learn_log(path: str | Path, skill: Skill, demos: Sequence[Demonstration],
                    summary: LearnSummary) -> None:
    """Write the learn log: per-demo Viterbi estimates, goal features, the model snapshot.

    Each demonstration's keyframes are written again with their goal features, at the
    demonstration's own keyframe times offset so demos follow each other in time.
    """
    robots = sorted({d.robot for d in demos})
    session = SessionInfo(kind="learn", task=skill.task, object_name=skill.task,
                          teacher=demos[0].teacher, robot=",".join(robots),
                          software_version=__version__, seed=skill.generation_seed,
                          notes=f"learned from {len(demos)} demonstrations recorded on "
                                f"{', '.join(robots)}")
    with LogWriter(path, session=session) as w:
        offset = 0
        for i, (d, y, (a, g)) in enumerate(zip(demos, summary.goal_features, summary.viterbi,
                                               strict=True)):
            times = d.times_ns - d.times_ns[0] + offset
            for k, t in enumerate(times):
                w.write(Topic.KEYFRAME, Keyframe(index=k, pose=Pose.from_array(d.poses[k]),
                                                 goal_features=y[k].tolist(),
                                                 label=d.labels[k]), int(t))
            w.write(Topic.DBN_ESTIMATE, DBNStateEstimate(
                source=f"demo {i}: {d.path.name}", viterbi_action=a.tolist(),
                viterbi_goal=g.tolist()), int(times[-1]))
            offset = int(times[-1]) + 1_000_000_000
        w.write(Topic.DBN_ESTIMATE, DBNStateEstimate(
            source="generated trajectory", viterbi_action=summary.trajectory_action_states.tolist(),
            viterbi_goal=summary.trajectory_goal_states.tolist(),
            expected_goal=summary.trajectory_goal_states.tolist()), offset)
        w.write(Topic.MODEL_SNAPSHOT, ModelSnapshot(after_episode=-1,
                                                    skill_json=skill_to_json(skill)), offset)


def format_summary(summary: LearnSummary) -> str:
    """Human-readable summary for the terminal."""
    lines = [
        f"action states l_A = {summary.n_action_states}, goal states l_G = "
        f"{summary.n_goal_states}" + (" (chosen by BIC)" if summary.bic else ""),
        f"log-likelihood of the demonstrations: {summary.log_likelihood:.2f}",
    ]
    if summary.bic:
        lines.append("BIC by l_G: " + ", ".join(f"{k}: {v:.1f}" for k, v in
                                                 sorted(summary.bic.items())))
    lines.append("generated keyframe trajectory (object frame; m, quaternion x y z w):")
    for k, (p, a, g) in enumerate(zip(summary.trajectory_poses, summary.trajectory_action_states,
                                      summary.trajectory_goal_states, strict=True)):
        xyz = " ".join(f"{v:+.3f}" for v in p[:3])
        q = " ".join(f"{v:+.3f}" for v in p[3:])
        lines.append(f"  {k}: [{xyz}] [{q}]  action state {a}, expected goal state {g}")
    return "\n".join(lines)
