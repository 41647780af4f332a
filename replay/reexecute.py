"""Re-execute a recorded demonstration in the simulation and compare.

A demonstration is replayed as its keyframe poses, in one motion as it was recorded,
from the task's start state (``reset`` with the session's seed and the logged initial
object joint position), through :func:`kflog.execution.run_chunks`, the executor's own
path. The replayed end-effector path is compared sample by sample (both are 10 Hz from
the start of the motion) with the logged one, and the simulator's success test at the
end with the logged ground truth.

A repair log's executions are replayed exactly by :mod:`replay.repair_replay`, from what
the log records of each (its reset seed, window and commanded poses).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from kflog.constants import Topic
from kflog.errors import InputError
from kflog.execution import run_chunks
from kflog.log import LogReader
from schemas import EndEffectorPose, Keyframe, ObjectGroundTruth, Pose

#: A demonstration whose logged start is farther than this (m) from the home pose gets a
#: move to that start first (the report says so).
PREFIX_TOL_M = 0.01


@dataclass(frozen=True)
class Segment:
    """What to re-execute and what the log says happened.

    Attributes
    ----------
    source : str
        e.g. ``"demonstration (5 keyframes)"``.
    task : str
    seed : int
    poses : array of shape (K, 7)
        Commanded poses (object frame).
    logged_ee : array of shape (n, 7)
        Logged end-effector poses over the segment, 10 Hz.
    logged_truth : ObjectGroundTruth or None
        Logged ground truth at the end of the segment (None when the log has none).
    start_q : float or None
        Logged object joint position at the start (None: the task's default).
    notes : list of str
    """

    source: str
    task: str
    seed: int
    poses: np.ndarray
    logged_ee: np.ndarray
    logged_truth: ObjectGroundTruth | None
    start_q: float | None
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class ReplayReport:
    """Deviation of the re-execution from the log, and whether the outcome matches.

    Attributes
    ----------
    segment : Segment
    replayed_ee : array of shape (n', 7)
        Replayed end-effector poses (10 Hz, after any move to the logged start).
    position_dev_m : array of shape (min(n, n'),)
        Per-sample position deviation from the logged sample at the same time.
    angle_dev_rad : array of shape (min(n, n'),)
    keyframe_dev_m : array of shape (K,)
        Distance of the replayed pose at each keyframe instant from the commanded pose.
    replayed_truth : ObjectGroundTruth
        Ground truth at the end of the re-execution.
    replayed_t_ns : array of shape (n',)
        Sample times (ns, from 0 at the first replayed sample).
    path_dev_m : array of shape (n',)
        Distance of each replayed sample from the logged path (time-independent).
    """

    segment: Segment
    replayed_ee: np.ndarray
    position_dev_m: np.ndarray
    angle_dev_rad: np.ndarray
    keyframe_dev_m: np.ndarray
    replayed_truth: ObjectGroundTruth
    replayed_t_ns: np.ndarray
    path_dev_m: np.ndarray

    def messages(self) -> list[tuple[str, int, object]]:
        """The re-execution as ``(topic, log_time_ns, message)`` triples (for the viewer)."""
        out: list[tuple[str, int, object]] = [
            (
                Topic.KEYFRAME,
                int(self.replayed_t_ns[0]) if self.replayed_t_ns.size else 0,
                Keyframe(index=i, pose=Pose.from_array(p), label="commanded"),
            )
            for i, p in enumerate(self.segment.poses)
        ]
        for t, p in zip(self.replayed_t_ns, self.replayed_ee, strict=True):
            out.append((Topic.EE_POSE, int(t), EndEffectorPose(pose=Pose.from_array(p))))
        return out

    @property
    def outcome_matches(self) -> bool | None:
        """Replayed success equals the logged success (None when the log has none)."""
        logged = self.segment.logged_truth
        return None if logged is None else logged.success == self.replayed_truth.success

    def format(self) -> str:
        """A short human-readable report."""
        s, dev = self.segment, self.position_dev_m
        logged = s.logged_truth
        lines = [
            f"re-executed {s.source} of task {s.task} (seed {s.seed}, {len(s.poses)} poses)",
            f"  samples: logged {len(s.logged_ee)}, replayed {len(self.replayed_ee)}",
        ]
        if dev.size:
            path = self.path_dev_m
            lines += [
                f"  end-effector path deviation: mean {path.mean() * 1e3:.2f} mm, max "
                f"{path.max() * 1e3:.2f} mm (distance of each replayed sample to the logged path)",
                f"  same-time deviation: mean {dev.mean() * 1e3:.2f} mm, max "
                f"{dev.max() * 1e3:.2f} mm, final {dev[-1] * 1e3:.2f} mm, max angle "
                f"{np.degrees(self.angle_dev_rad.max()):.2f} deg",
            ]
        lines.append(f"  reached keyframes within {self.keyframe_dev_m.max() * 1e3:.2f} mm")
        r = self.replayed_truth
        if logged is None:
            lines.append(
                f"  outcome: replayed success={r.success} (progress {r.progress:.2f});"
                " the log has no ground truth to compare"
            )
        else:
            verdict = "MATCHES" if self.outcome_matches else "DIFFERS FROM"
            lines.append(
                f"  outcome {verdict} the log: logged success={logged.success} (progress "
                f"{logged.progress:.2f}), replayed success={r.success} (progress "
                f"{r.progress:.2f})"
            )
        lines += [f"  note: {n}" for n in s.notes]
        return "\n".join(lines)


def _stream(
    reader: LogReader, start: int | None = None, end: int | None = None
) -> tuple[np.ndarray, list[ObjectGroundTruth]]:
    topics = [Topic.EE_POSE, Topic.GROUND_TRUTH]
    ee, truth = [], []
    for m in reader.messages(topics, start_ns=start, end_ns=None if end is None else end + 1):
        if isinstance(m.message, EndEffectorPose) and m.message.frame_id == "object":
            ee.append(m.message.pose.to_array())
        elif isinstance(m.message, ObjectGroundTruth):
            truth.append(m.message)
    return np.asarray(ee, dtype=float).reshape(-1, 7), truth


def _session(reader: LogReader) -> tuple[str, int]:
    if reader.session is None:
        raise InputError(f"{reader.path}: no session info; cannot tell which task to simulate")
    return reader.session.task, reader.session.seed


def demonstration_segment(reader: LogReader) -> Segment:
    """The keyframes of a demonstration log, with its logged stream and outcome."""
    task, seed = _session(reader)
    kfs = sorted(
        (m.message for m in reader.messages(Topic.KEYFRAME) if isinstance(m.message, Keyframe)),
        key=lambda k: k.index,
    )
    if not kfs:
        raise InputError(f"{reader.path}: no keyframes on {Topic.KEYFRAME} to re-execute")
    ee, truth = _stream(reader)
    return Segment(
        source=f"demonstration ({len(kfs)} keyframes)",
        task=task,
        seed=seed,
        poses=np.stack([k.pose.to_array() for k in kfs]),
        logged_ee=ee,
        logged_truth=truth[-1] if truth else None,
        start_q=truth[0].joint_positions[0] if truth and truth[0].joint_positions else None,
    )


def path_distance(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance of each point to the polyline ``path``.

    Parameters
    ----------
    points : array of shape (n, 3)
    path : array of shape (m, 3)
        Vertices of the polyline (m >= 1).

    Returns
    -------
    array of shape (n,)
        Euclidean distance (m) to the nearest point of any segment of ``path``.
    """
    points, path = np.asarray(points, float), np.asarray(path, float)
    if len(path) == 1:
        return np.linalg.norm(points - path[0], axis=1)
    a, b = path[:-1], path[1:]
    ab = b - a
    denom = np.maximum((ab * ab).sum(axis=1), 1e-18)
    s = np.clip(((points[:, None, :] - a[None]) * ab[None]).sum(axis=2) / denom, 0.0, 1.0)
    nearest = a[None] + s[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - nearest, axis=2).min(axis=1)


def _deviation(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = min(len(a), len(b))
    if n == 0:
        return np.zeros(0), np.zeros(0)
    pos = np.linalg.norm(a[:n, :3] - b[:n, :3], axis=1)
    ra, rb = Rotation.from_quat(a[:n, 3:]), Rotation.from_quat(b[:n, 3:])
    return pos, (ra.inv() * rb).magnitude()


def reexecute(segment: Segment) -> ReplayReport:
    """Run ``segment`` in a fresh simulation of its task and compare with the log."""
    from kflog.sim.env import PandaTaskEnv  # lazy: pybullet is slow to import

    with PandaTaskEnv(segment.task) as env:
        options = None if segment.start_q is None else {"start_q": segment.start_q}
        env.reset(seed=segment.seed, options=options)
        notes = list(segment.notes)
        logged = segment.logged_ee
        here = env.ee_pose()
        gap = float(np.linalg.norm(logged[0, :3] - here[:3])) if len(logged) else 0.0
        if gap > PREFIX_TOL_M:
            env.execute(logged[:1], capture_clouds=False, capture_keyframe_clouds=False)
            notes.append(
                f"the logged segment starts {gap:.3f} m from the start pose: moved there "
                "first, with the object in its start state"
            )
        # one motion through every keyframe, as a demonstration is recorded
        ex = run_chunks(env, [segment.poses], capture_clouds=False,
                        capture_keyframe_clouds=False)
        t, ee, reached = ex.t_ns, ex.ee_pose, ex.keyframe_ee_pose
        truth = env.ground_truth()
    pos, ang = _deviation(logged, ee)
    kf = np.linalg.norm(reached[:, :3] - segment.poses[:, :3], axis=1)
    seg = replace(segment, notes=notes)
    along = path_distance(ee[:, :3], logged[:, :3]) if len(logged) else np.zeros(0)
    return ReplayReport(seg, ee, pos, ang, kf, truth, t - (t[0] if t.size else 0), along)
