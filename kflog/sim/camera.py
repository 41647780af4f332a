"""A simulated depth camera like the Kinect v1 (the paper's sensor).

The Kinect v1 gives 640x480 depth images with a field of view of about 57 x 43 degrees,
a range of about 0.4-4 m and an axial noise that grows with the square of the depth
(about 1.5 mm at 1 m; Nguyen, Izadi and Lovell 2012). :class:`CameraConfig` keeps that
field of view at any resolution; learning uses a low resolution for speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kflog.constants import (
    CAMERA_HEIGHT,
    CAMERA_NOISE_STD,
    CAMERA_WIDTH,
    RECORD_CAMERA_HEIGHT,
    RECORD_CAMERA_WIDTH,
)
from kflog.sim._pybullet import pybullet
from kflog.sim.world import BulletClient


@dataclass(frozen=True)
class CameraConfig:
    """Depth camera settings.

    Attributes
    ----------
    width, height : int
        Image size in pixels (Kinect v1: 640 x 480; default
        ``kflog.constants.RECORD_CAMERA_WIDTH`` x ``RECORD_CAMERA_HEIGHT``, 160 x 120, for
        speed; :func:`learning_camera` is lower still).
    fov_v_deg : float
        Vertical field of view (degrees); the horizontal one follows from the aspect
        ratio (43 deg at 4:3 gives 55 deg, close to the Kinect's 57).
    min_range, max_range : float
        Valid depth range (m); pixels outside are invalid (NaN).
    noise_std : float
        Standard deviation (m) of the axial depth noise at 1 m depth; it scales with
        depth squared. 0 (the class default) disables noise; 0.0015 is Kinect-like, the
        default of :func:`learning_camera` and ``--camera-noise``.
    """

    width: int = RECORD_CAMERA_WIDTH
    height: int = RECORD_CAMERA_HEIGHT
    fov_v_deg: float = 43.0
    min_range: float = 0.4
    max_range: float = 4.0
    noise_std: float = 0.0

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise ValueError(f"camera resolution must be at least 8x8 (got {self.width}x"
                             f"{self.height})")
        if self.noise_std < 0:
            raise ValueError(f"noise_std must be >= 0 (got {self.noise_std})")


#: The paper's sensor at full resolution.
KINECT_V1 = CameraConfig(width=640, height=480, noise_std=0.0015)


def learning_camera(noise_std: float = CAMERA_NOISE_STD) -> CameraConfig:
    """The camera of learning, execution and repair.

    Parameters
    ----------
    noise_std : float
        Depth noise std (m) at 1 m (``--camera-noise``); default
        ``kflog.constants.CAMERA_NOISE_STD``, Kinect v1-like. 0 is noise-free.

    Returns
    -------
    CameraConfig
        ``kflog.constants.CAMERA_WIDTH`` x ``CAMERA_HEIGHT`` (80 x 60), lower than the
        class default (160 x 120): the goal features need no more.
    """
    return CameraConfig(width=CAMERA_WIDTH, height=CAMERA_HEIGHT, noise_std=noise_std)

_NEAR, _FAR = 0.1, 5.0


@dataclass(frozen=True)
class DepthFrame:
    """One depth capture.

    Attributes
    ----------
    points : array of shape (height * width, 3)
        Organised cloud in the world frame, row-major; NaN where the depth is invalid.
    depth : array of shape (height, width)
        Depth along the optical axis (m), NaN where invalid.
    mask : array of shape (height, width) or None
        pybullet's segmentation mask (body unique ids), only when requested.
    """

    points: np.ndarray
    depth: np.ndarray
    mask: np.ndarray | None


class DepthCamera:
    """A fixed depth camera looking from ``eye`` at ``target`` (world frame, m)."""

    def __init__(self, client: BulletClient, config: CameraConfig, eye: np.ndarray,
                 target: np.ndarray) -> None:
        self.client = client
        self.config = config
        self.eye = np.asarray(eye, dtype=float)
        aspect = config.width / config.height
        self._view = client.computeViewMatrix(self.eye.tolist(), list(map(float, target)),
                                              [0.0, 0.0, 1.0])
        self._proj = client.computeProjectionMatrixFOV(config.fov_v_deg, aspect, _NEAR, _FAR)
        view = np.asarray(self._view, dtype=float).reshape(4, 4).T
        self.world_T_camera = np.linalg.inv(view)  # OpenGL camera: looks along -z
        ty = np.tan(np.deg2rad(config.fov_v_deg) / 2.0)
        tx = ty * aspect
        u = (2.0 * (np.arange(config.width) + 0.5) / config.width - 1.0) * tx
        v = (1.0 - 2.0 * (np.arange(config.height) + 0.5) / config.height) * ty
        uu, vv = np.meshgrid(u, v)
        self._rays = np.stack([uu.ravel(), vv.ravel(), -np.ones(uu.size)], axis=1)
        self._last: tuple[object, np.ndarray] | None = None  # (pybullet's rgb, depth)

    def intrinsics(self) -> np.ndarray:
        """The pinhole matrix K (3, 3) of the optical frame (x right, y down, z forward),
        pixel centres at integer coordinates (ROS ``CameraInfo``)."""
        cfg = self.config
        f = 0.5 * cfg.height / np.tan(np.deg2rad(cfg.fov_v_deg) / 2.0)  # square pixels
        return np.array([[f, 0.0, (cfg.width - 1) / 2.0], [0.0, f, (cfg.height - 1) / 2.0],
                         [0.0, 0.0, 1.0]])

    def last_images(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The colour and depth images of the latest :meth:`capture` (None before one).

        Returns
        -------
        rgb : array of shape (height, width, 3), uint8
        depth : array of shape (height, width), float
            As the capture measured it (noise included), m, NaN where invalid.
        """
        if self._last is None:
            return None
        cfg = self.config
        rgb = np.asarray(self._last[0], dtype=np.uint8).reshape(cfg.height, cfg.width, 4)
        return rgb[:, :, :3], self._last[1]

    def capture(self, rng: np.random.Generator | None = None, *,
                with_mask: bool = False) -> DepthFrame:
        """Render a depth frame; ``rng`` draws the depth noise when ``noise_std > 0``."""
        cfg = self.config
        flags = 0 if with_mask else pybullet.ER_NO_SEGMENTATION_MASK
        _, _, rgb, zbuf, seg = self.client.getCameraImage(
            cfg.width, cfg.height, self._view, self._proj, renderer=pybullet.ER_TINY_RENDERER,
            flags=flags)
        zbuf = np.asarray(zbuf, dtype=float).reshape(cfg.height, cfg.width)
        depth = _FAR * _NEAR / (_FAR - (_FAR - _NEAR) * zbuf)
        if cfg.noise_std > 0 and rng is not None:
            depth = depth + rng.normal(0.0, 1.0, depth.shape) * cfg.noise_std * depth**2
        depth[(depth < cfg.min_range) | (depth > cfg.max_range)] = np.nan
        self._last = (rgb, depth)  # converted only when asked for (last_images)
        cam = self._rays * depth.reshape(-1, 1)
        pts = cam @ self.world_T_camera[:3, :3].T + self.world_T_camera[:3, 3]
        mask = np.asarray(seg, dtype=np.int64).reshape(cfg.height, cfg.width) if with_mask \
            else None
        return DepthFrame(points=pts, depth=depth, mask=mask)
