"""learners.quaternion: hemisphere alignment, averaging, slerp (used by the DBN and the search)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from learners import quaternion as quat


def test_align_hemisphere_and_canonical():
    rng = np.random.default_rng(0)
    base = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_quat()
    q = Rotation.from_rotvec(0.2 * rng.normal(size=(20, 3))).as_quat()
    q = (Rotation.from_quat(q) * Rotation.from_quat(base)).as_quat()
    flipped = q * rng.choice([-1.0, 1.0], (20, 1))
    aligned = quat.align_hemisphere(flipped)
    assert np.all(aligned @ aligned[0] > 0)
    np.testing.assert_allclose(np.abs(aligned), np.abs(q))
    ref = -base
    assert np.all(quat.align_hemisphere(flipped, ref) @ ref >= 0)
    c = quat.canonical(flipped)
    np.testing.assert_allclose(c, quat.canonical(-flipped))
    assert np.all(np.take_along_axis(c, np.abs(c).argmax(axis=1)[:, None], axis=1) > 0)


def test_average_is_sign_invariant_and_weighted():
    a = Rotation.from_euler("z", 0.0).as_quat()
    b = Rotation.from_euler("z", 0.6).as_quat()
    mid = Rotation.from_euler("z", 0.3).as_quat()
    m = quat.average(np.stack([a, -b]))
    assert quat.angle(m, mid) == pytest.approx(0.0, abs=1e-9)
    heavy = quat.average(np.stack([a, b]), weights=np.array([1.0, 0.0]))
    assert quat.angle(heavy, a) == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError, match="weights"):
        quat.average(np.stack([a, b]), weights=np.array([-1.0, 1.0]))



def test_align_hemisphere_with_and_without_normalising():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(12, 4)) * rng.uniform(0.5, 2.0, (12, 1))  # off-unit on purpose
    ref = np.array([0.0, 0.0, 0.0, 3.0])  # not unit either
    signs = np.where(q @ ref < 0, -1.0, 1.0)[:, None]
    # normalise=False (policy search): exactly q * sign, norms and reference untouched
    raw = quat.align_hemisphere(q, ref, normalise=False)
    assert np.array_equal(raw, q * signs)
    assert np.all(raw @ ref >= 0)
    # normalise=True (DBN, the default): the same signs, rows of unit norm
    unit = quat.align_hemisphere(q, ref)
    np.testing.assert_allclose(unit, q * signs / np.linalg.norm(q, axis=1, keepdims=True))
    np.testing.assert_allclose(np.linalg.norm(unit, axis=1), 1.0)
    # a single quaternion keeps its shape either way
    assert quat.align_hemisphere(-ref, ref, normalise=False).tolist() == ref.tolist()
    assert quat.align_hemisphere(-ref, ref).tolist() == [0.0, 0.0, 0.0, 1.0]

def test_slerp_matches_scipy_and_takes_the_short_arc():
    q0 = Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_quat()
    q1 = Rotation.from_euler("xyz", [1.0, -0.5, 2.0]).as_quat()
    t = np.linspace(0, 1, 7)
    ours = quat.slerp(q0, -q1, t)  # the sign of q1 must not matter
    ref = Rotation.from_quat(q0).inv() * Rotation.from_quat(q1)
    expected = [Rotation.from_quat(q0) * Rotation.from_rotvec(ref.as_rotvec() * s) for s in t]
    for got, exp in zip(ours, expected, strict=True):
        assert quat.angle(got, exp.as_quat()) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(quat.slerp(q0, q1, 0.0), q0)
    near = quat.slerp(q0, q0 + 1e-12, 0.5)
    assert np.linalg.norm(near) == pytest.approx(1.0)


def test_interpolate_and_normalize_poses():
    p0 = np.r_[0.0, 0.0, 0.0, Rotation.from_euler("z", 0.0).as_quat()]
    p1 = np.r_[1.0, 2.0, 0.0, Rotation.from_euler("z", 1.0).as_quat()]
    path = quat.interpolate_poses(p0, p1, 5)
    np.testing.assert_allclose(path[2, :3], [0.5, 1.0, 0.0])
    assert quat.angle(path[2, 3:], Rotation.from_euler("z", 0.5).as_quat()) == pytest.approx(
        0.0, abs=1e-9)
    scaled = quat.normalize_poses(np.r_[1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 2.0])
    np.testing.assert_allclose(scaled, [1, 2, 3, 0, 0, 0, 1])
    with pytest.raises(ValueError, match="zero norm"):
        quat.normalize(np.zeros(4))
    with pytest.raises(ValueError, match="n_steps"):
        quat.interpolate_poses(p0, p1, 1)
