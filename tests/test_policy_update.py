"""The PI2-ES-Cov update (docs/algorithms.md §7) on hand-computed values."""

import math

import numpy as np
import pytest

from learners.policy_search import (
    SearchDistribution,
    floor_covariance,
    initial_covariance,
    rollout_weights,
    update,
)

IDENTITY = [0.0, 0.0, 0.0, 1.0]


def _pose(x, y, z, q=IDENTITY):
    return np.array([x, y, z, *q])


def test_weights_hand_values():
    e = math.exp(10.0)
    np.testing.assert_allclose(rollout_weights(np.array([0.0, 1.0])), [1 / (1 + e), e / (1 + e)])
    e5 = math.exp(5.0)
    np.testing.assert_allclose(
        rollout_weights(np.array([10.0, 20.0, 30.0])), np.array([1, e5, e]) / (1 + e5 + e)
    )
    np.testing.assert_array_equal(rollout_weights(np.array([3.0, 3.0, 3.0, 3.0])), [0.25] * 4)
    with pytest.raises(ValueError, match="finite"):
        rollout_weights(np.array([1.0, np.nan]))


def test_update_mean_and_covariance_hand_computed():
    old = SearchDistribution(_pose(0, 0, 0), np.eye(7) * 1e-2)
    samples = np.array([_pose(0.1, 0, 0), _pose(0, 0.2, 0)])
    new, w = update(old, samples, np.array([1.0, 2.0]), h=math.log(3.0), cov_floor=0.0)
    # h = ln 3 -> weights 1:3
    np.testing.assert_allclose(w, [0.25, 0.75])
    np.testing.assert_allclose(new.mean, [0.025, 0.15, 0, 0, 0, 0, 1], atol=1e-15)
    expected = np.zeros((7, 7))
    expected[0, 0] = 0.25 * 0.01
    expected[1, 1] = 0.75 * 0.04
    np.testing.assert_allclose(new.covariance, expected, atol=1e-15)


def test_floor_raises_small_eigenvalues_only():
    cov = np.diag([1.0, 1e-9, 0.0])
    np.testing.assert_allclose(np.diag(floor_covariance(cov, 1e-4)), [1.0, 1e-4, 1e-4])
    old = SearchDistribution(_pose(0, 0, 0), initial_covariance())
    same = np.array([_pose(0.01, 0, 0)] * 3)
    new, _ = update(old, same, np.array([1.0, 2.0, 3.0]), cov_floor=2.5e-5)
    assert np.linalg.eigvalsh(new.covariance).min() == pytest.approx(2.5e-5)


def test_quaternions_averaged_with_hemisphere_alignment():
    a = 0.3
    qp = [0, 0, math.sin(a / 2), math.cos(a / 2)]
    qm = [0, 0, -math.sin(a / 2), math.cos(a / 2)]
    old = SearchDistribution(_pose(0, 0, 0), initial_covariance())
    # the second sample is given in the opposite hemisphere (-q is the same rotation)
    samples = np.array([_pose(0, 0, 0, qp), _pose(0, 0, 0, [-c for c in qm])])
    new, _ = update(old, samples, np.array([1.0, 1.0]))
    np.testing.assert_allclose(new.mean[3:], IDENTITY, atol=1e-12)
    # unequal weights: result stays a unit quaternion between the two
    new, _ = update(old, samples, np.array([1.0, 2.0]))
    assert np.linalg.norm(new.mean[3:]) == pytest.approx(1.0)
    assert new.mean[5] < 0 and new.mean[6] > 0.98


def test_update_is_pure_and_bitwise_repeatable():
    rng = np.random.default_rng(3)
    old = SearchDistribution(_pose(0.1, 0.2, 0.3), initial_covariance())
    samples = old.sample(6, rng)
    returns = rng.uniform(0, 250, 6)
    before = (old.mean.copy(), old.covariance.copy())
    a, wa = update(old, samples, returns)
    b, wb = update(old, samples.copy(), returns.copy())
    assert a.mean.tobytes() == b.mean.tobytes()
    assert a.covariance.tobytes() == b.covariance.tobytes()
    assert wa.tobytes() == wb.tobytes()
    np.testing.assert_array_equal(old.mean, before[0])
    np.testing.assert_array_equal(old.covariance, before[1])


def test_update_rejects_mismatched_inputs():
    old = SearchDistribution(_pose(0, 0, 0), initial_covariance())
    with pytest.raises(ValueError, match="one each"):
        update(old, np.array([_pose(0, 0, 0)]), np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match=r"\(K, 7\)"):
        update(old, np.zeros((2, 3)), np.array([1.0, 2.0]))


def test_distribution_samples_unit_quaternions_in_mean_hemisphere():
    d = SearchDistribution(_pose(0, 0, 0), initial_covariance(0.03, 0.3))
    s = d.sample(200, np.random.default_rng(4))
    np.testing.assert_allclose(np.linalg.norm(s[:, 3:], axis=1), 1.0)
    assert np.all(s[:, 3:] @ d.mean[3:] >= 0)
    with pytest.raises(ValueError):
        d.mean[0] = 1.0


def test_ceiling_keeps_covariance_below_initial_exploration():
    ceiling = initial_covariance(0.03, 0.02)
    old = SearchDistribution(_pose(0, 0, 0), ceiling)
    far = np.array([_pose(0.2, 0, 0), _pose(0, -0.3, 0.1), _pose(0.05, 0.05, 0.05)])
    new, _ = update(old, far, np.array([1.0, 2.0, 3.0]), cov_floor=0.0, cov_ceiling=ceiling)
    inv = np.linalg.inv(np.linalg.cholesky(ceiling))
    assert np.linalg.eigvalsh(inv @ new.covariance @ inv.T).max() <= 1.0 + 1e-9
    # a covariance already below the ceiling is unchanged
    near = np.array([_pose(0.001, 0, 0), _pose(0, 0.002, 0)])
    a, _ = update(old, near, np.array([1.0, 2.0]), cov_floor=0.0, cov_ceiling=ceiling)
    b, _ = update(old, near, np.array([1.0, 2.0]), cov_floor=0.0)
    np.testing.assert_allclose(a.covariance, b.covariance, atol=1e-15)


def test_return_differences_below_resolution_do_not_get_full_eagerness():
    from learners.policy_search.pi2 import RETURN_RESOLUTION

    w = rollout_weights(np.array([145.0, 145.0 + 1e-7]))
    np.testing.assert_allclose(w, [0.5, 0.5], atol=1e-6)
    half = 0.5 * RETURN_RESOLUTION  # a difference of half the resolution: exponent h / 2
    e = math.exp(5.0)
    np.testing.assert_allclose(rollout_weights(np.array([0.0, half])), [1 / (1 + e), e / (1 + e)])
