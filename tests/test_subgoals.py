"""Sub-goal assessment (paper Alg. 1, docs/algorithms.md §6): one test per branch."""

import numpy as np
import pytest

from learners.subgoals import assess_subgoals, improvement_list


def test_all_goals_met_continue_branch():
    a = assess_subgoals([0, 1, 2], [0, 1, 2], [0, 1, 2])
    assert a.success and a.failed_keyframes == () and a.pairs == ()


def test_failure_adds_previous_and_current_action_state():
    # lines 6-9: previous state not yet in the list -> both appended
    a = assess_subgoals([0, 0, 1, 2], [0, 0, 0, 2], [0, 1, 2, 3])
    assert a.failed_keyframes == (2,)
    assert a.improvement_list == (1, 2)
    assert a.pairs == ((1, 2),)


def test_previous_state_already_listed_is_not_repeated():
    # consecutive failures at keyframes 2 and 3: action state 2 is listed once
    failed, states = improvement_list([0, 0, 1, 2], [0, 0, 0, 0], [0, 1, 2, 3])
    assert failed == [2, 3] and states == [1, 2, 3]
    assert assess_subgoals([0, 0, 1, 2], [0, 0, 0, 0], [0, 1, 2, 3]).pairs == ((1, 2), (2, 3))


def test_line6_reads_the_observed_action_state():
    # with ExpectedGoalHS[i-1] = 1 the literal test would look up goal state 1; the list
    # holds action states, and action state 5 is what must be checked
    _, states = improvement_list([1, 2], [1, 0], [5, 1])
    assert states == [5, 1]


def test_failure_at_first_keyframe_forms_no_pair():
    a = assess_subgoals([1, 1, 2], [0, 1, 2], [4, 5, 6])
    assert a.failed_keyframes == (0,) and a.improvement_list == (4,) and a.pairs == ()
    assert not a.success


def test_separate_failures_give_separate_pairs():
    a = assess_subgoals([0, 1, 1, 2, 3], [0, 0, 1, 2, 0], [0, 1, 2, 3, 4])
    assert a.improvement_list == (0, 1, 3, 4)
    assert a.pairs == ((0, 1), (3, 4))


def test_lengths_must_match():
    with pytest.raises(ValueError, match="same length"):
        assess_subgoals(np.zeros(3), np.zeros(3), np.zeros(2))


def test_keyframe_short_of_its_progress_floor_fails_even_when_viterbi_agrees():
    # states all as expected, but keyframe 2's observation falls short of the floor
    a = assess_subgoals([0, 1, 2], [0, 1, 2], [0, 1, 2], reached=[True, True, False])
    assert a.failed_keyframes == (2,) and a.pairs == ((1, 2),) and not a.success
    assert assess_subgoals([0, 1, 2], [0, 1, 2], [0, 1, 2], reached=[True] * 3).success


def test_reached_must_have_one_entry_per_keyframe():
    with pytest.raises(ValueError, match="reached"):
        assess_subgoals([0, 1], [0, 1], [0, 1], reached=[True])


def test_goal_reached_early_is_met_when_flagged_ahead():
    # the lid is already shut (state 2) at keyframe 1, where state 1 was expected
    expected, observed, actions = [0, 1, 2], [0, 2, 2], [0, 1, 2]
    assert assess_subgoals(expected, observed, actions).failed_keyframes == (1,)
    a = assess_subgoals(expected, observed, actions, ahead=[False, True, False])
    assert a.success
    # ahead but short of the expected state's progress floor still fails
    a = assess_subgoals(expected, observed, actions, reached=[True, False, True],
                        ahead=[False, True, False])
    assert a.failed_keyframes == (1,)
    # when the last keyframe misses its goal, early arrivals are compared strictly
    a = assess_subgoals([0, 1, 2], [0, 2, 1], actions, ahead=[False, True, False])
    assert a.failed_keyframes == (1, 2)


def test_a_pair_knows_the_keyframe_it_failed_at_when_its_states_repeat():
    # action states 0 1 2 1 2: the pair (1, 2) ends at keyframes 2 and 4; only 4 fails
    a = assess_subgoals([0, 1, 2, 3, 4], [0, 1, 2, 3, 3], [0, 1, 2, 1, 2])
    assert a.pairs == ((1, 2),) and a.keyframe_of((1, 2)) == 4
    b = assess_subgoals([0, 1, 2, 3, 4], [0, 0, 1, 3, 3], [0, 1, 2, 1, 2])
    assert b.pairs == ((0, 1), (1, 2)) and b.pair_keyframes == (1, 2)
