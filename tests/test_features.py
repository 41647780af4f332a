"""Goal features: descriptor properties, PCA, and progress tracking on synthetic clouds."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import spearmanr

from learners.features import (
    ENCODERS,
    GoalFeatureModel,
    GridDescriptor,
    PointCloudEncoder,
    encode_clouds,
    make_encoder,
    register_encoder,
)


def _plane(rng, origin, u, v, n):
    a, b = rng.random((2, n, 1))
    return origin + a * u + b * v


def box_with_lid(angle: float, rng: np.random.Generator, n: int = 3000, size=(0.14, 0.18, 0.08)):
    """Open-top box (object frame: bottom centre at origin) and a lid hinged at the back
    top edge; ``angle`` 0 = closed, pi/2 = vertical. Camera-like: walls and lid only."""
    sx, sy, sz = size
    x0, y0 = -sx / 2, -sy / 2
    walls = np.vstack([
        _plane(rng, [x0, y0, 0], [sx, 0, 0], [0, 0, sz], n // 6),
        _plane(rng, [x0, -y0, 0], [sx, 0, 0], [0, 0, sz], n // 6),
        _plane(rng, [x0, y0, 0], [0, sy, 0], [0, 0, sz], n // 6),
    ])
    # lid: from the hinge (x = +sx/2, z = sz) towards -x when closed, rotating up
    d = np.array([-np.cos(angle), 0.0, np.sin(angle)]) * sx
    lid = _plane(rng, [sx / 2, y0, sz], d, [0, sy, 0], n // 2)
    return np.vstack([walls, lid]).astype(np.float32)


def cabinet_with_drawer(travel: float, rng: np.random.Generator, n: int = 3000):
    """Cabinet front face and top; drawer front + handle pulled out by ``travel`` along -x."""
    cab = np.vstack([
        _plane(rng, [-0.15, -0.2, 0.0], [0, 0.4, 0], [0, 0, 0.25], n // 4),
        _plane(rng, [-0.15, -0.2, 0.25], [0.3, 0, 0], [0, 0.4, 0], n // 4),
    ])
    front = _plane(rng, [-0.16 - travel, -0.15, 0.1], [0, 0.3, 0], [0, 0, 0.1], n // 4)
    sides = _plane(rng, [-0.16 - travel, -0.15, 0.1], [travel + 1e-3, 0, 0], [0, 0, 0.1],
                   n // 8)
    handle = _plane(rng, [-0.2 - travel, -0.06, 0.15], [0, 0.12, 0], [0.0, 0, 0.01], n // 8)
    return np.vstack([cab, front, sides, handle]).astype(np.float32)


SWEEPS = {
    "close-box-1": (lambda q, r: box_with_lid(q, r), np.deg2rad(np.linspace(100, 0, 21))),
    "close-box-2": (lambda q, r: box_with_lid(q, r, size=(0.2, 0.26, 0.12)),
                    np.deg2rad(np.linspace(100, 0, 21))),
    "open-box-2": (lambda q, r: box_with_lid(q, r, size=(0.2, 0.26, 0.12)),
                   np.deg2rad(np.linspace(0, 100, 21))),
    "open-drawer": (cabinet_with_drawer, np.linspace(0.0, 0.15, 21)),
}


@pytest.mark.parametrize("task", sorted(SWEEPS))
def test_first_component_tracks_progress_synthetic(task):
    make, qs = SWEEPS[task]
    rng = np.random.default_rng(0)
    enc = GridDescriptor()
    desc = encode_clouds(enc, [make(q, rng) for q in qs])
    feats = GoalFeatureModel().fit_transform(desc)
    assert feats.shape == (len(qs), 8)
    rho = spearmanr(qs, feats[:, 0]).statistic
    assert abs(rho) >= 0.9, f"{task}: Spearman rho {rho:.3f}"


def test_descriptor_layout_and_determinism():
    rng = np.random.default_rng(1)
    cloud = box_with_lid(0.5, rng)
    enc = GridDescriptor()
    d = enc.encode(cloud)
    n_cells = 16 * 8 * 8
    assert d.shape == (enc.dim,) == (n_cells + 16 + 9,)
    assert d[:n_cells].sum() == pytest.approx(1.0)
    assert d[n_cells : n_cells + 16].sum() == pytest.approx(1.0)
    np.testing.assert_allclose(d[-9:-6], enc.moment_weight * cloud.astype(float).mean(axis=0),
                               atol=1e-6)
    np.testing.assert_array_equal(d, enc.encode(cloud.copy()))
    # point order does not matter; float32 vs float64 barely
    np.testing.assert_allclose(d, enc.encode(cloud[::-1]), atol=1e-12)
    with_nan = np.vstack([cloud, [[np.nan, 0, 0]]])
    np.testing.assert_allclose(enc.encode(with_nan), d)
    assert np.all(enc.encode(np.zeros((0, 3))) == 0)
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        enc.encode(np.zeros((5, 2)))


def test_occupancy_is_smooth_in_position():
    enc = GridDescriptor(shape=(4, 4, 4), n_height_bins=4)
    p = np.array([[0.0, 0.0, 0.2]])
    small = np.abs(enc.encode(p + [1e-4, 0, 0]) - enc.encode(p)).max()
    assert small < 1e-2


def test_pca_rank_sign_and_round_trip():
    rng = np.random.default_rng(2)
    basis = rng.normal(size=(3, 50))
    x = rng.normal(size=(10, 3)) @ basis + 5.0
    model = GoalFeatureModel(n_components=8).fit(x)
    assert model.n_features_ == 3  # rank 3 < 8
    big = np.argmax(np.abs(model.components_), axis=1)
    assert np.all(model.components_[np.arange(3), big] > 0)
    y = model.transform(x)
    assert y[:, 0].std(ddof=1) == pytest.approx(1.0)
    assert np.all(np.diff(y.var(axis=0)) <= 1e-12)
    white = GoalFeatureModel(whiten=True).fit(x).transform(x)
    np.testing.assert_allclose(white.std(axis=0, ddof=1), 1.0)
    clone = GoalFeatureModel.from_arrays(model.get_params_arrays())
    np.testing.assert_allclose(clone.transform(x[0]), y[0], atol=1e-12)
    with pytest.raises(ValueError, match="identical"):
        GoalFeatureModel().fit(np.ones((4, 5)))
    with pytest.raises(ValueError, match="fitted on 50"):
        model.transform(np.zeros(7))


def test_pluggable_encoder_registry():
    class Centroid:
        name = "test-centroid"
        dim = 3

        def encode(self, cloud):
            return np.asarray(cloud, dtype=float).mean(axis=0)

        def get_config(self):
            return {}

    assert isinstance(Centroid(), PointCloudEncoder)
    register_encoder("test-centroid", Centroid)
    try:
        enc = make_encoder("test-centroid", {})
        np.testing.assert_allclose(enc.encode(np.ones((4, 3))), 1.0)
    finally:
        del ENCODERS["test-centroid"]
    grid = make_encoder(GridDescriptor.name, GridDescriptor(shape=(2, 3, 4)).get_config())
    assert grid.shape == (2, 3, 4)
    with pytest.raises(ValueError, match="unknown point-cloud encoder"):
        make_encoder("nope")
