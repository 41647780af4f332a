"""A learned progress coordinate along the goal chain (decision, docs/repair.md).

The goal chain has only a few states (BIC picks 2-4), so "which goal state is most
likely" is a coarse test: a drawer opened 4 cm of 14 is nearer the *open* state's
mean than the *closed* one's and is decoded as open, so the sub-goal assessment calls
the skill done and the belief-weighted reward is already at its maximum.

The goal states' emission Gaussians carry more than their labels. The line from the
mean of the skill's first expected goal state (where demonstrations start) to the
mean of its last (where they end) is the direction the demonstrations moved the
object in goal-feature space. Projecting an observation onto it gives a continuous
progress ``p(y) = (y - mu_start) . u / |u|^2`` with u = mu_final - mu_start: 0 at
the start state's mean, 1 at the final state's. Each goal state's emission gives the
spread of its demonstrations along the line, ``sd_g = sqrt(u' S_g u) / |u|^2``, and so
a floor the observation must reach to count as that state:
``floor_g = p(mu_g) - max(n_std * sd_g, min_slack)``; for the final state, the goal
of the skill, the slack is at most ``max_final_slack`` (BIC may merge late
intermediate keyframes into it, which widens its spread; with 2 goal states a lid
40% shut passed a floor of 0.59). The skill's last keyframe, when it expects the
final state, must come closer: within ``goal_slack`` of the final state's mean (with
the state's floor alone, a lid 72% shut passed).

Everything comes from the fitted goal part of the DBN; no extra data are stored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learners.subgoals import Assessment, assess_subgoals

#: Standard deviations of a state's demonstrations below its mean progress that still
#: count as reaching it (3: a demonstration-like observation fails ~0.1% of the time).
N_STD = 3.0
#: Least slack below a state's mean progress (5% of start-to-goal): emission
#: covariances fitted on ~6 keyframes can be tighter than a new execution's noise.
MIN_SLACK = 0.05
#: Most slack below the final state's mean (a quarter of start-to-goal): BIC may merge
#: late keyframes into the final state, so keyframes before the last one that expect
#: it can lie well below its mean (the drawer's second keyframe at 0.91).
MAX_FINAL_SLACK = 0.25
#: Slack of the skill's last keyframe below the final state's mean (the least slack):
#: the end of the skill is its goal, what success is judged on. With only the state's
#: floor (0.25) close-box-2 repairs were assessed done with the lid 72-89% shut.
GOAL_SLACK = MIN_SLACK


@dataclass(frozen=True)
class ProgressAxis:
    """Progress from the skill's start goal state to its final goal state.

    Attributes
    ----------
    origin : array of shape (d,)
        Mean goal features of the start state (progress 0).
    direction : array of shape (d,)
        Final state's mean minus the start state's (progress 1 at its end).
    floors : array of shape (n_goal,)
        Least progress an observation needs to count as reaching each goal state.
    centres : array of shape (n_goal,)
        Progress of each goal state's mean (0 for the start state, 1 for the final).
    final_state : int
        The skill's last expected goal state.
    goal_floor : float
        Least progress of the skill's last keyframe when it expects ``final_state``.
    """

    origin: np.ndarray
    direction: np.ndarray
    floors: np.ndarray
    centres: np.ndarray
    final_state: int
    goal_floor: float

    def progress(self, goal_obs: np.ndarray) -> np.ndarray:
        """Progress p(y) of observations (T, d), array of shape (T,); unclipped."""
        y = np.atleast_2d(np.asarray(goal_obs, dtype=float))
        u = self.direction
        return (y - self.origin) @ u / float(u @ u)

    def keyframe_floors(self, expected_goal: np.ndarray) -> np.ndarray:
        """Least progress at each keyframe (m,) given its expected goal state (m,).

        Returns
        -------
        array of shape (m,)
            ``floors[expected]``; the last keyframe's raised to ``goal_floor`` when it
            expects the final state.
        """
        expected = np.asarray(expected_goal, dtype=int)
        out = self.floors[expected].astype(float)
        if out.size and expected[-1] == self.final_state:
            out[-1] = max(out[-1], self.goal_floor)
        return out

    def reached(self, goal_obs: np.ndarray, expected_goal: np.ndarray) -> np.ndarray:
        """Whether each keyframe's observation (m, d) reaches its expected state (m,).

        Returns
        -------
        bool array of shape (m,)
            ``progress >= keyframe_floors(expected_goal)``.
        """
        return self.progress(goal_obs) >= self.keyframe_floors(expected_goal)

    def ahead(self, observed_goal: np.ndarray, expected_goal: np.ndarray) -> np.ndarray:
        """Whether each observed goal state (m,) lies past the expected one (m,).

        Returns
        -------
        bool array of shape (m,)
            ``centres[observed] > centres[expected]``.
        """
        obs = np.asarray(observed_goal, dtype=int)
        exp = np.asarray(expected_goal, dtype=int)
        return self.centres[obs] > self.centres[exp]


def fit_progress_axis(
    means_goal: np.ndarray,
    covars_goal: np.ndarray,
    start_state: int,
    final_state: int,
    *,
    n_std: float = N_STD,
    min_slack: float = MIN_SLACK,
    max_final_slack: float = MAX_FINAL_SLACK,
    goal_slack: float = GOAL_SLACK,
) -> ProgressAxis | None:
    """Progress axis of a goal chain (see the module docstring).

    Parameters
    ----------
    means_goal : array of shape (n_goal, d)
    covars_goal : array of shape (n_goal, d, d), or (n_goal, d) diagonal variances
    start_state, final_state : int
        The skill's first and last expected goal states.
    n_std, min_slack, max_final_slack : float
        Floor of state g: ``p(mu_g) - max(n_std * sd_g, min_slack)``, the final
        state's slack at most ``max_final_slack``.
    goal_slack : float
        The skill's last keyframe needs ``1 - goal_slack`` (if it expects the final
        state).

    Returns
    -------
    ProgressAxis, or None when the start and final states coincide (or their means
    do): the demonstrations did not move the object and there is no axis.
    """
    means = np.asarray(means_goal, dtype=float)
    covars = np.asarray(covars_goal, dtype=float)
    if covars.ndim == 2:
        covars = np.stack([np.diag(c) for c in covars])
    if start_state == final_state:
        return None
    origin = means[start_state]
    u = means[final_state] - origin
    uu = float(u @ u)
    if not np.isfinite(uu) or uu <= 1e-12:
        return None
    centre = (means - origin) @ u / uu
    sd = np.sqrt(np.einsum("i,gij,j->g", u, covars, u)) / uu
    slack = np.maximum(n_std * sd, min_slack)
    slack[final_state] = min(slack[final_state], max(max_final_slack, min_slack))
    floors = centre - slack
    goal_floor = max(float(floors[final_state]), float(centre[final_state]) - goal_slack)
    return ProgressAxis(origin=origin.copy(), direction=u, floors=floors, centres=centre,
                        final_state=int(final_state), goal_floor=goal_floor)


def axis_states(expected_goal: np.ndarray,
                final_states: np.ndarray | None = None) -> tuple[int, int]:
    """The start and final goal states a skill's progress axis runs between (§5, §11).

    Parameters
    ----------
    expected_goal : int array of shape (m,)
        The trajectory's expected goal states.
    final_states : int array of shape (n_final,), optional
        The skill's final goal states F; None (skill files before §11): the
        trajectory's last expected state is the final one.

    Returns
    -------
    start, final : int
        ``expected_goal[0]`` and the trajectory's last expected state when it is in F
        and differs from the start; otherwise the first state of F that differs from
        the start (so an axis exists whenever the skill has a start state and a final
        state apart from it); ``final == start`` when there is none.
    """
    goals = np.asarray(expected_goal, dtype=int)
    start, last = int(goals[0]), int(goals[-1])
    if final_states is None:
        return start, last
    final = [int(g) for g in np.asarray(final_states, dtype=int)]
    if last in final and last != start:
        return start, last
    others = [g for g in final if g != start]
    return start, (others[0] if others else start)


def keyframe_met(axis: ProgressAxis | None, expected_goal: np.ndarray, index: int,
                 observed_goal: int, goal_obs: np.ndarray) -> bool:
    """Whether keyframe ``index`` of a trajectory meets its sub-goal, as the assessment
    judges its last keyframe: the decoded goal state is the expected one (or, with an
    axis, lies past it), and its progress reaches the keyframe's floor.

    Parameters
    ----------
    axis : ProgressAxis or None
        None: the paper's comparison of goal states alone.
    expected_goal : int array of shape (m,)
        The trajectory's expected goal states (the floors depend on the whole of it).
    index : int
        The keyframe, 0 <= index < m.
    observed_goal : int
        The goal state decoded there.
    goal_obs : array of shape (d,)
        The goal features observed there.
    """
    expected = np.asarray(expected_goal, dtype=int)
    if axis is None:
        return int(observed_goal) == int(expected[index])
    state_ok = (int(observed_goal) == int(expected[index])
                or bool(axis.ahead(np.array([observed_goal]), expected[index:index + 1])[0]))
    floor = float(axis.keyframe_floors(expected)[index])
    return state_ok and float(axis.progress(np.asarray(goal_obs)[None])[0]) >= floor


def assess_with_progress(
    axis: ProgressAxis | None,
    expected_goal: np.ndarray,
    observed_goal: np.ndarray,
    observed_action: np.ndarray,
    goal_obs: np.ndarray,
) -> Assessment:
    """Sub-goal assessment (paper Alg. 1) with the progress floor and early arrivals.

    Parameters
    ----------
    axis : ProgressAxis or None
        None: the paper's comparison of goal states alone.
    expected_goal, observed_goal, observed_action : int arrays of shape (m,)
    goal_obs : array of shape (m, d)
        Goal features at the executed keyframes.

    Returns
    -------
    Assessment
    """
    if axis is None:
        return assess_subgoals(expected_goal, observed_goal, observed_action)
    return assess_subgoals(expected_goal, observed_goal, observed_action,
                           reached=axis.reached(goal_obs, expected_goal),
                           ahead=axis.ahead(observed_goal, expected_goal))


__all__ = ["GOAL_SLACK", "MAX_FINAL_SLACK", "MIN_SLACK", "N_STD", "ProgressAxis",
           "assess_with_progress", "axis_states", "fit_progress_axis", "keyframe_met"]
