"""Turn demonstration (and rollout) logs into the arrays the learners take.

This is the adapter between the log format and ``learners``: a demonstration log
holds ``Topic.KEYFRAME`` (poses in the object frame) and ``Topic.KEYFRAME_CLOUD`` (the
object cloud at each keyframe, same log time); the learners get arrays.

Every message of the log's trajectory (``EE_POSE``, ``TF``) is decoded too, so a log
with an implausible pose (beyond ``schemas.WORKSPACE_BOUND_M``) is refused even when its
keyframes are fine. Keyframes that share a log time cannot be told apart (their clouds
are keyed by it): the last one is kept, and a :class:`kflog.errors.DataWarning` says how
many were dropped (``Demonstration.duplicate_keyframes``).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kflog.constants import Topic
from kflog.errors import DataWarning, InputError, KflogError
from kflog.log import LogReader, RecoveredLogWarning
from schemas import Keyframe


@dataclass(frozen=True)
class Demonstration:
    """One demonstration read from a log.

    Attributes
    ----------
    path : Path
    task, teacher : str
    poses : array of shape (m, 7), keyframe poses (x, y, z, qx, qy, qz, qw), object frame
    clouds : list of m arrays of shape (n_i, 3), object cloud at each keyframe
    labels : list of m str
    times_ns : array of shape (m,), log time of each keyframe
    robot : str, the robot that recorded it (``SessionInfo.robot``)
    duplicate_keyframes : int, keyframes dropped for sharing a log time with another
    """

    path: Path
    task: str
    teacher: str
    poses: np.ndarray
    clouds: list[np.ndarray]
    labels: list[str]
    times_ns: np.ndarray
    robot: str = "franka_panda_sim"
    duplicate_keyframes: int = 0


def _sequences(kfs: dict[int, Keyframe]) -> list[list[int]]:
    """Keyframe times grouped into executions: a new one starts where the index drops."""
    seqs: list[list[int]] = []
    for t in sorted(kfs):
        if not seqs or kfs[t].index <= kfs[seqs[-1][-1]].index:
            seqs.append([])
        seqs[-1].append(t)
    return seqs


def _repaired(reader: LogReader) -> bool:
    last = None
    for m in reader.messages(Topic.EPISODE_SUMMARY):
        last = m.message
    return bool(last is not None and last.skill_success)


def read_demonstration(path: str | Path) -> Demonstration:
    """Read one demonstration from a log.

    A demonstration log (``kflog record``) holds one keyframe sequence. A rollout log
    (``kflog improve``) holds one per executed mean skill; its last one, the repaired
    skill, is the demonstration, and only when the repair succeeded.

    Raises
    ------
    InputError
        If the file is unreadable, has no session, keyframes lack their cloud, or a
        rollout log's repair did not succeed.
    """
    from kflog._kinds import not_a_kflog_log

    path = Path(path)
    why = not_a_kflog_log(path)
    if why is not None:
        raise InputError(why)
    if not path.is_file():
        raise InputError(f"{path}: no such demonstration log")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RecoveredLogWarning)
            reader = LogReader(path)
            session = reader.session
            kfs, clouds, shared = {}, {}, {}
            for m in reader.messages([Topic.KEYFRAME, Topic.KEYFRAME_CLOUD, Topic.EE_POSE,
                                      Topic.TF]):
                if m.topic == Topic.KEYFRAME:
                    if m.log_time_ns in kfs:
                        shared[m.log_time_ns] = shared.get(m.log_time_ns, 1) + 1
                    kfs[m.log_time_ns] = m.message
                elif m.topic == Topic.KEYFRAME_CLOUD:
                    clouds[m.log_time_ns] = m.message
            repaired = session is not None and session.kind == "improve" and _repaired(reader)
    except KflogError as exc:
        raise InputError(f"{path}: cannot read the demonstration: {exc}") from exc
    if session is None:
        raise InputError(f"{path}: no session info (metadata 'kflog.session'); not a kflog log?")
    if not kfs:
        raise InputError(f"{path}: no keyframes on topic {Topic.KEYFRAME}")
    dropped = sum(n - 1 for n in shared.values())
    if dropped:
        when = ", ".join(f"{t} ns ({n} keyframes)" for t, n in sorted(shared.items())[:3])
        warnings.warn(f"{path}: {dropped} keyframe(s) share the log time of another ({when}"
                      f"{', ...' if len(shared) > 3 else ''}) and were dropped; the last one "
                      "written at each time is kept", DataWarning, stacklevel=2)
    seqs = _sequences(kfs)
    if session.kind == "improve":
        if not repaired:
            raise InputError(f"{path}: the repair in this rollout log did not succeed, so "
                             "its executions are no demonstration of the skill")
        seqs = seqs[-1:]
    elif len(seqs) > 1:
        raise InputError(f"{path}: {len(seqs)} keyframe sequences in one {session.kind} log")
    times = seqs[0]
    missing = [kfs[t].index for t in times if t not in clouds]
    if missing:
        raise InputError(
            f"{path}: keyframe(s) {missing} have no cloud on topic {Topic.KEYFRAME_CLOUD} "
            "at the same log time"
        )
    return Demonstration(
        path=path, task=session.task, teacher=session.teacher,
        poses=np.stack([kfs[t].pose.to_array() for t in times]),
        clouds=[clouds[t].points[np.isfinite(clouds[t].points).all(1)] for t in times],
        labels=[kfs[t].label for t in times], times_ns=np.asarray(times, dtype=np.int64),
        robot=session.robot, duplicate_keyframes=dropped,
    )


def read_demonstrations(
    paths: Sequence[str | Path], task: str | None = None
) -> list[Demonstration]:
    """Read several demonstrations of one task.

    Raises
    ------
    InputError
        On an empty list, or demonstrations of different tasks (naming the files).
    """
    if not paths:
        raise InputError("no demonstration logs given")
    demos = [read_demonstration(p) for p in paths]
    want = task or demos[0].task
    other = [d for d in demos if d.task != want]
    if other:
        raise InputError(
            f"demonstrations of different tasks mixed together: {demos[0].path} is {want!r} "
            f"but {other[0].path} is {other[0].task!r}"
        )
    return demos
