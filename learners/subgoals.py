"""Sub-goal assessment of the paper's Alg. 1 (docs/algorithms.md §6).

The generated trajectory is executed, Viterbi decodes the observed action and goal
states at each keyframe, and keyframes whose observed goal state differs from the
expected one mark a failed sub-goal.

Reading of the paper's line 6: it tests ``ExpectedGoalHS[i-1] not in SubGoals`` but
appends ``ObsActionHS[i-1]``; the list holds action states, so the test is read as
``ObsActionHS[i-1] not in SubGoals`` (docs/algorithms.md §6).

Pairs: the paper takes consecutive pairs of the list. Pairs are formed per failed
keyframe i >= 1 as ``(ObsActionHS[i-1], ObsActionHS[i])`` (deduplicated, in order),
which equals the consecutive pairs whenever failures are adjacent and avoids pairing
two states of unrelated failures (list ``[0, 1, 3, 4]`` gives (0, 1), (3, 4), not
(1, 3)). A failure at keyframe 0 adds its state to the list but forms no pair: the
approach to the first keyframe is not a segment of the skill.

Progress floor (decision, docs/repair.md): with ``reached`` given, a keyframe also
fails when its observation falls short of the progress its expected goal state needs
(:class:`learners.progress.ProgressAxis`), even if Viterbi decodes that state: with
2-4 goal states a half-open drawer decodes as *open*.

Goals reached early (decision, docs/repair.md): with ``ahead`` given, a keyframe whose
observed goal state lies *past* the expected one along the progress axis (the lid
already shut at the pull-over keyframe) and which reaches its floor is not a failure,
provided the last keyframe meets its goal. When the skill's goal is missed, an early
departure from the demonstrated goal states is the diagnosis (a pull-over 10 cm too
high drags the lid further than demonstrated, and the press then misses), so the
paper's strict comparison applies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Assessment:
    """Result of the sub-goal assessment.

    Attributes
    ----------
    failed_keyframes : tuple of int
        Keyframe indices where observed and expected goal states differ.
    improvement_list : tuple of int
        Action states to improve, in the order Alg. 1 appends them.
    pairs : tuple of (int, int)
        Sub-goals (start action state, end action state) to repair.
    pair_keyframes : tuple of int
        For each pair, the index of the first failed keyframe it ends at (its e).
    """

    failed_keyframes: tuple[int, ...]
    improvement_list: tuple[int, ...]
    pairs: tuple[tuple[int, int], ...]
    pair_keyframes: tuple[int, ...] = ()

    def keyframe_of(self, pair: tuple[int, int]) -> int:
        """The index of the failed keyframe that ``pair`` ends at."""
        return self.pair_keyframes[self.pairs.index(tuple(pair))]

    @property
    def success(self) -> bool:
        """True when no keyframe failed."""
        return not self.failed_keyframes


def _flags(values: np.ndarray | None, default: bool, name: str,
           shape: tuple[int, ...]) -> np.ndarray:
    out = np.full(shape, default) if values is None else np.asarray(values, dtype=bool)
    if out.shape != shape:
        raise ValueError(f"{name} {out.shape} must have one entry per keyframe {shape}")
    return out


def improvement_list(
    expected_goal: np.ndarray, observed_goal: np.ndarray, observed_action: np.ndarray,
    reached: np.ndarray | None = None, ahead: np.ndarray | None = None,
) -> tuple[list[int], list[int]]:
    """Paper Alg. 1: failed keyframes and the list of action states to improve.

    Parameters
    ----------
    expected_goal, observed_goal, observed_action : int arrays of shape (m,)
        Expected goal states (trajectory generation) and Viterbi goal/action states
        of the executed keyframes.
    reached : bool array of shape (m,), optional
        Whether each keyframe's observation reaches its expected state's progress
        floor; a keyframe that does not fails too. None: states alone (the paper).
    ahead : bool array of shape (m,), optional
        Whether each keyframe's observed goal state lies past its expected one; such a
        keyframe counts as met if the last keyframe is met. None: only equal states are
        met (the paper).

    Returns
    -------
    failed : list of int
        Keyframe indices i with observed_goal[i] != expected_goal[i].
    states : list of int
        Action states appended by Alg. 1.
    """
    exp_g, obs_g, obs_a = (np.asarray(v, dtype=int) for v in (expected_goal, observed_goal,
                                                               observed_action))
    if not (exp_g.shape == obs_g.shape == obs_a.shape) or exp_g.ndim != 1:
        raise ValueError(
            f"expected_goal {exp_g.shape}, observed_goal {obs_g.shape} and observed_action "
            f"{obs_a.shape} must be 1-D arrays of the same length (one per keyframe)"
        )
    ok = _flags(reached, True, "reached", exp_g.shape)
    past = _flags(ahead, False, "ahead", exp_g.shape)
    if exp_g.size and not (obs_g[-1] == exp_g[-1] and ok[-1]):
        past[:] = False  # the goal was missed: compare strictly
    failed: list[int] = []
    states: list[int] = []
    for i in range(exp_g.size):  # paper Alg. 1 line 2
        if (obs_g[i] == exp_g[i] or past[i]) and ok[i]:  # line 3-4 (and the decisions)
            continue
        failed.append(i)
        if i > 0 and int(obs_a[i - 1]) not in states:  # line 6 (read as the action state)
            states.append(int(obs_a[i - 1]))  # line 7
        states.append(int(obs_a[i]))  # line 9
    return failed, states


def assess_subgoals(
    expected_goal: np.ndarray, observed_goal: np.ndarray, observed_action: np.ndarray,
    reached: np.ndarray | None = None, ahead: np.ndarray | None = None,
) -> Assessment:
    """Run Alg. 1 and form the sub-goal pairs (see the module docstring).

    Parameters
    ----------
    expected_goal, observed_goal, observed_action : int arrays of shape (m,)
    reached : bool array of shape (m,), optional
        Progress floor per keyframe (:func:`improvement_list`).
    ahead : bool array of shape (m,), optional
        Observed goal state past the expected one (:func:`improvement_list`).

    Returns
    -------
    Assessment
    """
    failed, states = improvement_list(expected_goal, observed_goal, observed_action, reached,
                                      ahead)
    obs_a = np.asarray(observed_action, dtype=int)
    pairs: list[tuple[int, int]] = []
    ends: list[int] = []
    for i in failed:
        if i == 0:
            continue
        pair = (int(obs_a[i - 1]), int(obs_a[i]))
        if pair[0] != pair[1] and pair not in pairs:
            pairs.append(pair)
            ends.append(int(i))
    return Assessment(tuple(failed), tuple(states), tuple(pairs), tuple(ends))


__all__ = ["Assessment", "assess_subgoals", "improvement_list"]
