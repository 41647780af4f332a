"""A transform buffer over a whole recording: ``/tf`` and ``/tf_static`` as a tree of edges.

Why a buffer of kflog's own and not ``pytransform3d.TemporalTransformManager``: an import
reads every transform of a bag once, then asks for one chain at many instants. What that
needs is small (about 150 lines, numpy and scipy only) and has to follow tf2's rules,
which a general transform graph does not: each frame has one parent, static edges hold at
every time, dynamic edges are interpolated (position linearly, orientation by slerp) and
never extrapolated beyond a stated tolerance, and a failed lookup must name the frames
the bag does have. Lookups are vectorised over times, so a 10 Hz stream over a chain of
any length costs one interpolation per edge.

Poses are 4x4 homogeneous matrices; ``lookup(target, source, t)`` returns the pose of
``source`` in ``target`` (tf2's ``lookupTransform(target, source, t)``), i.e. the matrix
that maps points in ``source`` coordinates to ``target`` coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from kflog.errors import InputError, shown
from schemas import WORKSPACE_BOUND_M, beyond_workspace


def strip_frame(name: str) -> str:
    """A frame name without the leading ``/`` that ROS 1 era publishers add."""
    return name.lstrip("/")


def quaternion_norm(q: np.ndarray) -> float:
    """The length of a quaternion, without overflow: components of 1e300 give 2e300, not
    inf and a RuntimeWarning (NaN for a non-finite one)."""
    q = np.asarray(q, dtype=float)
    if not np.isfinite(q).all():
        return float("nan")
    m = float(np.abs(q).max())
    return m * float(np.linalg.norm(q / m)) if m > 0 else 0.0


def slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions.

    Parameters
    ----------
    q0, q1 : array of shape (n, 4)
        Unit quaternions (x, y, z, w); ``q1`` is flipped where needed to take the short
        way round.
    s : array of shape (n,)
        Fractions in [0, 1].

    Returns
    -------
    array of shape (n, 4), unit quaternions.
    """
    q0 = np.asarray(q0, dtype=float)
    q1 = np.array(q1, dtype=float)
    s = np.asarray(s, dtype=float)[:, None]
    dot = np.sum(q0 * q1, axis=1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-9
    safe = np.where(near, 1.0, sin)
    w0 = np.where(near, 1.0 - s, np.sin((1.0 - s) * theta) / safe)
    w1 = np.where(near, s, np.sin(s * theta) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def matrices(translations: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """Homogeneous matrices of shape (n, 4, 4) from translations (n, 3) and quaternions (n, 4)."""
    m = np.zeros((len(translations), 4, 4))
    m[:, :3, :3] = Rotation.from_quat(quats).as_matrix()
    m[:, :3, 3] = translations
    m[:, 3, 3] = 1.0
    return m


@dataclass
class _Edge:
    """The transforms of one child frame in its parent (times in ns, sorted once finalised)."""

    parent: str
    static: bool
    topic: str = "/tf"
    times: list[int] = field(default_factory=list)
    translations: list[np.ndarray] = field(default_factory=list)
    quats: list[np.ndarray] = field(default_factory=list)
    _arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times (n,) int64, translations (n, 3), quaternions (n, 4), sorted, one per stamp."""
        if self._arrays is None:
            t = np.asarray(self.times, dtype=np.int64)
            order = np.argsort(t, kind="stable")
            t = t[order]
            last = np.append(t[1:] != t[:-1], True)  # of equal stamps the last one written
            idx = order[last]
            self._arrays = (t[last], np.asarray(self.translations)[idx],
                            np.asarray(self.quats)[idx])
        return self._arrays

    def duplicates(self) -> tuple[int, int, int | None]:
        """Samples dropped because an earlier one has their stamp: (count, how many of
        them differ from the sample kept, the first such stamp or None)."""
        t = np.asarray(self.times, dtype=np.int64)
        if self.static or len(t) < 2:
            return 0, 0, None
        order = np.argsort(t, kind="stable")
        ts = t[order]
        dropped = np.flatnonzero(ts[1:] == ts[:-1])  # sample order[i] shares order[i + 1]'s
        if not len(dropped):
            return 0, 0, None
        trans, quats = np.asarray(self.translations), np.asarray(self.quats)
        kept = {int(s): i for i, s in enumerate(ts)}  # the last of each stamp
        differ = sum(
            1 for i in dropped
            if not (np.array_equal(trans[order[i]], trans[order[kept[int(ts[i])]]])
                    and np.array_equal(quats[order[i]], quats[order[kept[int(ts[i])]]])))
        return len(dropped), differ, int(ts[dropped[0]])


class EdgeSamples(NamedTuple):
    """The samples of one edge: ``child``'s pose in ``parent`` at ``times`` (ns, sorted).

    A static edge has one sample (the latest ``/tf_static`` value), valid at every time.
    """

    parent: str
    child: str
    static: bool
    topic: str
    times: np.ndarray
    translations: np.ndarray
    quats: np.ndarray


class TfBuffer:
    """Every transform of a recording, looked up at any time along chains of any length.

    Parameters
    ----------
    source : str
        What the transforms come from (the bag path), named in every error.
    tolerance_ns : int
        How far beyond its first or last stamp a dynamic edge is held at that value
        (tf2 refuses any extrapolation; a little slack lets a keyframe stamped a few ms
        before the first transform still be read). Default 0.
    """

    def __init__(self, source: str = "", tolerance_ns: int = 0) -> None:
        self.source = source
        self.tolerance_ns = int(tolerance_ns)
        self._edges: dict[str, _Edge] = {}

    # ------------------------------------------------------------------ filling
    def add(self, parent: str, child: str, stamp_ns: int, translation: np.ndarray,
            rotation: np.ndarray, *, static: bool, topic: str = "/tf") -> None:
        """Add the pose of ``child`` in ``parent`` at ``stamp_ns`` (ignored when static).

        Parameters
        ----------
        parent, child : str
            Frame names (a leading ``/`` is dropped).
        stamp_ns : int
        translation : array of shape (3,)
        rotation : array of shape (4,)
            Quaternion (x, y, z, w); normalised here.
        static : bool
            From ``/tf_static``: valid at every time, the latest one wins.
        topic : str
            Named in errors.

        Raises
        ------
        InputError
            On a frame given two parents, on both ``/tf`` and ``/tf_static``, on a zero
            quaternion, or on a translation beyond the workspace bound
            (``schemas.WORKSPACE_BOUND_M``), naming the frames, the stamp and the value.
        """
        parent, child = strip_frame(parent), strip_frame(child)
        q = np.asarray(rotation, dtype=float)
        translation = np.asarray(translation, dtype=float)
        where = (f"{self.source}: {topic}: transform {shown(parent)} -> {shown(child)} at "
                 f"{stamp_ns} ns")
        if not np.isfinite(translation).all():
            raise InputError(f"{where}: translation {translation.tolist()} is not finite")
        n = quaternion_norm(q)
        if not np.isfinite(n) or n < 1e-9:
            raise InputError(f"{where}: rotation {q.tolist()} is not finite or a zero "
                             "quaternion")
        far = beyond_workspace(np.asarray(translation, dtype=float))
        if far is not None:
            raise InputError(  # frame names repr-quoted: escaped, as read from the bag
                f"{self.source}: {topic}: transform {parent!r} -> {child!r} at {stamp_ns} ns: "
                f"translation {'xyz'[far[0]]} = {far[1]:.6g} m is beyond the workspace bound "
                f"of +-{WORKSPACE_BOUND_M:g} m (schemas.WORKSPACE_BOUND_M)")
        edge = self._edges.get(child)
        if edge is None:
            edge = self._edges[child] = _Edge(parent=parent, static=static, topic=topic)
        elif edge.parent != parent:
            raise InputError(f"{self.source}: {topic}: frame {child!r} has two parents, "
                             f"{edge.parent!r} and {parent!r}; a tf tree gives each frame one")
        elif edge.static != static:
            raise InputError(f"{self.source}: frame {child!r} (parent {parent!r}) is on both "
                             "/tf and /tf_static")
        if static:
            edge.times, edge.translations, edge.quats = [], [], []
        edge.times.append(int(stamp_ns))
        edge.translations.append(np.asarray(translation, dtype=float))
        edge.quats.append(q / n)
        edge._arrays = None

    # ------------------------------------------------------------------ queries
    def edges(self, topics: tuple[str, ...] = ("/tf", "/tf_static")) -> list[EdgeSamples]:
        """Every edge first added from one of ``topics``, its samples sorted by stamp.

        The importer writes these to the log's ``/tf``; edges from a PoseStamped topic or
        the config's fixed object pose are left out by the default ``topics``.
        """
        out = []
        for child, e in sorted(self._edges.items()):
            if e.topic in topics:
                t, trans, quats = e.arrays()
                out.append(EdgeSamples(e.parent, child, e.static, e.topic, t, trans, quats))
        return out

    def duplicate_stamps(self) -> list[tuple[str, str, int, int, int]]:
        """Dynamic edges with samples that repeat an earlier sample's stamp.

        Returns
        -------
        list of (parent, child, dropped, differing, first stamp ns)
            ``dropped`` samples were left out (the last of each stamp is used),
            ``differing`` of them had another value than the one used.
        """
        out = []
        for child, e in sorted(self._edges.items()):
            n, differ, first = e.duplicates()
            if n:
                out.append((e.parent, child, n, differ, int(first)))
        return out

    @property
    def frames(self) -> list[str]:
        """Every frame named in the buffer, sorted."""
        return sorted(set(self._edges) | {e.parent for e in self._edges.values()})

    def has_frame(self, frame: str) -> bool:
        """True if ``frame`` is a parent or child of some transform."""
        frame = strip_frame(frame)
        return frame in self._edges or any(e.parent == frame for e in self._edges.values())

    def parent(self, frame: str) -> str | None:
        """The parent of ``frame``, None for a root."""
        e = self._edges.get(strip_frame(frame))
        return None if e is None else e.parent

    def is_static(self, frame: str) -> bool:
        """True if ``frame``'s edge to its parent is static (or it is a root)."""
        e = self._edges.get(strip_frame(frame))
        return e is None or e.static

    def _check(self, frame: str) -> str:
        frame = strip_frame(frame)
        if not self.has_frame(frame):
            known = ", ".join(map(shown, self.frames)) or "(none: the bag has no transforms)"
            raise InputError(f"{self.source}: frame {frame!r} is not in /tf or /tf_static; "
                             f"known frames: {known}")
        return frame

    def ancestors(self, frame: str) -> list[str]:
        """``frame`` and its parents up to the root of its tree, in that order."""
        chain = [self._check(frame)]
        while (p := self.parent(chain[-1])) is not None:
            if p in chain:
                raise InputError(f"{self.source}: /tf has a cycle through {p!r}")
            chain.append(p)
        return chain

    def root(self, frame: str) -> str:
        """The root of ``frame``'s tree."""
        return self.ancestors(frame)[-1]

    def _path(self, target: str, source: str) -> tuple[list[str], list[str]]:
        """Frames below the common ancestor on each side: (target side, source side)."""
        up_t, up_s = self.ancestors(target), self.ancestors(source)
        common = next((f for f in up_s if f in up_t), None)
        if common is None:
            raise InputError(
                f"{self.source}: frames {target!r} and {source!r} are not connected in /tf: "
                f"{target!r} hangs below {up_t[-1]!r}, {source!r} below {up_s[-1]!r}")
        return up_t[:up_t.index(common)], up_s[:up_s.index(common)]

    def chain(self, target: str, source: str) -> list[str]:
        """The frames from ``target`` to ``source`` through their common ancestor."""
        t_side, s_side = self._path(target, source)
        common = self.ancestors(source)[len(s_side)]
        return [*t_side, common, *reversed(s_side)]

    def dynamic_edges(self, target: str, source: str) -> list[tuple[str, str, str, int, int]]:
        """The dynamic edges of the chain from ``target`` to ``source``: ``(parent, child,
        topic, first stamp ns, last stamp ns)`` of each."""
        t_side, s_side = self._path(target, source)
        out = []
        for child in [*t_side, *s_side]:
            e = self._edges[child]
            if not e.static:
                times = e.arrays()[0]
                out.append((e.parent, child, e.topic, int(times[0]), int(times[-1])))
        return out

    def span(self, target: str, source: str) -> tuple[int, int] | None:
        """The time range (ns) every dynamic edge of the chain covers, without the
        tolerance; None if the chain is all static."""
        lo, hi = None, None
        for *_, a, b in self.dynamic_edges(target, source):
            lo, hi = (a, b) if lo is None else (max(lo, a), min(hi, b))
        return None if lo is None else (lo, hi)

    def _edge_at(self, child: str, times: np.ndarray) -> np.ndarray:
        """Pose of ``child`` in its parent at ``times`` (n,): array of shape (n, 4, 4)."""
        e = self._edges[child]
        t, trans, quats = e.arrays()
        n = len(times)
        if e.static or len(t) == 1:
            if not e.static:
                self._check_range(child, e, t, times)
            return np.broadcast_to(matrices(trans[-1:], quats[-1:]), (n, 4, 4)).copy()
        self._check_range(child, e, t, times)
        tc = np.clip(times, t[0], t[-1])
        hi = np.clip(np.searchsorted(t, tc, side="right"), 1, len(t) - 1)
        lo = hi - 1
        s = (tc - t[lo]).astype(float) / (t[hi] - t[lo]).astype(float)
        pos = trans[lo] + s[:, None] * (trans[hi] - trans[lo])
        return matrices(pos, slerp(quats[lo], quats[hi], s))

    def _check_range(self, child: str, e: _Edge, t: np.ndarray, times: np.ndarray) -> None:
        bad = (times < t[0] - self.tolerance_ns) | (times > t[-1] + self.tolerance_ns)
        if bad.any():
            when = int(times[np.argmax(bad)])
            raise InputError(
                f"{self.source}: {e.topic}: no transform {shown(e.parent)} -> {shown(child)} at "
                f"t = {when} ns; "
                f"the bag has it from {int(t[0])} to {int(t[-1])} ns ({len(t)} stamps)")

    def lookup(self, target: str, source: str, times: np.ndarray | int) -> np.ndarray:
        """Pose of ``source`` in ``target`` at ``times``.

        Parameters
        ----------
        target, source : str
            Frame names.
        times : int or array of shape (n,)
            Instants (ns, the bag's clock).

        Returns
        -------
        array of shape (n, 4, 4), or (4, 4) for a scalar time.

        Raises
        ------
        InputError
            On an unknown frame (listing the known ones), unconnected frames, or a time
            outside a dynamic edge's range (naming the edge and its range).
        """
        scalar = np.ndim(times) == 0
        t = np.atleast_1d(np.asarray(times, dtype=np.int64))
        t_side, s_side = self._path(target, source)
        a_t = np.broadcast_to(np.eye(4), (len(t), 4, 4)).copy()  # common <- target
        for child in reversed(t_side):
            a_t = a_t @ self._edge_at(child, t)
        a_s = np.broadcast_to(np.eye(4), (len(t), 4, 4)).copy()  # common <- source
        for child in reversed(s_side):
            a_s = a_s @ self._edge_at(child, t)
        out = np.linalg.inv(a_t) @ a_s
        return out[0] if scalar else out


def add_tf_message(buffer: TfBuffer, msg: Any, topic: str, received_ns: int) -> None:
    """Add every transform of a ``tf2_msgs/msg/TFMessage`` (``/tf`` or ``/tf_static``).

    A transform with a zero stamp gets the message's receive time.
    """
    for ts in msg.transforms:
        tr, r = ts.transform.translation, ts.transform.rotation
        stamp = int(ts.header.stamp.sec) * 1_000_000_000 + int(ts.header.stamp.nanosec)
        buffer.add(ts.header.frame_id, ts.child_frame_id, stamp or received_ns,
                   np.array([tr.x, tr.y, tr.z]), np.array([r.x, r.y, r.z, r.w]),
                   static=topic == "/tf_static", topic=topic)


def read_tf(bag: Any, tolerance_ns: int = 0) -> TfBuffer:
    """Every ``/tf`` and ``/tf_static`` transform of an open :class:`kflog.ros2.bag.Bag`.

    For looking at a bag's frames (``read_tf(bag).frames``, ``.chain(a, b)``); the
    importer fills its buffer in the same pass as its other small topics.
    """
    buffer = TfBuffer(str(bag.path), tolerance_ns)
    topics = [t for t in ("/tf", "/tf_static") if bag.topics.get(t) == "tf2_msgs/msg/TFMessage"]
    for topic, received, msg in bag.messages(topics):
        add_tf_message(buffer, msg, topic, received)
    return buffer


__all__ = ["EdgeSamples", "TfBuffer", "add_tf_message", "matrices", "quaternion_norm",
           "read_tf", "slerp", "strip_frame"]
