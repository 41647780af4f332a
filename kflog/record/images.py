"""The camera's colour and depth images in a demonstration log.

Written by :class:`ImageStream` from the frame the camera captured for the sample's
object cloud, so recording images renders nothing more and draws nothing from the
depth noise's generator:

- ``CAMERA_RGB``: ``foxglove.CompressedImage``, PNG (lossless, 3 x 8 bit);
- ``CAMERA_DEPTH``: ``foxglove.RawImage``, ``16UC1`` millimetres, 0 where invalid;
- ``CAMERA_CALIBRATION``: ``foxglove.CameraCalibration``, once at t = 0;
- ``TF``: ``camera -> camera_optical`` at t = 0 (the optical frame looks along +z with
  y down; kflog's ``camera`` frame is OpenGL's, looking along -z with y up).

Images go with every keyframe and, between them, at ``hz`` (default ``IMAGE_HZ``) of log
time.
"""

from __future__ import annotations

import io
from collections.abc import Callable

import numpy as np

from kflog.constants import IMAGE_HZ, Frame, Topic
from kflog.log import LogWriter
from schemas import CameraCalibration, CompressedImage, FrameTransform, RawImage

#: The optical frame of the camera (x right, y down, z forward), below ``camera``.
CAMERA_OPTICAL = "camera_optical"
#: ``camera -> camera_optical``: a half turn about x (x, y, z, w).
_OPTICAL_ROTATION = [1.0, 0.0, 0.0, 0.0]


def encode_png(rgb: np.ndarray) -> bytes:
    """PNG bytes of an image (H, W, 3) uint8 (Pillow, zlib level 1: fast, lossless)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB").save(
        buf, format="PNG", compress_level=1)
    return buf.getvalue()


def depth_message(depth: np.ndarray, frame_id: str = CAMERA_OPTICAL) -> RawImage:
    """A ``16UC1`` depth image (mm, 0 invalid) of a depth map (H, W) in m (NaN invalid)."""
    d = np.asarray(depth, dtype=float)
    mm = np.where(np.isfinite(d), np.clip(np.round(d * 1000.0), 0, 65535), 0).astype("<u2")
    h, w = mm.shape
    return RawImage(frame_id=frame_id, width=w, height=h, image_encoding="16UC1", step=2 * w,
                    data=mm.tobytes())


def calibration_message(k: np.ndarray, width: int, height: int,
                        frame_id: str = CAMERA_OPTICAL) -> CameraCalibration:
    """The CameraCalibration of a distortion-free pinhole ``k`` (3, 3)."""
    k = np.asarray(k, dtype=float)
    p = np.concatenate([k, np.zeros((3, 1))], axis=1)
    return CameraCalibration(frame_id=frame_id, width=width, height=height,
                             distortion_model="plumb_bob", D=[0.0] * 5, K=k.ravel().tolist(),
                             P=p.ravel().tolist())


class ImageStream:
    """Writes the images of one demonstration as its samples and keyframes come.

    Parameters
    ----------
    w : LogWriter
    source : callable
        Returns the latest capture's ``(rgb (H, W, 3) uint8, depth (H, W) m)`` or None
        (``DepthCamera.last_images``).
    intrinsics : array of shape (3, 3)
        The camera's K (``DepthCamera.intrinsics``).
    hz : float
        Rate between keyframes (> 0).
    """

    def __init__(self, w: LogWriter, source: Callable[[], tuple[np.ndarray, np.ndarray] | None],
                 intrinsics: np.ndarray, *, hz: float = IMAGE_HZ) -> None:
        if not hz > 0:
            raise ValueError(f"the image rate must be > 0 Hz (got {hz!r})")
        self._w, self._source = w, source
        self._period = int(round(1e9 / hz))
        self._next: int | None = None
        self._last: int | None = None
        self._k = np.asarray(intrinsics, dtype=float)
        self._started = False
        self.written = 0

    def _start(self, width: int, height: int) -> None:
        self._started = True
        self._w.write(Topic.TF, FrameTransform(
            parent_frame_id=Frame.CAMERA.value, child_frame_id=CAMERA_OPTICAL,
            translation=[0.0, 0.0, 0.0], rotation=_OPTICAL_ROTATION), 0)
        self._w.write(Topic.CAMERA_CALIBRATION, calibration_message(self._k, width, height), 0)

    def _write(self, t: int) -> None:
        images = self._source()
        if images is None:
            return
        rgb, depth = images
        if not self._started:
            self._start(rgb.shape[1], rgb.shape[0])
        self._w.write(Topic.CAMERA_RGB, CompressedImage(frame_id=CAMERA_OPTICAL, format="png",
                                                        data=encode_png(rgb)), t)
        self._w.write(Topic.CAMERA_DEPTH, depth_message(depth), t)
        self._last = t
        self.written += 1

    def sample(self, t: int) -> None:
        """A stream sample at log time ``t`` (ns): images when the rate says so."""
        if self._next is None or t >= self._next:
            self._write(t)
            self._next = t + self._period

    def keyframe(self, t: int) -> None:
        """A keyframe reached at log time ``t`` (ns): images, unless already written at t."""
        if self._last != t:
            self._write(t)


__all__ = ["CAMERA_OPTICAL", "IMAGE_HZ", "ImageStream", "calibration_message",
           "depth_message", "encode_png"]
