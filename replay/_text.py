"""The text log of a run: one line per keyframe, assessment, rollout, update and episode.

Levels by kind: INFO for what went as expected (session, keyframes, rollouts, updates,
successful episodes, assessments that found the expected goal states), WARN for what
went wrong and will be repaired (a failed sub-goal, an assessment off the expected goal
states, an episode whose skill still fails), ERROR for a rollout that made no progress at
all (return 0).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import rerun as rr

from replay._clock import TimelineLookup
from schemas import (
    DBNStateEstimate,
    EpisodeSummary,
    Keyframe,
    KflogMessage,
    PolicyUpdate,
    Rollout,
    SessionInfo,
    SubgoalFailure,
)


def _fmt(values: Iterable[float], digits: int = 3) -> str:
    return "[" + ", ".join(f"{v:.{digits}f}" for v in values) + "]"


def describe(msg: KflogMessage) -> tuple[str, str] | None:
    """``(level, text)`` of a message worth a text-log line, None for stream messages."""
    if isinstance(msg, SessionInfo):
        return "INFO", (
            f"session: {msg.kind} of '{msg.task}' on {msg.object_name} "
            f"(teacher '{msg.teacher}', seed {msg.seed}, kflog {msg.software_version})"
        )
    if isinstance(msg, Keyframe):
        return "INFO", f"keyframe {msg.index + 1} {msg.label}: pose {_fmt(msg.pose.position)}"
    if isinstance(msg, SubgoalFailure):
        return "WARN", (
            f"episode {msg.episode}: sub-goal a{msg.subgoal.start_state} -> "
            f"a{msg.subgoal.end_state} FAILED at keyframe {msg.keyframe_index + 1}: expected "
            f"goal state g{msg.expected_goal_state}, observed g{msg.observed_goal_state}"
            + (f", progress {msg.observed_progress:.2f} below the floor {msg.progress_floor:.2f}"
               if msg.short_of_floor else "")
        )
    if isinstance(msg, Rollout):
        kind = "mean skill" if msg.is_mean_rollout else f"rollout {msg.rollout_index}"
        norm = (
            f" (normalised {msg.normalised_return:.1f})"
            if msg.normalised_return is not None
            else ""
        )
        gp = f", GP {msg.gp_mean:.1f}±{msg.gp_std or 0:.1f}" if msg.gp_mean is not None else ""
        if msg.candidate_scores:
            n, best = len(msg.candidate_scores), max(msg.candidate_scores)
            gp += f", UCB {best:.1f} (best of {n} candidates)"
        level = "ERROR" if msg.return_value <= 0.0 else "INFO"
        return level, (
            f"episode {msg.episode} {kind} ({msg.sampler}) a{msg.updated_state} "
            f"theta {_fmt(msg.parameters[:3])}: return {msg.return_value:.2f}{norm}{gp}"
        )
    if isinstance(msg, PolicyUpdate):
        shift = np.linalg.norm(np.subtract(msg.new_mean[:3], msg.old_mean[:3])) * 100
        tr = float(np.trace(msg.new_covariance.to_array()[:3, :3]))
        return "INFO", (
            f"episode {msg.episode}: update a{msg.updated_state} of sub-goal "
            f"a{msg.subgoal.start_state} -> a{msg.subgoal.end_state}: mean moved {shift:.2f} cm "
            f"to {_fmt(msg.new_mean[:3])}, position cov trace {tr:.2e} m^2, "
            f"returns {_fmt(msg.returns, 1)}, max weight {max(msg.weights, default=0):.2f}"
        )
    if isinstance(msg, EpisodeSummary):
        sub = "met" if msg.subgoal_success else "not met"
        skill = "SUCCESS" if msg.skill_success else "failure"
        deg = np.degrees(msg.angular_displacement)
        return "INFO" if msg.skill_success else "WARN", (
            f"episode {msg.episode} done: mean-skill return {msg.mean_return:.2f}, best rollout "
            f"{msg.best_rollout_return:.2f}, sub-goal {sub}, skill {skill}, displacement "
            f"{msg.euclidean_displacement * 100:.2f} cm / {deg:.1f} deg"
        )
    if isinstance(msg, DBNStateEstimate) and msg.viterbi_action:
        ll = f", log-lik {msg.log_likelihood:.1f}" if msg.log_likelihood is not None else ""
        # without expected goal states it is a decoding (a demonstration, a rollout's
        # segment), not an assessment of the whole skill
        off = bool(msg.expected_goal) and list(msg.viterbi_goal) != list(msg.expected_goal)
        level = "WARN" if off else "INFO"
        return level, (
            f"DBN {msg.source}: action states {msg.viterbi_action}, goal states "
            f"{msg.viterbi_goal}, expected {msg.expected_goal}{ll}"
        )
    return None


def log_text(
    rec: rr.RecordingStream,
    entity: str,
    clock: TimelineLookup,
    messages: Iterable[tuple[int, KflogMessage]],
) -> int:
    """Log one TextLog row per described message; return the number of rows."""
    rows = [(t, d) for t, m in messages if (d := describe(m)) is not None]
    if not rows:
        return 0
    rows.sort(key=lambda r: r[0])
    rec.send_columns(
        entity,
        indexes=clock.columns([t for t, _ in rows]),
        columns=rr.TextLog.columns(text=[d[1] for _, d in rows], level=[d[0] for _, d in rows]),
    )
    return len(rows)
