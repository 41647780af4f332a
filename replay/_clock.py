"""Map log times to the four timelines: sim time, keyframe, episode, rollout.

A log's rows carry every timeline the log has: ``sim_time`` always (the MCAP log time),
``keyframe`` when it has keyframes, ``episode`` and ``rollout`` when it has rollouts. A row
at time t gets the keyframe / rollout in effect at t (the last one started at or before
t; rows before the first get 0), so scrubbing any timeline shows a consistent scene.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from replay._paths import Timeline
from schemas import Keyframe, Rollout


@dataclass(frozen=True)
class TimelineLookup:
    """Lookup tables from log time to keyframe, episode and rollout counters.

    It reads a written log's times onto the viewer's timelines; ``kflog``'s
    ``SessionClock`` (kflog/repair/log.py) is the writing side that places them.

    Attributes
    ----------
    keyframe_times : array of shape (n_keyframes,)
        Log times (ns) of the keyframe messages, sorted.
    keyframe_index : array of shape (n_keyframes,)
        Their keyframe indices.
    rollout_starts : array of shape (n_rollouts,)
        Start times (ns) of the rollouts, sorted; the position in this array is the
        global rollout counter shown on the ``rollout`` timeline.
    rollout_episode : array of shape (n_rollouts,)
        Episode of each rollout.
    wall_ns : int or None
        Unix-epoch ns at which a live session's message was written: rows then also carry
        the ``wall_time`` timeline (None offline).
    """

    keyframe_times: np.ndarray
    keyframe_index: np.ndarray
    rollout_starts: np.ndarray
    rollout_episode: np.ndarray
    wall_ns: int | None = None

    @classmethod
    def build(
        cls, keyframes: Sequence[tuple[int, Keyframe]], rollouts: Sequence[tuple[int, Rollout]]
    ) -> TimelineLookup:
        """Build from ``(log_time_ns, message)`` pairs of keyframes and rollouts."""
        kf = sorted(keyframes, key=lambda p: p[0])
        ro = sorted(rollouts, key=lambda p: rollout_start(*p))
        return cls(
            keyframe_times=np.asarray([t for t, _ in kf], dtype=np.int64),
            keyframe_index=np.asarray([m.index for _, m in kf], dtype=np.int64),
            rollout_starts=np.asarray([rollout_start(t, m) for t, m in ro], dtype=np.int64),
            rollout_episode=np.asarray([m.episode for _, m in ro], dtype=np.int64),
        )

    @property
    def has_rollouts(self) -> bool:
        """Whether the log has rollouts (then rows carry episode and rollout)."""
        return self.rollout_starts.size > 0

    @property
    def has_keyframes(self) -> bool:
        """Whether the log has keyframes (then rows carry keyframe)."""
        return self.keyframe_times.size > 0

    def rollout_counter(self, times_ns: np.ndarray) -> np.ndarray:
        """Global rollout counter in effect at each time, array of shape (n,)."""
        i = np.searchsorted(self.rollout_starts, np.asarray(times_ns), side="right") - 1
        return np.clip(i, 0, None)

    def values(
        self,
        times_ns: Sequence[int] | np.ndarray,
        *,
        keyframe: Sequence[int] | np.ndarray | None = None,
        episode: Sequence[int] | np.ndarray | None = None,
        rollout: Sequence[int] | np.ndarray | None = None,
    ) -> dict[Timeline, np.ndarray]:
        """Value on each timeline of rows logged at ``times_ns`` (ns), arrays of shape (n,).

        ``keyframe``, ``episode`` and ``rollout`` override the looked-up values.
        """
        t = np.asarray(times_ns, dtype=np.int64).reshape(-1)
        out = {Timeline.SIM_TIME: t}
        if keyframe is not None or self.has_keyframes:
            if keyframe is None:
                j = np.searchsorted(self.keyframe_times, t, side="right") - 1
                keyframe = np.where(j >= 0, self.keyframe_index[np.clip(j, 0, None)], 0)
            out[Timeline.KEYFRAME] = np.asarray(keyframe, dtype=np.int64).reshape(-1)
        if rollout is not None or episode is not None or self.has_rollouts:
            counter = self.rollout_counter(t)
            if episode is None:
                episode = self.rollout_episode[counter] if self.has_rollouts else 0 * t
            out[Timeline.EPISODE] = np.asarray(episode, dtype=np.int64).reshape(-1)
            out[Timeline.ROLLOUT] = np.asarray(
                counter if rollout is None else rollout, dtype=np.int64
            ).reshape(-1)
        if self.wall_ns is not None:
            out[Timeline.WALL_TIME] = np.full(t.shape, self.wall_ns, dtype=np.int64)
        return out

    def columns(
        self,
        times_ns: Sequence[int] | np.ndarray,
        *,
        keyframe: Sequence[int] | np.ndarray | None = None,
        episode: Sequence[int] | np.ndarray | None = None,
        rollout: Sequence[int] | np.ndarray | None = None,
    ) -> list[rr.TimeColumn]:
        """Time columns for ``send_columns`` (same arguments as :meth:`values`)."""
        vals = self.values(times_ns, keyframe=keyframe, episode=episode, rollout=rollout)
        return [
            rr.TimeColumn(name, duration=v.astype("timedelta64[ns]"))
            if name == Timeline.SIM_TIME
            else rr.TimeColumn(name, timestamp=v.astype("datetime64[ns]"))
            if name == Timeline.WALL_TIME
            else rr.TimeColumn(name, sequence=v)
            for name, v in vals.items()
        ]

    def log_at(
        self,
        rec: rr.RecordingStream,
        entity: str,
        time_ns: int,
        *archetypes: rr.AsComponents,
        keyframe: int | None = None,
        episode: int | None = None,
        rollout: int | None = None,
    ) -> None:
        """Log one row of ``archetypes`` at ``time_ns`` on every timeline of the log."""
        vals = self.values(
            [time_ns],
            keyframe=None if keyframe is None else [keyframe],
            episode=None if episode is None else [episode],
            rollout=None if rollout is None else [rollout],
        )
        rec.reset_time()
        for name, v in vals.items():
            if name == Timeline.SIM_TIME:
                rec.set_time(name, duration=np.timedelta64(int(v[0]), "ns"))
            elif name == Timeline.WALL_TIME:
                rec.set_time(name, timestamp=np.datetime64(int(v[0]), "ns"))
            else:
                rec.set_time(name, sequence=int(v[0]))
        rec.log(entity, *archetypes)
        rec.reset_time()


def shown_return(rollout: Rollout) -> float:
    """The return plotted for a rollout: its normalised [0, 250] return when logged, else R.

    Episode summaries report normalised returns, so rollouts use the same scale.
    """
    if rollout.normalised_return is not None:
        return float(rollout.normalised_return)
    return float(rollout.return_value)


def rollout_start(log_time_ns: int, rollout: Rollout) -> int:
    """Start time (ns) of a rollout: its ``start_time_ns`` when set, else its log time."""
    return rollout.start_time_ns if rollout.start_time_ns > 0 else log_time_ns
