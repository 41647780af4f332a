"""Coordinate frames as nested entities: ``world`` is the run's root, others hang below."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from replay import _paths
from replay._clock import TimelineLookup
from schemas import FrameTransform


class FrameTree:
    """Entity path of every frame, from the parent links seen in ``/tf``.

    Parameters
    ----------
    run : str
        Run label (entity-path part).
    transforms : sequence of FrameTransform
        Every transform of the log; only their parent/child names are used here.
    """

    def __init__(self, run: str, transforms: Sequence[FrameTransform]) -> None:
        self.root = _paths.world(run)
        self._parent: dict[str, str] = {}
        for tf in transforms:
            self.add(tf)

    def add(self, tf: FrameTransform) -> None:
        """Learn the parent link of ``tf`` (a live session learns them as they arrive)."""
        if tf.child_frame_id != "world" and tf.child_frame_id != tf.parent_frame_id:
            self._parent.setdefault(tf.child_frame_id, tf.parent_frame_id)

    def entity(self, frame: str) -> str:
        """Entity path of ``frame``; a frame with no known parent sits under ``world``."""
        if not frame or frame == "world":
            return self.root
        chain, seen = [frame], {frame}
        while (p := self._parent.get(chain[-1])) and p != "world" and p not in seen:
            chain.append(p)
            seen.add(p)
        return self.root + "".join(f"/{_paths.sanitize(f)}" for f in reversed(chain))


def log_transforms(
    rec: rr.RecordingStream,
    tree: FrameTree,
    clock: TimelineLookup,
    transforms: Sequence[tuple[int, FrameTransform]],
) -> None:
    """Log every frame transform as a time series of Transform3D on the child's entity."""
    rec.log(tree.root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    by_child: dict[str, list[tuple[int, FrameTransform]]] = {}
    for t, tf in transforms:
        by_child.setdefault(tf.child_frame_id, []).append((t, tf))
    for child, rows in by_child.items():
        if child == "world":
            continue
        times = [t for t, _ in rows]
        rec.send_columns(
            tree.entity(child),
            indexes=clock.columns(times),
            columns=rr.Transform3D.columns(
                translation=np.asarray([m.translation for _, m in rows]),
                quaternion=np.asarray([m.rotation for _, m in rows]),
            ),
        )
