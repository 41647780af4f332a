"""The progress axis along the goal chain (learners.progress)."""

import numpy as np
import pytest

from learners.progress import GOAL_SLACK, MAX_FINAL_SLACK, MIN_SLACK, fit_progress_axis


def _axis(sd_final: float = 0.02):
    # three goal states on a line in 2-D: start (0,0), middle (1,1), final (2,2)
    means = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    covars = np.stack([np.eye(2) * 0.01, np.eye(2) * 0.25, np.eye(2) * sd_final**2])
    return fit_progress_axis(means, covars, 0, 2)


def test_progress_is_zero_at_start_one_at_final_and_linear_between():
    axis = _axis()
    np.testing.assert_allclose(axis.progress([[0, 0], [1, 1], [2, 2], [3, 3]]), [0, .5, 1, 1.5])
    # a step orthogonal to the axis does not change progress
    np.testing.assert_allclose(axis.progress([[2.0, 0.0]]), [0.5])


def test_floor_is_three_projected_sd_below_the_state_mean_with_a_least_slack():
    axis = _axis(sd_final=0.02)
    u = np.array([2.0, 2.0])
    sd_mid = np.sqrt(u @ (np.eye(2) * 0.25) @ u) / (u @ u)  # 0.5 * |u| / |u|^2
    assert axis.floors[1] == pytest.approx(0.5 - 3.0 * sd_mid)
    sd_final = np.sqrt(u @ (np.eye(2) * 0.04) @ u) / (u @ u)
    assert _axis(sd_final=0.2).floors[2] == pytest.approx(1.0 - 3.0 * sd_final)
    # a tight state still gets MIN_SLACK below its mean
    assert _axis(sd_final=1e-4).floors[2] == pytest.approx(1.0 - MIN_SLACK)
    # a wide final state gets at most MAX_FINAL_SLACK; a wide middle state is not capped
    wide = _axis(sd_final=1.0)
    assert wide.floors[2] == pytest.approx(1.0 - MAX_FINAL_SLACK)
    assert wide.floors[1] == pytest.approx(0.5 - 3.0 * sd_mid)


def test_the_last_keyframe_must_come_within_the_goal_slack_of_the_final_state():
    axis = _axis(sd_final=1.0)  # a wide final state: its floor is 0.75
    assert axis.final_state == 2 and GOAL_SLACK < MAX_FINAL_SLACK
    assert axis.goal_floor == pytest.approx(1.0 - GOAL_SLACK)
    np.testing.assert_allclose(axis.keyframe_floors([0, 1, 2, 2]),
                               [axis.floors[0], axis.floors[1], 0.75, 1.0 - GOAL_SLACK])
    # 0.8 of the way counts at an intermediate keyframe that expects the final state,
    # not at the last one, the skill's goal
    obs = np.array([[0.0, 0.0], [1.0, 1.0], [1.6, 1.6], [1.6, 1.6]])
    np.testing.assert_array_equal(axis.reached(obs, [0, 1, 2, 2]), [True, True, True, False])
    obs[-1] = [1.95, 1.95]
    assert axis.reached(obs, [0, 1, 2, 2]).all()
    # a last keyframe that expects another state keeps that state's floor
    np.testing.assert_allclose(axis.keyframe_floors([0, 1]), axis.floors[[0, 1]])


def test_reached_compares_each_keyframe_with_its_expected_state():
    axis = _axis()
    obs = np.array([[0.0, 0.0], [0.9, 0.9], [1.6, 1.6], [2.0, 2.0]])
    np.testing.assert_array_equal(axis.reached(obs, [0, 1, 2, 2]), [True, True, False, True])


def test_no_axis_when_start_and_final_coincide():
    means = np.array([[0.0], [1.0]])
    covars = np.full((2, 1, 1), 0.1)
    assert fit_progress_axis(means, covars, 1, 1) is None
    assert fit_progress_axis(np.zeros((2, 1)), covars, 0, 1) is None


def test_ahead_compares_state_centres_along_the_axis():
    axis = _axis()
    np.testing.assert_allclose(axis.centres, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(axis.ahead([2, 1, 0], [1, 1, 1]), [True, False, False])
