"""``--camera-noise``, shared by ``record``, ``execute``, ``improve`` and ``experiment``."""

from __future__ import annotations

import argparse

from kflog.app.cli import _types as ty
from kflog.constants import CAMERA_NOISE_STD

#: Largest depth noise the flag takes (m at 1 m): 100 mm would bury any object.
MAX_CAMERA_NOISE = 0.1


def add_camera_noise_argument(p: argparse.ArgumentParser, *aliases: str) -> None:
    """Add ``--camera-noise M`` (dest ``camera_noise``; ``aliases``, e.g. ``--noise``, too).

    The std (m) of the simulated camera's axial depth noise at 1 m, growing with depth
    squared (``kflog.sim.CameraConfig.noise_std``); default
    ``kflog.constants.CAMERA_NOISE_STD``, Kinect v1-like; 0 is noise-free.
    """
    p.add_argument("--camera-noise", *aliases, dest="camera_noise", metavar="M",
                   type=ty.float_in(0.0, MAX_CAMERA_NOISE), default=CAMERA_NOISE_STD,
                   help="depth-camera noise: std (m) of the axial depth noise at 1 m, growing "
                        f"with depth squared (default {CAMERA_NOISE_STD}, Kinect v1-like; 0: "
                        "noise-free, as before the flag existed)")
