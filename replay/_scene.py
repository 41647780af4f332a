"""3D content of one run: object clouds, end-effector path, keyframe frames."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from replay import _paths
from replay._clock import TimelineLookup
from replay._frames import FrameTree
from replay._geometry import transform_points
from schemas import EndEffectorPose, Keyframe, PointCloud


def log_clouds(
    rec: rr.RecordingStream,
    tree: FrameTree,
    clock: TimelineLookup,
    clouds: Sequence[tuple[int, str, PointCloud]],
) -> dict[str, int]:
    """Log point clouds, one entity per (topic, frame), as one column batch each.

    Non-finite points (invalid pixels of organised clouds) are dropped and the origin
    ``pose`` is applied, so points are in ``frame_id``.

    Returns
    -------
    dict
        Entity path -> number of clouds logged.
    """
    groups: dict[str, list[tuple[int, PointCloud]]] = {}
    for t, topic, cloud in clouds:
        leaf = _paths.sanitize(topic.strip("/").replace("/", "_")) or "cloud"
        groups.setdefault(f"{tree.entity(cloud.frame_id)}/{leaf}", []).append((t, cloud))
    counts = {}
    for entity, rows in groups.items():
        pts, cols, lengths = [], [], []
        for _, c in rows:
            keep = np.isfinite(c.points).all(axis=1)
            pts.append(transform_points(c.points[keep], c.pose.to_array()))
            cols.append(c.colors[keep] if c.colors is not None else None)
            lengths.append(int(keep.sum()))
        positions = np.concatenate(pts) if pts else np.zeros((0, 3), np.float32)
        if all(c is not None for c in cols):
            colors = np.concatenate(cols)
        else:
            colors = np.tile(np.asarray(_paths.COLOR_CLOUD, np.uint8), (positions.shape[0], 1))
        rec.send_columns(
            entity,
            indexes=clock.columns([t for t, _ in rows]),
            columns=rr.Points3D.columns(
                positions=positions, colors=colors, radii=np.full(positions.shape[0], 0.002)
            ).partition(lengths),
        )
        counts[entity] = len(rows)
    return counts


def log_ee(
    rec: rr.RecordingStream,
    tree: FrameTree,
    clock: TimelineLookup,
    poses: Sequence[tuple[int, EndEffectorPose]],
    run_plots: str,
    *,
    static: bool = True,
    path: bool = True,
) -> None:
    """Log the end-effector pose over time, its path, and its position as a plot.

    ``static`` and ``path`` false skip the static rows (axes, series names) and the path,
    for a caller that logs poses one at a time (``replay.log_to_rerun.SessionMapper``).

    The moving frame is ``.../ee`` (Transform3D columns + static axes). The path is
    ``.../ee_path``: a static line when the log has no rollouts, otherwise one strip per
    rollout logged at the rollout's start so the rollout timeline shows each in turn.
    Positions in the object frame are also plotted as ``{run_plots}/ee_position``.
    """
    by_frame: dict[str, list[tuple[int, EndEffectorPose]]] = {}
    for t, p in poses:
        by_frame.setdefault(p.frame_id, []).append((t, p))
    for frame, rows in by_frame.items():
        base = tree.entity(frame)
        times = np.asarray([t for t, _ in rows], dtype=np.int64)
        arr = np.asarray([p.pose.to_array() for _, p in rows])
        if static:
            rec.log(f"{base}/ee", rr.TransformAxes3D(_paths.AXIS_LENGTH), static=True)
        rec.send_columns(
            f"{base}/ee",
            indexes=clock.columns(times),
            columns=rr.Transform3D.columns(translation=arr[:, :3], quaternion=arr[:, 3:]),
        )
        if path:
            log_path(rec, f"{base}/ee_path", clock, times, arr[:, :3])
        if frame == "object":
            plot = f"{run_plots}/ee_position"
            if static:
                style = rr.SeriesLines(names=["x", "y", "z"], colors=list(_paths.XYZ_COLORS))
                rec.log(plot, style, static=True)
            rec.send_columns(
                plot,
                indexes=clock.columns(times),
                columns=rr.Scalars.columns(scalars=arr[:, :3].reshape(-1)).partition(
                    [3] * len(times)
                ),
            )


def log_path(
    rec: rr.RecordingStream, entity: str, clock: TimelineLookup, times: np.ndarray, xyz: np.ndarray,
    returns: Sequence[float] = (),
) -> None:
    """The end-effector path ``xyz`` (array of shape (n, 3)) sampled at ``times`` (ns):
    one static line without rollouts, else one strip per rollout in effect, coloured by
    that rollout's return (``returns[k]`` of the k-th rollout by start time, normalised
    [0, 250]: blue lowest, red highest; the initial execution and rollouts without a
    known return keep the end-effector colour)."""
    if not clock.has_rollouts:
        rec.log(
            entity,
            rr.LineStrips3D([xyz], colors=[_paths.COLOR_EE], radii=0.0012),
            static=True,
        )
        return
    # group by rollout; samples before the first rollout (the initial assessment) are -1
    counter = np.searchsorted(clock.rollout_starts, times, side="right") - 1
    starts, strips, colors = [], [], []
    for k in np.unique(counter):
        sel = counter == k
        if sel.sum() >= 2:
            starts.append(int(times[sel][0]))
            strips.append(xyz[sel])
            known = 0 <= k < len(returns)
            colors.append(
                tuple(int(c) for c in _paths.ramp(np.array([returns[k] / 250.0]))[0])
                if known else _paths.COLOR_EE
            )
    if strips:
        rec.send_columns(
            entity,
            indexes=clock.columns(starts),
            columns=rr.LineStrips3D.columns(strips=strips, colors=colors),
        )


def keyframe_sequences(
    keyframes: Sequence[tuple[int, Keyframe]],
) -> list[list[tuple[int, Keyframe]]]:
    """Split keyframes (in log-time order) into demonstrations: a new one starts whenever
    the index does not increase (a learn log holds every demonstration's keyframes)."""
    seqs: list[list[tuple[int, Keyframe]]] = []
    for t, kf in sorted(keyframes, key=lambda p: p[0]):
        if not seqs or kf.index <= seqs[-1][-1][1].index:
            seqs.append([])
        seqs[-1].append((t, kf))
    return seqs


def log_keyframes(
    rec: rr.RecordingStream,
    tree: FrameTree,
    clock: TimelineLookup,
    keyframes: Sequence[tuple[int, Keyframe]],
) -> None:
    """Log each keyframe as a frame (Transform3D + axes) and all of them as labelled points.

    A frame appears at the keyframe's log time on ``.../keyframes/{i}``; ``.../points``
    grows as keyframes arrive, with a line through them in order. When the log holds
    several demonstrations each gets its own ``.../keyframes/demo{n}`` sub-tree and colour.
    """
    seqs = keyframe_sequences(keyframes)
    for n, seq in enumerate(seqs):
        acc: list[Keyframe] = []
        for t, kf in seq:
            acc.append(kf)
            log_keyframe(rec, tree, clock, t, acc, n, len(seqs) > 1)


def log_keyframe(
    rec: rr.RecordingStream,
    tree: FrameTree,
    clock: TimelineLookup,
    t: int,
    acc: Sequence[Keyframe],
    n: int,
    several: bool,
) -> None:
    """Log keyframe ``acc[-1]`` (at ``t``) of demonstration ``n``; ``acc`` is that
    demonstration's keyframes so far, ``several`` whether the log holds more than one."""
    kf = acc[-1]
    color = _paths.RUN_COLORS[n % 6] if several else _paths.COLOR_KEYFRAME
    base = f"{tree.entity(kf.frame_id)}/keyframes" + (f"/demo{n}" if several else "")
    frame = rr.Transform3D(translation=kf.pose.position, quaternion=kf.pose.orientation)
    axes = rr.TransformAxes3D(_paths.AXIS_LENGTH * 1.5)
    clock.log_at(rec, f"{base}/{kf.index}", t, frame, axes, keyframe=kf.index)
    xyz = np.asarray([k.pose.position for k in acc])
    labels = [f"kf {k.index + 1}" + (f" {k.label}" if k.label else "") for k in acc]
    # with rollouts, the mean skill's trajectory (replay._model) labels the same spots
    points = rr.Points3D(
        xyz, colors=color, radii=0.006, labels=labels, class_ids=[k.index for k in acc],
        show_labels=not (clock.has_rollouts or several),
    )
    path = rr.LineStrips3D([xyz], colors=color, radii=0.001)
    clock.log_at(rec, f"{base}/points", t, points, path, keyframe=kf.index)
