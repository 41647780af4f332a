"""Entity paths, timeline names and colours shared by the Rerun logging code and the blueprint.

Layout (``run`` is one log's label, e.g. ``bo_pi2`` or the file stem)::

    /{run}/world/...                 3D scene, frames nested as entities (world -> object)
    /{run}/world/object/keyframes/i  keyframe poses (Transform3D + axes)
    /{run}/world/object/ee           end-effector pose over time, ``ee_path`` its path
    /{run}/world/object/dbn/...      action emissions (ellipsoids), failed states
    /{run}/world/object/policy/...   rollout candidates, chosen mean, search distribution,
                                     BO-PI2's scored UCB candidates (``policy/ucb/...``)
    /{run}/events                    text log (assessments, updates, episodes)
    /{run}/plots/...                 per-log series (belief, goal states, reward, progress)
    /returns/{run}/...               returns, one sub-tree per log so methods share a plot
    /foreign                         channels the reader could not decode
"""

from __future__ import annotations

import re
from enum import StrEnum

import numpy as np

#: Axis length (m) of keyframe and end-effector frames.
AXIS_LENGTH = 0.04


class Timeline(StrEnum):
    """Timelines every logged row may carry."""

    SIM_TIME = "sim_time"
    KEYFRAME = "keyframe"
    EPISODE = "episode"
    ROLLOUT = "rollout"
    #: Wall-clock time a live session's message was written (live sessions only).
    WALL_TIME = "wall_time"


#: RGBA colours (uint8).
COLOR_CLOUD = (150, 150, 160, 255)
COLOR_EE = (30, 144, 255, 255)
#: Keyframes (a dark orange: labels take their point's colour and must read on the
#: viewer's light label boxes); the executed mean skill's keyframes share it.
COLOR_KEYFRAME = (205, 105, 0, 255)
COLOR_TRAJECTORY = COLOR_KEYFRAME
COLOR_EMISSION = (70, 180, 110, 90)
COLOR_FAILED = (230, 30, 30, 255)
COLOR_CHOSEN = (255, 215, 0, 255)
COLOR_EXPECTED = (70, 180, 110, 255)
COLOR_OBSERVED = (230, 30, 30, 255)


def ramp(w: np.ndarray) -> np.ndarray:
    """RGBA colours from blue (``w`` = 0, lowest) to red (``w`` = 1, highest).

    Parameters
    ----------
    w : array of shape (n,)
        Values in [0, 1].

    Returns
    -------
    array of shape (n, 4), uint8
    """
    w = np.clip(np.asarray(w, dtype=float), 0.0, 1.0)
    return np.stack([255 * w, 60 + 0 * w, 255 * (1 - w), 255 + 0 * w], axis=1).astype(np.uint8)


#: Colours per run label, cycled, so methods are told apart on shared plots.
RUN_COLORS = (
    (31, 119, 180, 255),
    (255, 127, 14, 255),
    (44, 160, 44, 255),
    (214, 39, 40, 255),
    (148, 103, 189, 255),
    (140, 86, 75, 255),
)

#: Colours of goal states g0, g1, ... (cycled) in belief plots, apart from the run colours.
GOAL_COLORS = (
    (102, 194, 165, 255),
    (252, 141, 98, 255),
    (141, 160, 203, 255),
    (231, 138, 195, 255),
    (166, 216, 84, 255),
    (255, 217, 47, 255),
    (229, 196, 148, 255),
    (179, 179, 179, 255),
)

#: Colours of the x, y and z series of position plots (the axes' colours in 3D).
XYZ_COLORS = ((220, 50, 47, 255), (40, 160, 60, 255), (38, 110, 210, 255))


def tint(color: tuple[int, ...], amount: float) -> tuple[int, int, int, int]:
    """``color`` mixed with white (``amount`` > 0) or black (< 0), by ``|amount|`` in [0, 1].

    >>> tint((100, 0, 200, 255), 0.5)
    (178, 128, 228, 255)
    >>> tint((100, 0, 200, 255), -0.5)
    (50, 0, 100, 255)
    """
    rgb = np.asarray(color[:3], dtype=float)
    target = 255.0 if amount > 0 else 0.0
    mixed = rgb + abs(amount) * (target - rgb)
    r, g, b = (int(round(v)) for v in mixed)
    return (r, g, b, int(color[3]) if len(color) > 3 else 255)


def goal_colors(n: int) -> list[tuple[int, int, int, int]]:
    """Colours of goal states 0 .. n-1 (``GOAL_COLORS`` cycled)."""
    return [GOAL_COLORS[i % len(GOAL_COLORS)] for i in range(n)]


FOREIGN = "/foreign"


def sanitize(label: str) -> str:
    """Return ``label`` as one entity-path part: lower case, ``[a-z0-9_]`` only.

    >>> sanitize("BO-PI2 run 1")
    'bo_pi2_run_1'
    """
    out = re.sub(r"[^a-z0-9_]+", "_", label.lower()).strip("_")
    return out or "log"


def world(run: str) -> str:
    """Root entity of a run's 3D scene."""
    return f"/{run}/world"


def events(run: str) -> str:
    """Text-log entity of a run."""
    return f"/{run}/events"


def plots(run: str) -> str:
    """Root of a run's own time series."""
    return f"/{run}/plots"


def returns(run: str) -> str:
    """Root of a run's returns (under the shared ``/returns``)."""
    return f"/returns/{run}"
