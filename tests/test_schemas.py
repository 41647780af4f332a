"""Validation of the message models."""

import math

import numpy as np
import pytest
from pydantic import ValidationError

import schemas as s


def _pose(q=(0.0, 0.0, 0.0, 1.0), p=(0.1, 0.2, 0.3)):
    return s.Pose(position=list(p), orientation=list(q))


def test_quaternion_normalised_within_tolerance():
    pose = _pose(q=(0.0, 0.0, 0.0, 1.0005))
    assert math.isclose(np.linalg.norm(pose.orientation), 1.0, rel_tol=1e-12)


@pytest.mark.parametrize("q", [(0, 0, 0, 2.0), (0, 0, 0, 0.99)])
def test_non_unit_quaternion_rejected_naming_field(q):
    with pytest.raises(ValidationError, match="orientation"):
        _pose(q=q)


def test_nan_rejected_naming_field_and_value():
    with pytest.raises(ValidationError, match=r"position\.1[\s\S]*nan"):
        _pose(p=(0.0, float("nan"), 0.0))


def test_negative_index_rejected():
    with pytest.raises(ValidationError, match="index"):
        s.Keyframe(index=-1, pose=_pose())


def test_registry_names_unique_and_complete():
    assert len(s.REGISTRY) == 21
    assert all(name for name in s.REGISTRY)


def test_policy_update_shape_mismatch():
    m = s.Matrix.from_array(np.eye(3))
    with pytest.raises(ValidationError, match="new_mean"):
        s.PolicyUpdate(
            episode=0, subgoal=s.SubgoalPair(start_state=0, end_state=1), updated_state=1,
            old_mean=[0, 0, 0], new_mean=[0, 0], old_covariance=m, new_covariance=m,
            weights=[1.0], returns=[1.0], rollout_indices=[0],
        )


def test_point_cloud_shapes():
    pc = s.PointCloud(points=np.zeros((5, 3)), colors=np.zeros((5, 4)))
    assert pc.points.dtype == np.float32 and pc.colors.dtype == np.uint8
    with pytest.raises(ValidationError, match="colors"):
        s.PointCloud(points=np.zeros((5, 3)), colors=np.zeros((4, 4)))


def _rollout(**kw):
    return s.Rollout(
        episode=1, rollout_index=2, subgoal=s.SubgoalPair(start_state=1, end_state=2),
        updated_state=2, parameters=[0.1, 0.2, 0.3, 0, 0, 0, 1], return_value=3.0,
        sampler="bo-pi2", **kw,
    )


def test_rollout_candidates_must_match_scores():
    assert _rollout().candidate_positions is None and _rollout().candidate_scores == []
    ok = _rollout(candidate_positions=s.Matrix.from_array(np.zeros((4, 3))),
                  candidate_scores=[1.0, 2.0, 3.0, 4.0])
    assert ok.candidate_positions.to_array().shape == (4, 3)
    with pytest.raises(ValidationError, match=r"candidate_positions has 4 rows but "
                                              r"candidate_scores has 3"):
        _rollout(candidate_positions=s.Matrix.from_array(np.zeros((4, 3))),
                 candidate_scores=[1.0, 2.0, 3.0])
    with pytest.raises(ValidationError, match=r"candidate_positions must have 3 columns.*4x2"):
        _rollout(candidate_positions=s.Matrix.from_array(np.zeros((4, 2))),
                 candidate_scores=[1.0] * 4)
    with pytest.raises(ValidationError, match="candidate_scores has 1 values but "
                                              "candidate_positions is None"):
        _rollout(candidate_scores=[1.0])
    with pytest.raises(ValidationError, match=r"candidate_scores\.0[\s\S]*inf"):
        _rollout(candidate_positions=s.Matrix.from_array(np.zeros((1, 3))),
                 candidate_scores=[float("inf")])
