"""Learn a skill offline from demonstration logs (``kflog learn``), and write its learn log.

Pipeline (docs/algorithms.md §1-§2): keyframe clouds -> descriptor (``learners.features``) ->
PCA fitted on the demonstrations -> goal features Y; keyframe poses X; the two-chain
DBN fitted by EM on the (X, Y) pairs. Demonstrations that disagree with the rest are
flagged and dropped, and the final goal states chosen by the majority (§11).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kflog import __version__
from kflog.constants import Frame, Topic
from kflog.errors import InputError, KflogError
from kflog.log import LogReader, LogWriter, RecoveredLogWarning
from kflog.skill import Skill, demo_ref, skill_to_json
from kflog.skill.demos import Demonstration
from learners.dbn import DemoError, KeyframeDBN
from learners.demo_flags import flag_demos
from learners.features import GoalFeatureModel, make_encoder
from learners.reward import MIN_END_FRACTION, final_states_from_ends
from schemas import DBNStateEstimate, FrameTransform, Keyframe, ModelSnapshot, Pose, SessionInfo
from schemas.skill import DemoRef, FlaggedDemo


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
    n_demos : int, demonstrations given (``viterbi`` and ``goal_features`` cover all,
        decoded with the final model)
    used : tuple of bool per demonstration, False for a dropped one
    flagged : tuple of FlaggedDemo per flagged demonstration (docs/algorithms.md §11)
    flagged_index : tuple of int, the input position of each ``flagged`` entry
    final_goal_states : tuple of int, the skill's final goal states F (§11)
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
    n_demos: int = 0
    used: tuple[bool, ...] = ()
    flagged: tuple[FlaggedDemo, ...] = ()
    flagged_index: tuple[int, ...] = ()
    final_goal_states: tuple[int, ...] = ()


def learn_skill(
    demos: Sequence[Demonstration],
    *,
    n_goal_states: int | str = "auto",
    random_state: int = 0,
    encoder: str = "grid-occupancy-v1",
    n_features: int = 8,
    keep_flagged: bool = False,
) -> tuple[Skill, LearnSummary]:
    """Fit goal features and the DBN on demonstrations read from logs.

    Flagged demonstrations are dropped unless ``keep_flagged`` (see :func:`fit_skill`).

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
                         encoder=encoder, n_features=n_features, keep_flagged=keep_flagged)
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
    keep_flagged: bool = False,
) -> tuple[Skill, LearnSummary]:
    """Fit a skill on arrays: the core of :func:`learn_skill`, also for in-memory demos.

    docs/algorithms.md §11: the models are fitted on all demonstrations; those whose
    end state disagrees with the majority's or whose likelihood is an outlier are
    flagged (:func:`learners.demo_flags.flag_demos`). Unless ``keep_flagged``, flagged
    demonstrations are dropped and the goal features and the DBN refitted on the rest,
    provided at least 2 remain (otherwise all are kept, still flagged). The final goal
    states F are chosen from the end posteriors of the demonstrations fitted on.

    Parameters
    ----------
    task : str
    poses : list of arrays of shape (m_i, 7), keyframe poses per demonstration
    clouds : list of lists of m_i arrays of shape (n, 3), keyframe object clouds
    refs : list of DemoRef, where each demonstration came from
    keep_flagged : bool
        Keep flagged demonstrations in the fit (they are still recorded as flagged).

    Raises
    ------
    learners.dbn.DemoError
        For an unusable demonstration (``index`` is its position).
    """
    enc = make_encoder(encoder)
    descriptors = [np.stack([enc.encode(c) for c in demo]) for demo in clouds]
    everyone = list(range(len(descriptors)))
    goal_model, dbn = _fit_models(poses, descriptors, everyone, n_goal_states, random_state,
                                  n_features)
    all_pairs = _pairs(poses, descriptors, goal_model)
    end_post, ll_kf = demo_diagnostics(dbn, all_pairs)
    flags = flag_demos(end_post, ll_kf, final_states_from_ends(
        end_post, MIN_END_FRACTION, start_states=start_goal_states(dbn, all_pairs)))
    flagged = {f.index for f in flags}
    drop = flagged if flags and not keep_flagged and len(everyone) - len(flagged) >= 2 else set()
    used = [i for i in everyone if i not in drop]
    if drop:
        goal_model, dbn = _fit_models(poses, descriptors, used, n_goal_states, random_state,
                                      n_features)
    pairs = _pairs(poses, descriptors, goal_model)
    used_pairs = [pairs[i] for i in used]
    end_used, _ = demo_diagnostics(dbn, used_pairs)
    final = tuple(int(g) for g in final_states_from_ends(
        end_used, MIN_END_FRACTION, start_states=start_goal_states(dbn, used_pairs)))
    records = tuple(FlaggedDemo(path=refs[f.index].file, check=f.check, score=f.score,
                                reason=f.reason, dropped=f.index in drop) for f in flags)
    skill = Skill(task=task, dbn=dbn, goal_model=goal_model, encoder=enc,
                  demos=[refs[i] for i in used], generation_seed=random_state, notes=notes,
                  final_goal_states=final, flagged_demos=list(records))
    traj = skill.trajectory()
    viterbi = [dbn.decode(x, y)[1:] for x, y in pairs]
    summary = LearnSummary(
        n_action_states=dbn.n_action_states_, n_goal_states=dbn.n_goal_states_,
        log_likelihood=float(dbn.score(used_pairs)), bic=dict(getattr(dbn, "bic_", {})),
        viterbi=viterbi, goal_features=[y for _, y in pairs], trajectory_poses=traj.poses,
        trajectory_action_states=traj.action_states, trajectory_goal_states=traj.goal_states,
        n_demos=len(everyone), used=tuple(i not in drop for i in everyone), flagged=records,
        flagged_index=tuple(f.index for f in flags), final_goal_states=final,
    )
    return skill, summary


def _pairs(poses: Sequence[np.ndarray], descriptors: Sequence[np.ndarray],
           goal_model: GoalFeatureModel) -> list[tuple[np.ndarray, np.ndarray]]:
    """(X, Y) of every demonstration: poses (m_i, 7), goal features (m_i, k)."""
    return [(np.asarray(x), goal_model.transform(d))
            for x, d in zip(poses, descriptors, strict=True)]


def _fit_models(poses: Sequence[np.ndarray], descriptors: Sequence[np.ndarray],
                index: Sequence[int], n_goal_states: int | str, random_state: int,
                n_features: int) -> tuple[GoalFeatureModel, KeyframeDBN]:
    """The goal-feature PCA and the DBN fitted on the demonstrations ``index``.

    Raises
    ------
    learners.dbn.DemoError
        ``index`` is the position among all demonstrations.
    """
    goal_model = GoalFeatureModel(n_components=n_features).fit(
        np.concatenate([descriptors[i] for i in index]))
    pairs = _pairs([poses[i] for i in index], [descriptors[i] for i in index], goal_model)
    dbn = KeyframeDBN(n_goal_states=n_goal_states, random_state=random_state)  # type: ignore[arg-type]
    try:
        dbn.fit(pairs)
    except DemoError as exc:
        raise DemoError(index[exc.index], exc.reason) from exc
    return goal_model, dbn


def start_goal_states(dbn: KeyframeDBN,
                      pairs: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The goal state with most first-keyframe posterior mass, as an array of shape (1,)."""
    start = sum(dbn.predict_proba(x, y).goal[0] for x, y in pairs)
    return np.array([int(np.argmax(start))])


def demo_diagnostics(dbn: KeyframeDBN, pairs: Sequence[tuple[np.ndarray, np.ndarray]]
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Each demonstration's end posterior and log-likelihood per keyframe (§11).

    Parameters
    ----------
    dbn : fitted KeyframeDBN
    pairs : list of (X (m_i, 7), Y (m_i, k))

    Returns
    -------
    end_posteriors : array of shape (n, l_G)
        Goal posterior at each demonstration's last keyframe.
    loglik_per_keyframe : array of shape (n,)
        log p(X_i, Y_i) / m_i.
    """
    end = np.stack([dbn.predict_proba(x, y).goal[-1] for x, y in pairs])
    ll = np.array([dbn.score([(x, y)]) / len(x) for x, y in pairs])
    return end, ll


def static_frames(demos: Sequence[Demonstration]) -> list[FrameTransform]:
    """The learn log's ``/tf``: the first demonstration log's transforms from ``world``.

    Every keyframe of a learn log is in the object frame; its pose in the world (and the
    camera's, when recorded) is copied from the first demonstration whose log is still
    there. With none, ``world -> object`` is the identity, so the frame still has a parent.
    """
    for d in demos:
        if not Path(d.path).is_file():
            continue
        try:
            with warnings.catch_warnings():  # read_demonstration already warned
                warnings.simplefilter("ignore", RecoveredLogWarning)
                tfs = [m.message for m in LogReader(d.path).messages(Topic.TF)]
        except KflogError:
            continue
        static = {tf.child_frame_id: tf for tf in tfs if tf.parent_frame_id == Frame.WORLD}
        if Frame.OBJECT in static:
            return [static[c] for c in sorted(static)]
    return [FrameTransform(parent_frame_id=Frame.WORLD.value, child_frame_id=Frame.OBJECT.value,
                           translation=[0.0, 0.0, 0.0], rotation=[0.0, 0.0, 0.0, 1.0])]


def write_learn_log(path: str | Path, skill: Skill, demos: Sequence[Demonstration],
                    summary: LearnSummary, *, overwrite: bool = False) -> None:
    """Write the learn log: frames, per-demo Viterbi estimates, goal features, the model snapshot.

    Each demonstration's keyframes are written again with their goal features, at the
    demonstration's own keyframe times offset so demos follow each other in time.
    Flagged demonstrations (docs/algorithms.md §11) are named in the session notes and
    in their estimate's ``source`` (``demo 2: x.mcap [flagged end_state, dropped]``);
    dropped ones are written too, decoded with the model fitted without them.
    An existing ``path`` raises InputError unless ``overwrite``.
    """
    robots = sorted({d.robot for d in demos})
    marks = {i: f" [flagged {f.check}, {'dropped' if f.dropped else 'kept'}]"
             for i, f in zip(summary.flagged_index, summary.flagged, strict=True)}
    n_used = sum(summary.used) if summary.used else len(demos)
    notes = (f"learned from {n_used} demonstrations recorded on {', '.join(robots)}"
             + "".join(f"; flagged {f.path} ({f.check}, {'dropped' if f.dropped else 'kept'}"
                       f"): {f.reason}" for f in summary.flagged))
    session = SessionInfo(kind="learn", task=skill.task, object_name=skill.task,
                          teacher=demos[0].teacher, robot=",".join(robots),
                          software_version=__version__, seed=skill.generation_seed,
                          notes=notes)
    with LogWriter(path, session=session, overwrite=overwrite) as w:
        for tf in static_frames(demos):
            w.write(Topic.TF, tf, 0)
        offset = 0
        for i, (d, y, (a, g)) in enumerate(zip(demos, summary.goal_features, summary.viterbi,
                                               strict=True)):
            times = d.times_ns - d.times_ns[0] + offset
            for k, t in enumerate(times):
                w.write(Topic.KEYFRAME, Keyframe(index=k, pose=Pose.from_array(d.poses[k]),
                                                 goal_features=y[k].tolist(),
                                                 label=d.labels[k]), int(t))
            w.write(Topic.DBN_ESTIMATE, DBNStateEstimate(
                source=f"demo {i}: {d.path.name}{marks.get(i, '')}", viterbi_action=a.tolist(),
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
        f"{summary.n_action_states} action states (where the arm goes), "
        f"{summary.n_goal_states} goal states (what the object looks like)"
        + (" (the number chosen by the Bayesian information criterion, BIC)"
           if summary.bic else ""),
        f"log-likelihood of the demonstrations: {summary.log_likelihood:.2f}",
    ]
    if summary.bic:
        lines.append("BIC by number of goal states (lower is better): "
                     + ", ".join(f"{k}: {v:.1f}" for k, v in sorted(summary.bic.items())))
    if summary.final_goal_states:
        lines.append("final goal states: " + ", ".join(map(str, summary.final_goal_states))
                     + " (where at least half of the demonstrations end)")
    for f in summary.flagged:
        fate = ("dropped; the skill was fitted on the others" if f.dropped
                else "kept in the fit")
        lines.append(f"flagged demonstration {f.path} ({f.check}): {f.reason}; {fate}")
    lines.append("generated keyframe trajectory (keyframe K from 1, as --perturb counts; "
                 "object frame; m, quaternion x y z w):")
    for k, (p, a, g) in enumerate(zip(summary.trajectory_poses, summary.trajectory_action_states,
                                      summary.trajectory_goal_states, strict=True), start=1):
        xyz = " ".join(f"{v:+.3f}" for v in p[:3])
        q = " ".join(f"{v:+.3f}" for v in p[3:])
        lines.append(f"  {k}: [{xyz}] [{q}]  action state {a}, expected goal state {g}")
    return "\n".join(lines)
