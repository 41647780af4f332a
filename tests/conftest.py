"""Shared test factories (small and generic)."""

from __future__ import annotations

import numpy as np
import pytest

import schemas as s


def make_pose(x: float = 0.1, y: float = 0.2, z: float = 0.3) -> s.Pose:
    """A pose at (x, y, z) with the identity orientation."""
    return s.Pose(position=[x, y, z], orientation=[0.0, 0.0, 0.0, 1.0])


def make_session(**overrides: object) -> s.SessionInfo:
    """A valid SessionInfo; keyword arguments override fields."""
    fields = {"task": "close-box-1", "object_name": "box", "software_version": "test"}
    fields.update(overrides)
    return s.SessionInfo(**fields)


def make_cloud(n: int = 12, seed: int = 0, organised: bool = False) -> s.PointCloud:
    """A small coloured cloud of ``n`` points (organised as a 2-row image if asked)."""
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 3))
    if organised:
        points[0] = np.nan  # an invalid pixel
    colors = rng.integers(0, 256, size=(n, 4))
    return s.PointCloud(
        points=points, colors=colors, width=n // 2 if organised else 0, height=2 if organised else 0
    )


@pytest.fixture
def session() -> s.SessionInfo:
    """A valid SessionInfo."""
    return make_session()


@pytest.fixture(name="make_pose")
def _make_pose_fixture():
    """The ``make_pose`` factory."""
    return make_pose


@pytest.fixture(name="make_cloud")
def _make_cloud_fixture():
    """The ``make_cloud`` factory."""
    return make_cloud
