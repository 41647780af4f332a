"""Keyframe instants from the messages of a keyframe topic.

A keyframe is marked by a message on the topic: at its header stamp when it has a header
(``std_msgs/msg/Header`` itself, ``geometry_msgs/msg/PoseStamped``, ``sensor_msgs/msg/Joy``,
...), else at its receive time (``std_msgs/msg/Empty``, ``std_msgs/msg/Bool``, ...). A
zero stamp (a publisher that never set it) falls back to the receive time too. Two
message types are read more closely:

- ``sensor_msgs/msg/Joy``: only a press counts, button ``N`` going 0 -> 1 (the button is
  taken as released before the first message); ``--keyframe-button N`` is required;
- ``std_msgs/msg/Bool``: only messages with ``data: true`` count.

A ``geometry_msgs/msg/PoseStamped`` keyframe also carries a pose (the lab published the
keyframe pose itself), kept for the importer; a position beyond the workspace bound
(``schemas.WORKSPACE_BOUND_M``) is refused.

Marks that share a stamp are one keyframe (the last one's pose is kept): they are counted
in ``Marks.duplicates`` so the importer can warn, since five presses on one stamp (a
publisher that stamps with a stale clock) silently became one keyframe before.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from kflog.errors import InputError
from kflog.ros2.pointcloud2 import stamp_ns
from kflog.ros2.tf_buffer import quaternion_norm
from schemas import WORKSPACE_BOUND_M, beyond_workspace

JOY = "sensor_msgs/msg/Joy"
BOOL = "std_msgs/msg/Bool"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
HEADER = "std_msgs/msg/Header"


@dataclass(frozen=True)
class Marks:
    """The keyframes found on a topic.

    Attributes
    ----------
    times_ns : array of shape (m,), int64
        Keyframe instants (ns, the bag's clock), sorted, without repeats.
    clock : {"header", "receive"}
        Where the instants came from (``receive`` if any message had no usable stamp).
    poses : list of (frame_id, array of shape (7,)) or None
        The PoseStamped keyframes' poses, in ``times_ns`` order; None for other types.
    n_messages : int
        Messages on the topic.
    duplicates : int
        Marks dropped because an earlier mark has their stamp (the last one is kept).
    duplicate_stamps : list of int
        The stamps (ns) that more than one mark had, sorted.
    """

    times_ns: np.ndarray
    clock: str
    poses: list[tuple[str, np.ndarray]] | None
    n_messages: int
    duplicates: int = 0
    duplicate_stamps: tuple[int, ...] = ()

    def duplicate_warning(self, where: str,
                          at: Callable[[int], str] | None = None) -> str | None:
        """The warning to give about marks that share a stamp, or None.

        ``at`` formats a stamp (default ``t = N ns``).
        """
        if not self.duplicates:
            return None
        fmt = at or (lambda t: f"t = {t} ns")
        shown = ", ".join(fmt(t) for t in self.duplicate_stamps[:3])
        more = ", ..." if len(self.duplicate_stamps) > 3 else ""
        kept = len(self.times_ns)
        return (f"{where}: {self.duplicates + kept} keyframe marks but {kept} distinct "
                f"stamp(s): {self.duplicates} mark(s) repeat the stamp of another ({shown}"
                f"{more}) and were merged with it into one keyframe (the last one's pose "
                "kept); check the publisher's clock")


def _stamp(msg: Any, msgtype: str) -> int:
    if msgtype == HEADER:
        return stamp_ns(msg.stamp)
    header = getattr(msg, "header", None)
    return stamp_ns(header.stamp) if header is not None else 0


def _pose7(msg: Any) -> np.ndarray:
    p, q = msg.pose.position, msg.pose.orientation
    return np.array([p.x, p.y, p.z, q.x, q.y, q.z, q.w], dtype=float)


def find_marks(messages: Iterable[tuple[int, Any]], msgtype: str, *, button: int | None,
               where: str) -> Marks:
    """Keyframe instants from ``(receive time ns, message)`` pairs of one topic.

    Parameters
    ----------
    messages : iterable of (int, message)
        In receive order.
    msgtype : str
        The topic's message type.
    button : int or None
        The Joy button marking keyframes (required for, and only for, Joy).
    where : str
        ``bag: topic``, named in errors.

    Raises
    ------
    InputError
        Joy without a button (or a button on another type), a button index the Joy
        messages do not have.
    """
    if msgtype == JOY and button is None:
        raise InputError(f"{where} is {JOY}; say which button marks a keyframe with "
                         "--keyframe-button N")
    if button is not None and msgtype != JOY:
        raise InputError(f"{where}: --keyframe-button {button} needs a {JOY} topic (this one "
                         f"is {msgtype})")
    marks: dict[int, tuple[str, np.ndarray]] = {}
    repeated: set[int] = set()
    clock, n, pressed, dup = "header", 0, False, 0
    for received, msg in messages:
        n += 1
        if msgtype == JOY:
            if button >= len(msg.buttons):
                have = (f"{len(msg.buttons)} buttons (0..{len(msg.buttons) - 1})" if
                        len(msg.buttons) else "no buttons")
                raise InputError(f"{where}: --keyframe-button {button} but the Joy messages have "
                                 f"{have}")
            down = bool(msg.buttons[button])
            press, pressed = down and not pressed, down
            if not press:
                continue
        elif msgtype == BOOL and not msg.data:
            continue
        t = _stamp(msg, msgtype)
        if t <= 0:
            t, clock = received, "receive"
        if t in marks:
            dup += 1
            repeated.add(t)
        if msgtype == POSE_STAMPED:
            pose = _pose7(msg)
            n_q = quaternion_norm(pose[3:])
            if not np.isfinite(pose).all() or n_q < 1e-9:
                raise InputError(f"{where}: the PoseStamped at {t} ns is not a pose "
                                 f"(position {pose[:3].tolist()}, quaternion {pose[3:].tolist()})")
            far = beyond_workspace(pose[:3])
            if far is not None:
                raise InputError(
                    f"{where}: the PoseStamped at {t} ns in frame {msg.header.frame_id!r}: "
                    f"position {'xyz'[far[0]]} = {far[1]:.6g} m is beyond the workspace "
                    f"bound of +-{WORKSPACE_BOUND_M:g} m (schemas.WORKSPACE_BOUND_M)")
            pose[3:] /= n_q
            marks[t] = (str(msg.header.frame_id), pose)
        else:
            marks[t] = ("", np.zeros(7))
    times = np.array(sorted(marks), dtype=np.int64)
    poses = [marks[int(t)] for t in times] if msgtype == POSE_STAMPED else None
    return Marks(times_ns=times, clock=clock, poses=poses, n_messages=n, duplicates=dup,
                 duplicate_stamps=tuple(sorted(repeated)))


__all__ = ["BOOL", "HEADER", "JOY", "POSE_STAMPED", "Marks", "find_marks"]
