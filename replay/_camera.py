"""The camera's images: a pinhole (its frustum in 3D) with the colour and depth images.

Entities below the frame of the images (``camera_optical``, under ``camera``)::

    .../camera/camera_optical/image        Pinhole (static, from CameraCalibration)
    .../camera/camera_optical/image/rgb    EncodedImage (PNG / JPEG) over time
    .../camera/camera_optical/image/depth  DepthImage (16UC1 mm, or 32FC1 m) over time
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from replay._clock import TimelineLookup
from replay._frames import FrameTree
from schemas import CameraCalibration, CompressedImage, RawImage

#: Distance (m) at which the viewer draws the image plane of the frustum.
IMAGE_PLANE_M = 0.15


def image_entity(tree: FrameTree, frame_id: str) -> str:
    """The pinhole's entity of images in ``frame_id``."""
    return f"{tree.entity(frame_id)}/image"


def log_calibration(rec: rr.RecordingStream, tree: FrameTree, cal: CameraCalibration) -> str:
    """Log the pinhole of ``cal`` (static); returns its entity.

    ``K`` has pixel centres at integer coordinates (ROS); Rerun's have them at +0.5.
    """
    k = np.asarray(cal.K, dtype=float).reshape(3, 3).copy()
    k[0, 2] += 0.5
    k[1, 2] += 0.5
    entity = image_entity(tree, cal.frame_id)
    rec.log(entity, rr.Pinhole(image_from_camera=k, resolution=[cal.width, cal.height],
                               camera_xyz=rr.ViewCoordinates.RDF,
                               image_plane_distance=IMAGE_PLANE_M), static=True)
    return entity


def log_images(rec: rr.RecordingStream, tree: FrameTree, clock: TimelineLookup,
               rgb: Sequence[tuple[int, CompressedImage]],
               depth: Sequence[tuple[int, RawImage]]) -> None:
    """Log colour images (encoded, as they are in the log) and depth images over time."""
    for t, img in rgb:
        media = {"png": "image/png", "jpeg": "image/jpeg", "jpg": "image/jpeg"}.get(
            img.format.lower())
        clock.log_at(rec, f"{image_entity(tree, img.frame_id)}/rgb", t,
                     rr.EncodedImage(contents=img.data, media_type=media))
    for t, img in depth:
        if img.image_encoding not in ("16UC1", "32FC1"):
            continue
        meter = 1000.0 if img.image_encoding == "16UC1" else 1.0
        clock.log_at(rec, f"{image_entity(tree, img.frame_id)}/depth", t,
                     rr.DepthImage(img.to_array(), meter=meter, colormap="turbo"))


__all__ = ["image_entity", "log_calibration", "log_images"]
