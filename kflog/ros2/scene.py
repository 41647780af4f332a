"""What a depth camera at a task's camera pose sees of an object cloud and the table.

The export (:mod:`kflog.ros2.exporter`) turns a log's segmented object cloud back into
the scene a real rig records: the object plus the table plane (z = 0 of the object
frame), in the camera's optical frame (z forward, x right, y down), unorganised or as an
organised depth image with NaN pixels. The pinhole camera has the simulated Kinect's
vertical field of view (``kflog.sim.camera.CameraConfig.fov_v_deg``, 43 deg) at any
size, so a cloud recorded at the same size lands on the pixels it came from.
"""

from __future__ import annotations

import numpy as np

#: Camera pose (object frame) of a log whose task kflog does not know.
DEFAULT_CAMERA_EYE = (0.4, -0.65, 0.45)
DEFAULT_CAMERA_TARGET = (0.0, 0.0, 0.08)
#: Half extent (m) of the table plane around the object, and the camera's range (m).
TABLE_HALF = 0.7
CAMERA_RANGE = (0.4, 4.0)
FOV_V_DEG = 43.0
#: Colours (r, g, b, a) of object and table points when the log's clouds have none.
OBJECT_RGBA = (176, 120, 64, 255)
TABLE_RGBA = (200, 200, 190, 255)


def camera_pose(task: str) -> np.ndarray:
    """Pose (4, 4) of the optical frame (z forward, x right, y down) in the object frame."""
    from kflog.sim.tasks import TASKS

    spec = TASKS.get(task)
    eye = np.asarray(spec.camera_eye if spec else DEFAULT_CAMERA_EYE, dtype=float)
    target = np.asarray(spec.camera_target if spec else DEFAULT_CAMERA_TARGET, dtype=float)
    f = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    m = np.eye(4)
    m[:3, :3] = np.stack([right, -up, f], axis=1)
    m[:3, 3] = eye
    return m


#: camera_link (x forward, y left, z up) -> optical frame (z forward, x right, y down).
LINK_T_OPTICAL = np.eye(4)
LINK_T_OPTICAL[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _rays(width: int, height: int) -> np.ndarray:
    """Unit-depth rays (h*w, 3) of the depth image's pixels, optical frame, row-major."""
    ty = np.tan(np.deg2rad(FOV_V_DEG) / 2.0)
    tx = ty * width / height
    u = (2.0 * (np.arange(width) + 0.5) / width - 1.0) * tx
    v = (2.0 * (np.arange(height) + 0.5) / height - 1.0) * ty
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)], axis=1)


def _table(obj_T_opt: np.ndarray, width: int, height: int) -> np.ndarray:
    """The table plane as the depth camera sees it: points (h*w, 3), optical frame, NaN = none."""
    rays = _rays(width, height)
    d = rays @ obj_T_opt[:3, :3].T  # ray directions in the object frame
    o = obj_T_opt[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -o[2] / d[:, 2]
    hit = o + s[:, None] * d
    ok = (s > 0) & (np.abs(hit[:, 0]) <= TABLE_HALF) & (np.abs(hit[:, 1]) <= TABLE_HALF)
    depth = np.where(ok, s, np.nan)
    depth[(depth < CAMERA_RANGE[0]) | (depth > CAMERA_RANGE[1])] = np.nan
    return rays * depth[:, None]


def _project(pts: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel index (k,) of optical-frame points (k, 3) and which land in the image."""
    ty = np.tan(np.deg2rad(FOV_V_DEG) / 2.0)
    tx = ty * width / height
    z = pts[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        i = np.rint((pts[:, 0] / z / tx + 1.0) * width / 2.0 - 0.5)
        j = np.rint((pts[:, 1] / z / ty + 1.0) * height / 2.0 - 0.5)
    ok = (z > 0) & (i >= 0) & (i < width) & (j >= 0) & (j < height)
    idx = np.where(ok, j * width + i, 0).astype(np.int64)
    return idx, ok


def scene_cloud(points: np.ndarray, colors: np.ndarray | None, opt_T_obj: np.ndarray,
                width: int, height: int, *, organised: bool,
                ) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The object's cloud and the table, in the optical frame, as the camera sees them.

    Parameters
    ----------
    points : array of shape (k, 3)
        Object points in the object frame.
    colors : array of shape (k, 4), uint8, or None
    opt_T_obj : array of shape (4, 4)
        Pose of the object frame in the optical frame.
    width, height : int
        The depth image's size.
    organised : bool
        Return the image (h*w points, NaN where nothing is hit) instead of the points hit.

    Returns
    -------
    points : array of shape (n, 3), optical frame (NaN rows in an organised cloud)
    colors : array of shape (n, 4), uint8
    width, height : int
        ``n`` x 1 unorganised, else the image size.
    """
    w, h = width, height
    obj = points @ opt_T_obj[:3, :3].T + opt_T_obj[:3, 3]
    ocol = np.broadcast_to(np.asarray(OBJECT_RGBA, dtype=np.uint8), (len(obj), 4)) \
        if colors is None else np.asarray(colors, dtype=np.uint8)
    table = _table(np.linalg.inv(opt_T_obj), w, h)
    tcol = np.broadcast_to(np.asarray(TABLE_RGBA, dtype=np.uint8), (len(table), 4))
    if not organised:
        keep = np.isfinite(table).all(axis=1)
        return (np.concatenate([obj, table[keep]]), np.concatenate([ocol, tcol[keep]]),
                len(obj) + int(keep.sum()), 1)
    img, col = table.copy(), np.array(tcol)
    idx, ok = _project(obj, w, h)
    order = np.argsort(-obj[:, 2])  # far first, so the nearest point of a pixel is kept
    order = order[ok[order]]
    img[idx[order]] = obj[order]
    col[idx[order]] = ocol[order]
    return img, col, w, h


__all__ = ["LINK_T_OPTICAL", "camera_pose", "scene_cloud"]
