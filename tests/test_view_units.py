"""Pure pieces of the viewer: skill-JSON parsing, ellipsoids, timelines, layout choice."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from replay._clock import TimelineLookup, shown_return
from replay._geometry import covariance_ellipsoids, transform_points
from replay._paths import Timeline, sanitize
from replay._skill_json import parse_action_emissions
from replay.blueprint import Layout, build_blueprint, choose_layout
from replay.log_to_rerun import RunSummary
from schemas import Keyframe, Pose, Rollout, SubgoalPair


def test_skill_json_nested_tensor_and_diagonal():
    means = np.arange(14, dtype=float).reshape(2, 7)
    means[:, 3:] = [0, 0, 0, 2]  # not normalised: the parser normalises
    text = json.dumps(
        {
            "format": "kflog.skill",
            "dbn": {
                "means_action": {"shape": [2, 7], "data": means.reshape(-1).tolist()},
                "covars_action": {"shape": [2, 7], "data": [4.0] * 14},
            },
        }
    )
    em = parse_action_emissions(text)
    np.testing.assert_allclose(em.means, means[:, :3])
    np.testing.assert_allclose(em.covs, np.tile(np.eye(3) * 4.0, (2, 1, 1)))
    np.testing.assert_allclose(em.quats, [[0, 0, 0, 1]] * 2)


@pytest.mark.parametrize(
    "text",
    [
        "{}",
        "not json",
        '{"means_action_": [[1, 2]]}',
        '{"means_action_": "x"}',
        '{"means_action_": []}',
    ],
)
def test_skill_json_without_emissions_is_none(text):
    assert parse_action_emissions(text) is None


def test_skill_json_bad_covariances_get_a_placeholder():
    em = parse_action_emissions(
        json.dumps({"means_action_": [[0.1, 0.2, 0.3]], "covars_action_": [[1.0]]})
    )
    np.testing.assert_allclose(em.covs[0], np.eye(3) * 1e-4)
    assert em.quats is None


def test_ellipsoid_of_a_rotated_covariance():
    rot = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    cov = rot @ np.diag([0.04, 0.01, 0.0025]) @ rot.T
    half, quats = covariance_ellipsoids(cov[None])
    order = np.argsort(half[0])
    np.testing.assert_allclose(half[0][order], [0.05, 0.1, 0.2])
    axes = Rotation.from_quat(quats[0]).as_matrix()
    # the longest axis (0.2) is the rotated x axis, up to sign
    longest = axes[:, np.argmax(half[0])]
    assert abs(longest @ rot[:, 0]) == pytest.approx(1.0)


def test_transform_points_applies_the_origin_pose():
    pose = np.array([1.0, 0, 0, *Rotation.from_euler("z", 90, degrees=True).as_quat()])
    np.testing.assert_allclose(
        transform_points(np.array([[1.0, 0, 0]]), pose), [[1.0, 1.0, 0.0]], atol=1e-6
    )


def _rollout(ep: int, k: int, start: int, **kw) -> tuple[int, Rollout]:
    r = Rollout(
        episode=ep,
        rollout_index=k,
        subgoal=SubgoalPair(start_state=0, end_state=1),
        updated_state=1,
        parameters=[0.0] * 7,
        return_value=2.0,
        sampler="bo-pi2",
        start_time_ns=start,
        end_time_ns=start + 5,
        **kw,
    )
    return start + 5, r


def test_clock_maps_times_to_keyframe_episode_rollout():
    pose = Pose(position=[0, 0, 0], orientation=[0, 0, 0, 1])
    kfs = [(10, Keyframe(index=0, pose=pose)), (30, Keyframe(index=1, pose=pose))]
    rollouts = [_rollout(0, 0, 100), _rollout(0, 1, 200), _rollout(1, 0, 300)]
    clock = TimelineLookup.build(kfs, rollouts)
    v = clock.values([0, 15, 35, 150, 250, 305])
    assert v[Timeline.KEYFRAME].tolist() == [0, 0, 1, 1, 1, 1]
    assert v[Timeline.ROLLOUT].tolist() == [0, 0, 0, 0, 1, 2]
    assert v[Timeline.EPISODE].tolist() == [0, 0, 0, 0, 0, 1]
    assert shown_return(_rollout(0, 0, 1)[1]) == 2.0
    assert shown_return(_rollout(0, 0, 1, normalised_return=80.0)[1]) == 80.0


def _summary(run: str, counts: dict) -> RunSummary:
    return RunSummary(
        run=run,
        label=run,
        kind="other",
        method=None,
        counts=counts,
        object_entity=f"/{run}/world/object",
    )


def test_layout_choice_and_foreign_only_blueprint():
    demo, rep = _summary("d", {"Keyframe": 3}), _summary("r", {"Rollout": 4})
    assert choose_layout([demo]) is Layout.DEMONSTRATION
    assert choose_layout([demo, rep]) is Layout.REPAIR
    assert choose_layout([rep, _summary("s", {"Rollout": 1})]) is Layout.COMPARISON
    bp = build_blueprint([_summary("f", {})], foreign_topics=["/lidar/points"])
    assert type(bp.root_container).__name__ == "Tabs"
    with pytest.raises(ValueError, match="at least one run"):
        build_blueprint([])
    assert sanitize("BO-PI2 / run 1") == "bo_pi2_run_1" and sanitize("///") == "log"


def test_failure_text_names_the_progress_floor_only_when_that_failed():
    from replay._text import describe
    from schemas import SubgoalFailure

    pair = SubgoalPair(start_state=2, end_state=3)
    floor = SubgoalFailure(episode=1, keyframe_index=3, subgoal=pair, expected_goal_state=1,
                           observed_goal_state=1, observed_progress=0.42, progress_floor=0.75)
    level, text = describe(floor)
    assert level == "WARN" and floor.short_of_floor
    assert "progress 0.42 below the floor 0.75" in text
    state = floor.model_copy(update={"observed_goal_state": 0, "observed_progress": 0.9})
    assert not state.short_of_floor and "floor" not in describe(state)[1]
    old = SubgoalFailure(episode=1, keyframe_index=3, subgoal=pair, expected_goal_state=1,
                         observed_goal_state=0)  # a version-1 message
    assert not old.short_of_floor and "observed g0" in describe(old)[1]
