"""The progress axis along the goal chain (learners.progress)."""

import numpy as np
import pytest

from learners.progress import MAX_FINAL_SLACK, MIN_SLACK, fit_progress_axis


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
    u = np.array([2.0, 2.0])
    sd_mid = np.sqrt(u @ (np.eye(2) * 0.25) @ u) / (u @ u)  # 0.5 * |u| / |u|^2
    assert _axis().floors[1] == pytest.approx(0.5 - 3.0 * sd_mid)
    # a tight state still gets MIN_SLACK below its mean
    assert _axis(sd_final=1e-4).floors[2] == pytest.approx(1.0 - MIN_SLACK)
    # the final state, the skill's goal, gets at most MAX_FINAL_SLACK however wide it is
    assert MAX_FINAL_SLACK <= 0.05
    for sd_final in (0.02, 0.2, 1.0):
        assert _axis(sd_final=sd_final).floors[2] == pytest.approx(1.0 - MAX_FINAL_SLACK)
    # without the cap the wide final state's floor is 3 sd below its mean
    sd = np.sqrt(u @ (np.eye(2) * 0.04) @ u) / (u @ u)
    means = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    covars = np.stack([np.eye(2) * 0.01, np.eye(2) * 0.25, np.eye(2) * 0.04])
    loose = fit_progress_axis(means, covars, 0, 2, max_final_slack=1.0)
    assert loose.floors[2] == pytest.approx(1.0 - 3.0 * sd)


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
