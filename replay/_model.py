"""3D content of the learned model and the repair: emissions, failed states, policy search."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from replay import _paths
from replay._clock import TimelineLookup, rollout_start, shown_return
from replay._geometry import covariance_ellipsoids
from replay._skill_json import ActionEmissions, parse_action_emissions
from schemas import EpisodeSummary, Keyframe, ModelSnapshot, PolicyUpdate, Rollout, SubgoalFailure

#: Failed end states named in the one failure label; more are counted (``+2``).
MAX_FAILED_NAMED = 3


@dataclass(frozen=True)
class Snapshots:
    """Parsed model snapshots, sorted by log time, for looking up state positions."""

    times: np.ndarray
    emissions: tuple[ActionEmissions, ...]

    def at(self, t: int) -> ActionEmissions | None:
        """The last snapshot logged at or before ``t`` (or the first one), None if none."""
        if not self.emissions:
            return None
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        return self.emissions[max(i, 0)]


def log_snapshots(
    rec: rr.RecordingStream,
    base: str,
    clock: TimelineLookup,
    snapshots: Sequence[tuple[int, ModelSnapshot]],
) -> tuple[Snapshots, int]:
    """Log each snapshot's action emissions as ellipsoids (1 sigma, position part).

    A snapshot taken after episode e is shown from episode e + 1 on the episode timeline.

    Returns
    -------
    snapshots : Snapshots
        The parsed ones, for later lookups.
    n_unreadable : int
        Snapshots whose JSON held no usable ``means_action_``.
    """
    times, parsed, bad = [], [], 0
    for t, snap in sorted(snapshots, key=lambda p: p[0]):
        em = parse_action_emissions(snap.skill_json)
        if em is None:
            bad += 1
            continue
        times.append(t)
        parsed.append(em)
        half, quats = covariance_ellipsoids(em.covs)
        states = list(range(em.means.shape[0]))
        episode = snap.after_episode + 1 if clock.has_rollouts else None
        ellipsoids = rr.Ellipsoids3D(
            centers=em.means,
            half_sizes=half,
            quaternions=quats,
            colors=_paths.COLOR_EMISSION,
            labels=[f"a{s}" for s in states],
            # with rollouts the trajectory's keyframe labels sit on the same spots
            show_labels=not clock.has_rollouts,
            class_ids=states,
        )
        clock.log_at(rec, f"{base}/dbn/action_emissions", t, ellipsoids, episode=episode)
    return Snapshots(np.asarray(times, dtype=np.int64), tuple(parsed)), bad


def _state_positions(
    states: Sequence[int],
    keyframe_of: dict[int, int],
    emissions: ActionEmissions | None,
    keyframes: dict[int, Keyframe],
) -> np.ndarray:
    """Positions (m) of action states: emission means, else the keyframe poses, else 0."""
    out = np.zeros((len(states), 3))
    for j, s in enumerate(states):
        if emissions is not None and s < emissions.means.shape[0]:
            out[j] = emissions.means[s]
        elif (kf := keyframes.get(keyframe_of.get(s, -1))) is not None:
            out[j] = kf.pose.position
    return out


def log_failures(
    rec: rr.RecordingStream,
    base: str,
    clock: TimelineLookup,
    failures: Sequence[tuple[int, SubgoalFailure]],
    snapshots: Snapshots,
    keyframes: dict[int, Keyframe],
) -> None:
    """Highlight the action states of failed sub-goals, one row per assessment (episode).

    ``.../dbn/failed_states`` holds red points whose class ids are the failed states (the
    start and end states of every failed sub-goal). Failed states lie close together, so
    one label, on the first failed end state, names them all (``failed: a2 a3``); the
    mismatch of each is in the text log.
    ``.../dbn/failed_emissions`` redraws their emission ellipsoids in red.
    """
    groups: dict[int, list[tuple[int, SubgoalFailure]]] = {}
    for t, f in failures:
        groups.setdefault(f.episode, []).append((t, f))
    for episode, rows in sorted(groups.items()):
        t = max(t for t, _ in rows)
        label_of: dict[int, str] = {}
        keyframe_of: dict[int, int] = {}
        for _, f in rows:
            s, e = f.subgoal.start_state, f.subgoal.end_state
            keyframe_of.setdefault(e, f.keyframe_index)
            keyframe_of.setdefault(s, max(f.keyframe_index - 1, 0))
            label_of.setdefault(s, "")
            label_of[e] = "failed"
        states = sorted(label_of)
        ends = [s for s in states if label_of[s]]
        named = " ".join(f"a{s}" for s in ends[:MAX_FAILED_NAMED])
        more = f" +{len(ends) - MAX_FAILED_NAMED}" if len(ends) > MAX_FAILED_NAMED else ""
        label_of = {s: "" for s in states} | {ends[0]: f"failed: {named}{more}"}
        em = snapshots.at(t)
        xyz = _state_positions(states, keyframe_of, em, keyframes)
        ep = episode if clock.has_rollouts else None
        points = rr.Points3D(
            xyz,
            colors=_paths.COLOR_FAILED,
            radii=0.012,
            labels=[label_of[s] for s in states],
            class_ids=states,
        )
        clock.log_at(rec, f"{base}/dbn/failed_states", t, points, episode=ep)
        if em is not None and max(states) < em.means.shape[0]:
            half, quats = covariance_ellipsoids(em.covs[states])
            ell = rr.Ellipsoids3D(
                centers=em.means[states],
                half_sizes=half,
                quaternions=quats,
                colors=_paths.COLOR_FAILED,
                class_ids=states,
            )
            clock.log_at(rec, f"{base}/dbn/failed_emissions", t, ell, episode=ep)


def clear_failures_on_success(
    rec: rr.RecordingStream,
    base: str,
    clock: TimelineLookup,
    summaries: Sequence[tuple[int, EpisodeSummary]],
) -> None:
    """Clear the failed-state highlight once an episode reports the whole skill succeeded."""
    for t, s in summaries:
        if s.skill_success:
            for leaf in ("failed_states", "failed_emissions"):
                clock.log_at(
                    rec, f"{base}/dbn/{leaf}", t, rr.Clear(recursive=False), episode=s.episode
                )


def log_candidates(
    rec: rr.RecordingStream,
    base: str,
    clock: TimelineLookup,
    rollouts: Sequence[tuple[int, Rollout]],
    *,
    first_counter: int = 0,
    current: list[Rollout] | None = None,
) -> None:
    """Show the rollout candidates of the current episode, the best one in gold.

    One row per rollout on ``.../policy/candidates``: the candidate positions of that
    episode so far, coloured from blue (lowest return) to red (highest), best in gold.
    A caller logging rollouts one at a time passes the rollout counter of the first
    (``first_counter``) and a list holding the episode's candidates so far (``current``,
    updated in place).
    """
    ordered = sorted(rollouts, key=lambda p: rollout_start(*p))
    current = [] if current is None else current
    for counter, (t, r) in enumerate(ordered, start=first_counter):
        if len(r.parameters) < 3:
            continue
        current[:] = [c for c in current if c.episode == r.episode] + [r]
        xyz = np.asarray([c.parameters[:3] for c in current])
        rets = np.asarray([shown_return(c) for c in current])
        span = float(np.ptp(rets)) or 1.0
        colors = _paths.ramp((rets - rets.min()) / span)
        colors[int(np.argmax(rets))] = _paths.COLOR_CHOSEN
        labels = [
            f"ep {c.episode} r{c.rollout_index}{' mean' if c.is_mean_rollout else ''} "
            f"R={shown_return(c):.1f}"
            for c in current
        ]
        points = rr.Points3D(xyz, colors=colors, radii=0.008, labels=labels, show_labels=False)
        clock.log_at(
            rec,
            f"{base}/policy/candidates",
            rollout_start(t, r),
            points,
            episode=r.episode,
            rollout=counter,
        )


def log_updates(
    rec: rr.RecordingStream,
    base: str,
    clock: TimelineLookup,
    updates: Sequence[tuple[int, PolicyUpdate]],
) -> None:
    """Show each update's new mean (gold frame) and search distribution (1 sigma ellipsoid)."""
    for t, u in updates:
        if len(u.new_mean) < 3:
            continue
        mean = np.asarray(u.new_mean)
        rot = rr.Transform3D(
            translation=mean[:3],
            quaternion=mean[3:7] / np.linalg.norm(mean[3:7]) if mean.size >= 7 else None,
        )
        clock.log_at(
            rec, f"{base}/policy/chosen", t, rot, rr.TransformAxes3D(0.06), episode=u.episode
        )
        half, quats = covariance_ellipsoids(u.new_covariance.to_array()[:3, :3][None])
        ell = rr.Ellipsoids3D(
            centers=[mean[:3]],
            half_sizes=half,
            quaternions=quats,
            colors=_paths.COLOR_CHOSEN,
            labels=[f"a{u.updated_state} updated"],
            show_labels=False,  # on the keyframe the trajectory labels; shown on hover
        )
        clock.log_at(rec, f"{base}/policy/distribution", t, ell, episode=u.episode)
        old = rr.Points3D(
            [u.old_mean[:3]],
            colors=(120, 120, 120, 255),
            radii=0.006,
            labels=[f"a{u.updated_state} before"],
            show_labels=False,  # beside the updated mean; shown on hover
        )
        clock.log_at(rec, f"{base}/policy/old_mean", t, old, episode=u.episode)


def log_trajectories(
    rec: rr.RecordingStream,
    base: str,
    clock: TimelineLookup,
    rollouts: Sequence[tuple[int, Rollout]],
    *,
    first_counter: int = 0,
) -> None:
    """Show the keyframe poses of each executed mean skill (its commanded poses) as frames.

    ``.../trajectory/{i}`` holds keyframe i of the latest mean-skill execution (Transform3D
    + axes), ``.../trajectory/path`` the line through them, labelled by keyframe. Rollout
    counters start at ``first_counter``.
    """
    ordered = sorted(rollouts, key=lambda p: rollout_start(*p))
    for counter, (t, r) in enumerate(ordered, start=first_counter):
        if not r.is_mean_rollout or len(r.commanded_poses) < 2:
            continue
        poses = np.asarray([p.to_array() for p in r.commanded_poses])
        start = rollout_start(t, r)
        kw = {"episode": r.episode, "rollout": counter}
        for i, p in enumerate(poses):
            frame = rr.Transform3D(translation=p[:3], quaternion=p[3:])
            axes = rr.TransformAxes3D(_paths.AXIS_LENGTH)
            clock.log_at(rec, f"{base}/trajectory/{i}", start, frame, axes, **kw)
        line = rr.LineStrips3D([poses[:, :3]], colors=_paths.COLOR_TRAJECTORY, radii=0.001)
        points = rr.Points3D(
            poses[:, :3],
            colors=_paths.COLOR_TRAJECTORY,
            radii=0.005,
            labels=[f"kf {i + 1}" for i in range(len(poses))],  # from 1, as everywhere
        )
        clock.log_at(rec, f"{base}/trajectory/path", start, line, points, **kw)
