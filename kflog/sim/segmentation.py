"""Segment the object of interest from a depth cloud (the code a real Kinect cloud goes through).

Pipeline (open3d): crop to the workspace box, drop points on the robot (self-filter
from the robot's link boxes, as real systems do with the arm's model), voxel
down-sample, find the table plane by RANSAC and keep what is above it, cluster with
DBSCAN and keep the largest cluster. The table is searched for in the bottom
``support_band`` of the crop box (the workspace box is set with its floor just below
the support surface), so a large horizontal face of the object (a cabinet top) is
never mistaken for the table. Labels are carried back to every input point, so
the result is a mask over the input (an organised cloud keeps its pixel layout).
RANSAC is seeded (``o3d.utility.random.seed``), so the result is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class SegmentationConfig:
    """Parameters of :func:`segment_object` (lengths in m)."""

    voxel_size: float = 0.01
    plane_threshold: float = 0.003
    ransac_iterations: int = 100
    support_band: float = 0.05
    cluster_eps: float = 0.03
    cluster_min_points: int = 5
    self_filter_padding: float = 0.012
    seed: int = 0


@dataclass(frozen=True)
class LinkBox:
    """A robot link's bounding box: ``frame`` (4x4, cloud frame) and local corners (3,)."""

    frame: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def _inside_links(pts: np.ndarray, links: list[LinkBox], pad: float) -> np.ndarray:
    hit = np.zeros(len(pts), dtype=bool)
    for lb in links:
        local = (pts - lb.frame[:3, 3]) @ lb.frame[:3, :3]
        hit |= np.all((local >= lb.lower - pad) & (local <= lb.upper + pad), axis=1)
    return hit


def _table_plane(pcd: o3d.geometry.PointCloud, cfg: SegmentationConfig,
                 threshold: float) -> np.ndarray | None:
    """Plane (a, b, c, d) with upward unit normal fitted by seeded RANSAC, or None."""
    if len(pcd.points) < 3:
        return None
    o3d.utility.random.seed(cfg.seed)
    model, inliers = pcd.segment_plane(distance_threshold=threshold, ransac_n=3,
                                       num_iterations=cfg.ransac_iterations)
    plane = np.asarray(model, dtype=float)
    plane /= np.linalg.norm(plane[:3])
    if plane[2] < 0:
        plane = -plane
    if plane[2] < 0.9 or len(inliers) < 10:  # not the (horizontal) table
        return None
    return plane


def segment_object(points: np.ndarray, crop_min: np.ndarray, crop_max: np.ndarray,
                   robot_links: list[LinkBox] | None = None,
                   config: SegmentationConfig | None = None,
                   plane_threshold: float | None = None) -> np.ndarray:
    """Mask of the object's points in a cloud.

    Parameters
    ----------
    points : array of shape (n, 3)
        Cloud in a frame whose z axis is roughly up (here the object frame); NaN rows
        are ignored.
    crop_min, crop_max : array of shape (3,)
        Workspace crop box in the same frame.
    robot_links : list of LinkBox, optional
        Robot link boxes in the same frame, removed before clustering.
    config : SegmentationConfig, optional
    plane_threshold : float, optional
        Overrides ``config.plane_threshold`` (e.g. raised for a noisy camera).

    Returns
    -------
    array of shape (n,), bool
        True for points of the object.
    """
    cfg = config or SegmentationConfig()
    thr = cfg.plane_threshold if plane_threshold is None else plane_threshold
    pts = np.asarray(points, dtype=float)
    idx = np.flatnonzero(_workspace_mask(pts, crop_min, crop_max, robot_links, cfg))
    out = np.zeros(len(pts), dtype=bool)
    if len(idx) >= cfg.cluster_min_points:
        out[idx[_largest_cluster_above_table(pts[idx], float(crop_min[2]), cfg, thr)]] = True
    return out


def _workspace_mask(pts: np.ndarray, crop_min: np.ndarray, crop_max: np.ndarray,
                    robot_links: list[LinkBox] | None, cfg: SegmentationConfig) -> np.ndarray:
    """Finite points inside the crop box and outside every (padded) robot link box."""
    keep = np.isfinite(pts).all(axis=1)
    keep[keep] = np.all((pts[keep] >= crop_min) & (pts[keep] <= crop_max), axis=1)
    if robot_links:
        idx = np.flatnonzero(keep)
        keep[idx[_inside_links(pts[idx], robot_links, cfg.self_filter_padding)]] = False
    return keep


def _largest_cluster_above_table(sub: np.ndarray, floor_z: float, cfg: SegmentationConfig,
                                 thr: float) -> np.ndarray:
    """Mask over ``sub`` (n, 3) of the largest DBSCAN cluster above the table plane."""
    down = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sub)).voxel_down_sample(
        cfg.voxel_size)
    dpts = np.asarray(down.points)
    band = np.flatnonzero(dpts[:, 2] < floor_z + cfg.support_band)
    plane = _table_plane(down.select_by_index(band.tolist()), cfg, thr)
    above = np.ones(len(sub), dtype=bool)
    if plane is not None:
        down = down.select_by_index(np.flatnonzero(dpts @ plane[:3] + plane[3] > thr).tolist())
        above = sub @ plane[:3] + plane[3] > thr
    sel = np.zeros(len(sub), dtype=bool)
    if len(down.points) < cfg.cluster_min_points:
        return sel
    labels = np.asarray(down.cluster_dbscan(eps=cfg.cluster_eps,
                                            min_points=cfg.cluster_min_points))
    if labels.max(initial=-1) < 0:
        return sel
    best = int(np.argmax(np.bincount(labels[labels >= 0])))
    obj_down = np.asarray(down.points)[labels == best]
    dist, _ = cKDTree(obj_down).query(sub[above], k=1, distance_upper_bound=cfg.cluster_eps)
    sel[np.flatnonzero(above)[np.isfinite(dist)]] = True
    return sel


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks of the same shape."""
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0
