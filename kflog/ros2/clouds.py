"""The cloud pass of an import: PointCloud2 messages -> segmented object clouds.

Each cloud is moved into the object frame with the tf at its header stamp and segmented
by the simulation's open3d pipeline (:func:`kflog.sim.segmentation.segment_object`: crop
box, optional boxes around the arm, table plane, largest cluster). One pass over the
topic keeps, for each keyframe, the cloud stamped nearest to it (only its bytes; a cloud
is decoded only when it is used) and segments a thinned stream for people to look at.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from kflog.constants import Frame
from kflog.errors import InputError
from kflog.ros2.bag import Bag, header_stamp_ns
from kflog.ros2.config import ImportConfig
from kflog.ros2.pointcloud2 import Cloud, decode
from kflog.ros2.tf_buffer import TfBuffer, strip_frame
from schemas import WORKSPACE_BOUND_M, PointCloud, beyond_workspace


@dataclass(frozen=True)
class ObjectClouds:
    """The segmented clouds of one bag (object frame).

    Attributes
    ----------
    keyframes : list of (int, PointCloud)
        Stamp (ns) and object cloud of the cloud nearest each keyframe, in keyframe order.
    stream : list of (int, PointCloud)
        The object-cloud stream at ``object_cloud_hz`` (clouds that cannot be placed in
        the object frame, or segment to nothing, are left out).
    frame : str
        The clouds' frame (the camera).
    """

    keyframes: list[tuple[int, PointCloud]]
    stream: list[tuple[int, PointCloud]]
    frame: str


class CloudSegmenter:
    """Segment the object from a bag's clouds.

    Parameters
    ----------
    tf : TfBuffer
    object_frame : str
    crop_min, crop_max : arrays of shape (3,)
        Crop box in the object frame (m).
    config : ImportConfig
        Its ``segmentation`` and ``self_filter`` are used.
    bag : Bag
    topic : str
        The PointCloud2 topic; bag and topic are named in errors.
    at : callable
        Formats an instant (ns) for errors.
    """

    def __init__(self, tf: TfBuffer, object_frame: str, crop_min: np.ndarray,
                 crop_max: np.ndarray, config: ImportConfig, bag: Bag, topic: str,
                 at: Callable[[int], str]) -> None:
        from kflog.sim.segmentation import SegmentationConfig

        self.tf, self.object, self.cfg = tf, object_frame, config
        self.crop_min, self.crop_max = crop_min, crop_max
        self.bag, self.topic, self.at = bag, topic, at
        self.where = f"{bag.path}: {topic}"
        s = config.segmentation
        self.seg = SegmentationConfig(
            voxel_size=s.voxel_size, plane_threshold=s.plane_threshold,
            ransac_iterations=s.ransac_iterations, support_band=s.support_band,
            cluster_eps=s.cluster_eps, cluster_min_points=s.cluster_min_points,
            self_filter_padding=0.0, seed=s.seed)

    def segment(self, cloud: Cloud) -> tuple[PointCloud, int]:
        """The object cloud (object frame, float32, colours kept) and the points in the crop box.

        Raises
        ------
        InputError
            A cloud without frame_id, with a point beyond the workspace bound
            (``schemas.WORKSPACE_BOUND_M``), or no transform to the object frame at its
            stamp.
        """
        from kflog.sim.segmentation import LinkBox, segment_object

        t = cloud.stamp_ns
        if not cloud.frame_id:
            raise InputError(f"{self.where}: the cloud at {self.at(t)} has no header.frame_id")
        far = beyond_workspace(cloud.points)
        if far is not None:
            i, v = far
            raise InputError(
                f"{self.where}: the cloud at {self.at(t)} in frame {cloud.frame_id!r}: point "
                f"{i // 3} {'xyz'[i % 3]} = {v:.6g} m is beyond the workspace bound of "
                f"+-{WORKSPACE_BOUND_M:g} m (schemas.WORKSPACE_BOUND_M)")
        try:
            m = self.tf.lookup(self.object, cloud.frame_id, t)
            boxes = [LinkBox(self.tf.lookup(self.object, b.frame, t), np.asarray(b.lower),
                             np.asarray(b.upper)) for b in self.cfg.self_filter]
        except InputError as exc:
            raise InputError(f"{exc} (the cloud on {self.topic} at {self.at(t)})") from None
        pts = cloud.points @ m[:3, :3].T + m[:3, 3]
        inside = int(np.all((pts >= self.crop_min) & (pts <= self.crop_max), axis=1).sum())
        mask = segment_object(pts, self.crop_min, self.crop_max, boxes, self.seg)
        colors = None if cloud.colors is None else cloud.colors[mask]
        return PointCloud(frame_id=Frame.OBJECT.value, points=pts[mask].astype(np.float32),
                          colors=colors), inside

    def decode(self, raw: bytes, msgtype: str, t: int) -> Cloud:
        """Decode one PointCloud2 message stamped ``t``."""
        return decode(self.bag.deserialize(raw, msgtype, self.topic),
                      f"{self.where}: cloud at {self.at(t)}")


def read_clouds(seg: CloudSegmenter, keyframes_ns: np.ndarray) -> ObjectClouds:
    """One pass over the cloud topic: the object cloud nearest each keyframe, and the stream.

    Parameters
    ----------
    seg : CloudSegmenter
        Its bag, topic and config (``max_cloud_gap_s``, ``object_cloud_hz``).
    keyframes_ns : array of shape (m,)
        Keyframe instants (ns, the bag's clock).

    Raises
    ------
    InputError
        No cloud within ``max_cloud_gap_s`` of a keyframe, a keyframe cloud that cannot
        be decoded or placed, or one that is empty after segmentation.
    """
    bag, topic, config = seg.bag, seg.topic, seg.cfg
    gap_ns = int(config.max_cloud_gap_s * 1e9)
    best: list[tuple[int, int, bytes, str] | None] = [None] * len(keyframes_ns)
    period = int(1e9 / config.object_cloud_hz) if config.object_cloud_hz > 0 else 0
    stream, next_t, n = [], None, 0
    for _, received, raw, msgtype in bag.raw([topic]):
        n += 1
        t = header_stamp_ns(raw) or received
        gaps = np.abs(keyframes_ns - t)
        for k in np.flatnonzero(gaps <= gap_ns):
            if best[k] is None or gaps[k] < best[k][0]:
                best[k] = (int(gaps[k]), t, bytes(raw), msgtype)
        if period and (next_t is None or t >= next_t):
            next_t = t + period
            try:
                cloud, _ = seg.segment(seg.decode(raw, msgtype, t))
            except InputError:
                continue  # a stream cloud is only for looking at; keyframe clouds are checked
            if len(cloud.points):
                stream.append((t, cloud))
    out, frame = [], ""
    for k, b in enumerate(best):
        if b is None:
            raise InputError(
                f"{bag.path}: {topic}: no cloud within {config.max_cloud_gap_s} s of keyframe "
                f"{k + 1} at {seg.at(int(keyframes_ns[k]))} ({n} clouds on the topic; config "
                "max_cloud_gap_s)")
        _, t, raw, msgtype = b
        decoded = seg.decode(raw, msgtype, t)
        frame = frame or strip_frame(decoded.frame_id)
        cloud, inside = seg.segment(decoded)
        if not len(cloud.points):
            raise InputError(
                f"{bag.path}: {topic}: the cloud at {seg.at(t)} (keyframe {k + 1}) is empty "
                f"after segmentation: {len(decoded.points)} finite points, {inside} in the crop "
                f"box {seg.crop_min.tolist()} .. {seg.crop_max.tolist()} (object frame "
                f"{seg.object!r})")
        out.append((t, cloud))
    return ObjectClouds(keyframes=out, stream=stream, frame=frame)


__all__ = ["CloudSegmenter", "ObjectClouds", "read_clouds"]
