"""POMRP reward learned from the goal chain of the DBN (docs/algorithms.md §4).

After Eteke, Kebude and Akgun (2021): the goal part of the DBN is read as a
partially observable Markov reward process. Goal states where demonstrations end
earn reward 1, state values come from an exact linear solve, and an executed
rollout earns at each 10 Hz step the belief-weighted value of the goal states.

Decisions (documented in docs/repair.md):

- **Termination is absorbing.** The DBN stops after (a, g) with probability
  tau(a, g); after a skill ends the object stays where it is, so the goal chain used
  here is ``P(g -> g') = (1 - tau(g)) P_g(g, g') + tau(g) [g = g']`` with
  ``tau(g) = sum_a w(a|g) tau(a, g)``. Without it the rows of final states are mostly
  pseudo-counts and the value of a final state would leak to unrelated states.
- **Exact values.** ``V = (I - gamma P)^-1 r`` by ``numpy.linalg.solve``, then min-max
  normalised to [0, 1] (all zeros when V is constant).
- **Stream-rate filter.** The chain moves once per keyframe but goal features arrive
  at 10 Hz. With ``n`` expected stream samples per keyframe the filter uses
  ``P_n = (1 - 1/n) I + (1/n) P``: a keyframe transition happens on average once
  every ``n`` samples, so the expected dwell time matches the keyframe chain.
- **Tempered stream emissions.** The goal likelihoods of 10 Hz samples are raised to
  a power kappa so that one goal state's mean is 16 nats from another's
  (:func:`emission_scale`); with kappa = 1 the belief is a staircase.
- **Progress term.** The belief-weighted value is a staircase over 2-4 goal states:
  a drawer opened a third of the way already decodes as *open* and earns the full
  value. With a progress axis (:mod:`learners.progress`) the reward blends in the
  continuous progress along the demonstrations' start-to-goal direction:
  ``r_t = (1 - w) b_t . V + w clip(p(y_t), 0, 1)`` with w = 0.5, so a rollout that
  moves the object further earns more even within one goal state. Without an axis
  (start and final goal states coincide) ``r_t = b_t . V``, the paper's reward.
- **Normalised return.** ``R = sum_t r_t`` with ``r_t`` in [0, 1] is logged;
  the value the learner uses and reports is the average-reward return with an
  absorbing end, ``250 * r_T`` (:func:`normalised_return`), in the paper's [0, 250].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from learners.dbn import forward_filter, full_covars, log_density
from learners.progress import ProgressAxis

#: Discount of the POMRP value (docs/algorithms.md §4).
GAMMA = 0.9
#: Upper end of the reported return range (the paper's tables).
RETURN_SCALE = 250.0
#: Evidence (nats) between neighbouring goal states' means (see :func:`emission_scale`).
EVIDENCE_NATS = 16.0
#: Weight w of the continuous progress term in the dense reward (see the module
#: docstring): half, so the goal chain's values still decide between goal states and
#: progress decides within one.
PROGRESS_WEIGHT = 0.5
#: Least share of the demonstrations' end posterior mass that makes a goal state final
#: (docs/algorithms.md §11): one half, so the end state of a minority is not a goal.
MIN_END_FRACTION = 0.5


def final_goal_states(goal_paths: Sequence[np.ndarray]) -> np.ndarray:
    """Goal states where the demonstrations end (set F).

    Parameters
    ----------
    goal_paths : sequence of int arrays of shape (m_i,)
        Viterbi goal states of each demonstration.

    Returns
    -------
    array of int, shape (n_final,)
        Sorted unique last goal states.
    """
    if not goal_paths:
        raise ValueError("need at least one decoded demonstration to find final goal states")
    return np.unique([int(np.asarray(p)[-1]) for p in goal_paths])


def final_states_from_ends(
    end_posteriors: np.ndarray, min_fraction: float = MIN_END_FRACTION,
    start_states: np.ndarray | None = None,
) -> np.ndarray:
    """Final goal states F by the share of demonstrations ending in each (§11).

    A goal state g is final when the demonstrations' end posteriors put at least
    ``min_fraction`` of their total mass on it,
    ``sum_i p_i(g) / n >= min_fraction`` with ``p_i`` demonstration i's goal
    posterior at its last keyframe. With the default one half, a state where a
    minority of the demonstrations end (a failed one: the lid still open) is not
    rewarded. If no state qualifies (the ends are spread), the state with the most
    mass is final, chosen among the states other than ``start_states`` when any of them
    has mass. A state in ``start_states`` (where the demonstrations start) is
    final only when no other state is: demonstrations that end where they started
    did not change the object (half of them in a tie are not the task).

    Parameters
    ----------
    end_posteriors : array of shape (n_demos, n_goal), or (n_goal,) summed end mass
        Rows are probability vectors (or expected counts; only ratios matter).
    min_fraction : float in (0, 1]
    start_states : int array, optional
        Goal states the demonstrations start in.

    Returns
    -------
    array of int, shape (n_final,)
        Sorted goal states; at most two with ``min_fraction`` = 0.5 (a tie).
    """
    if not 0.0 < min_fraction <= 1.0:
        raise ValueError(f"min_fraction must be in (0, 1] (got {min_fraction})")
    mass = np.atleast_2d(np.asarray(end_posteriors, dtype=float)).sum(axis=0)
    total = float(mass.sum())
    if not np.isfinite(total) or total <= 0.0:
        raise ValueError("end posteriors must have a positive, finite total mass")
    share = mass / total
    final = np.flatnonzero(share >= min_fraction - 1e-12)
    starts = (np.zeros(0, dtype=int) if start_states is None
              else np.asarray(start_states, dtype=int))
    if not final.size:
        # the ends are spread: the state with the most end mass, a state other than the
        # start if any has mass (less than half the mass is on the start state here)
        others = np.setdiff1d(np.flatnonzero(mass > 0.0), starts)
        pool = others if others.size else np.arange(mass.size)
        final = np.array([int(pool[np.argmax(mass[pool])])])
    moved = np.setdiff1d(final, starts)
    return moved if moved.size else final


def final_states_from_terminal(
    occupancy: np.ndarray, terminal: np.ndarray, min_count: float = 0.5,
    min_fraction: float | None = None,
) -> np.ndarray:
    """Final goal states F when the demonstrations' Viterbi paths are not at hand.

    ``occupancy(a, g) * tau(a, g)`` is the expected number of demonstrations ending in
    (a, g) (tau is fitted as ends / occupancy); F holds the goal states where at least
    ``min_count`` demonstrations are expected to end (the most likely one if none).
    This count rule is kept for skill files written before §11, which store no final
    states; with ``min_fraction`` the share rule of :func:`final_states_from_ends` is
    applied to the same expected ends instead.

    Parameters
    ----------
    occupancy, terminal : arrays of shape (n_action, n_goal)
    min_count : float
    min_fraction : float in (0, 1], optional

    Returns
    -------
    array of int, shape (n_final,)
    """
    ends = (np.asarray(occupancy, dtype=float) * np.asarray(terminal, dtype=float)).sum(axis=0)
    if min_fraction is not None:
        return final_states_from_ends(ends, min_fraction)
    final = np.flatnonzero(ends >= min_count)
    return final if final.size else np.array([int(np.argmax(ends))])


def occupancy_from_paths(
    action_paths: Sequence[np.ndarray], goal_paths: Sequence[np.ndarray], n_action: int,
    n_goal: int,
) -> np.ndarray:
    """Hard occupancy counts of (a, g) from Viterbi paths.

    Use when the DBN's posteriors gamma_t(a, g) are not available; summing the
    posteriors is the soft version of the same statistic.

    Returns
    -------
    array of shape (n_action, n_goal)
        Number of keyframes decoded as (a, g).
    """
    occ = np.zeros((n_action, n_goal))
    for a_path, g_path in zip(action_paths, goal_paths, strict=True):
        np.add.at(occ, (np.asarray(a_path, dtype=int), np.asarray(g_path, dtype=int)), 1.0)
    return occ


def action_given_goal(occupancy: np.ndarray, pseudo_count: float = 1e-3) -> np.ndarray:
    """Posterior weights w(a|g) from occupancy of (a, g).

    Parameters
    ----------
    occupancy : array of shape (n_action, n_goal)
        Summed posterior (or hard) occupancy of each joint state in the demonstrations.
    pseudo_count : float
        Added to every cell so goal states never visited get uniform weights.

    Returns
    -------
    array of shape (n_action, n_goal)
        Columns sum to 1.
    """
    occ = np.asarray(occupancy, dtype=float) + pseudo_count
    return occ / occ.sum(axis=0, keepdims=True)


def goal_chain(
    transmat_goal: np.ndarray, weights: np.ndarray, terminal: np.ndarray | None = None
) -> np.ndarray:
    """Goal-chain transition matrix P(g -> g') (absorbing at termination).

    Parameters
    ----------
    transmat_goal : array of shape (n_action, n_goal, n_goal)
        T_g[a, g, g'] of the DBN.
    weights : array of shape (n_action, n_goal)
        w(a|g), columns summing to 1 (:func:`action_given_goal`).
    terminal : array of shape (n_action, n_goal), optional
        tau(a, g); when given, the chain stays put with probability tau(g).

    Returns
    -------
    array of shape (n_goal, n_goal)
        Row-stochastic matrix.
    """
    t_g = np.asarray(transmat_goal, dtype=float)
    w = np.asarray(weights, dtype=float)
    chain = np.einsum("ag,agh->gh", w, t_g)
    if terminal is not None:
        tau = np.einsum("ag,ag->g", w, np.asarray(terminal, dtype=float))
        chain = (1.0 - tau)[:, None] * chain + np.diag(tau)
    return chain / chain.sum(axis=1, keepdims=True)


def state_values(chain: np.ndarray, final_states: np.ndarray, gamma: float = GAMMA) -> np.ndarray:
    """Values V = (I - gamma P)^-1 r, min-max normalised to [0, 1].

    Parameters
    ----------
    chain : array of shape (n_goal, n_goal)
        Goal-chain transition matrix.
    final_states : int array of shape (n_final,)
        States with reward 1 (all others 0).
    gamma : float
        Discount in [0, 1).

    Returns
    -------
    array of shape (n_goal,)
        Values in [0, 1]; zeros if all raw values are equal.
    """
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must be in [0, 1) (got {gamma})")
    n = chain.shape[0]
    r = np.zeros(n)
    r[np.asarray(final_states, dtype=int)] = 1.0
    v = np.linalg.solve(np.eye(n) - gamma * chain, r)
    span = v.max() - v.min()
    return (v - v.min()) / span if span > 0 else np.zeros(n)


def stream_transition(chain: np.ndarray, samples_per_keyframe: float) -> np.ndarray:
    """Slow a keyframe-rate chain to the stream rate: (1 - 1/n) I + (1/n) P.

    Parameters
    ----------
    chain : array of shape (n_goal, n_goal)
    samples_per_keyframe : float
        Expected number of 10 Hz samples between keyframes, >= 1.

    Returns
    -------
    array of shape (n_goal, n_goal)
    """
    n = float(samples_per_keyframe)
    if n < 1.0:
        raise ValueError(f"samples_per_keyframe must be >= 1 (got {n})")
    return (1.0 - 1.0 / n) * np.eye(chain.shape[0]) + chain / n


def gaussian_loglik(y: np.ndarray, means: np.ndarray, covars: np.ndarray) -> np.ndarray:
    """Log density of each observation under each full-covariance Gaussian.

    A thin front to :func:`learners.dbn.log_density` (the one implementation);
    diagonal variances are expanded to full matrices first.

    Parameters
    ----------
    y : array of shape (T, d)
    means : array of shape (k, d)
    covars : array of shape (k, d, d), or (k, d) diagonal variances

    Returns
    -------
    array of shape (T, k)
    """
    y = np.atleast_2d(np.asarray(y, dtype=float))
    covars = np.asarray(covars, dtype=float)
    if covars.ndim == 2:  # diagonal variances (k, d)
        covars = full_covars(covars, "diag")
    return log_density(y, np.asarray(means, dtype=float), covars, "full")


@dataclass(frozen=True)
class POMRPReward:
    """The learned reward: goal emissions, stream-rate goal chain and state values.

    Attributes
    ----------
    values : array of shape (n_goal,)
        V(g) in [0, 1].
    transition : array of shape (n_goal, n_goal)
        Stream-rate transition used by the filter.
    startprob : array of shape (n_goal,)
        Default belief before a rollout's first observation.
    means : array of shape (n_goal, d)
    covars : array of shape (n_goal, d, d)
    emission_scale : float
        Exponent kappa of the stream emission likelihoods (see :func:`emission_scale`).
    progress : ProgressAxis or None
        Continuous progress blended into the reward (None: the paper's b_t . V only).
    progress_weight : float in [0, 1]
        Weight w of the progress term.
    """

    values: np.ndarray
    transition: np.ndarray
    startprob: np.ndarray
    means: np.ndarray
    covars: np.ndarray
    emission_scale: float = 1.0
    progress: ProgressAxis | None = None
    progress_weight: float = PROGRESS_WEIGHT

    def beliefs(self, goal_obs: np.ndarray, prior: np.ndarray | None = None) -> np.ndarray:
        """Filtered goal beliefs, array of shape (T, n_goal), for goal_obs (T, d)."""
        prior = self.startprob if prior is None else prior
        log_em = self.emission_scale * gaussian_loglik(goal_obs, self.means, self.covars)
        return forward_filter(log_em, self.transition, prior)

    def rewards(self, beliefs: np.ndarray, goal_obs: np.ndarray | None = None) -> np.ndarray:
        """Dense rewards, array of shape (T,).

        Parameters
        ----------
        beliefs : array of shape (T, n_goal)
            Filtered goal beliefs (:meth:`beliefs`).
        goal_obs : array of shape (T, d), optional
            The observations the beliefs came from; required with a progress axis.

        Returns
        -------
        array of shape (T,)
            ``b_t . V``, blended with the clipped progress when there is an axis.
        """
        value = np.asarray(beliefs) @ self.values
        if self.progress is None:
            return value
        if goal_obs is None:
            raise ValueError("this reward has a progress term: pass the goal observations")
        prog = np.clip(self.progress.progress(goal_obs), 0.0, 1.0)
        w = self.progress_weight
        return (1.0 - w) * value + w * prog


def emission_scale(means: np.ndarray, covars: np.ndarray, nats: float = EVIDENCE_NATS) -> float:
    """Exponent kappa of the 10 Hz emission likelihoods (decision, docs/repair.md).

    The goal Gaussians are fitted on ~5 keyframes per state with tiny covariances, so
    one stream sample between two states already gives log-odds in the thousands and
    the belief (hence the reward) is a staircase over the few goal states. Stream
    samples are also strongly correlated (10 per keyframe). The likelihoods are
    therefore raised to kappa such that moving from one state's mean to another's
    costs ``nats`` of evidence (median over ordered pairs of states):
    ``kappa = nats / median_{i != j} [log N(mu_i; mu_i, S_i) - log N(mu_j; mu_i, S_i)]``.

    Returns
    -------
    float in (0, 1]
    """
    ll = gaussian_loglik(means, means, covars)  # ll[j, i] = log N(mu_j; mu_i, S_i)
    gaps = [ll[i, i] - ll[j, i] for i in range(len(means)) for j in range(len(means)) if i != j]
    if not gaps:
        return 1.0
    return float(min(1.0, nats / max(float(np.median(gaps)), 1e-12)))


def normalised_return(rewards: np.ndarray) -> float:
    """Average-reward return of a rollout with an absorbing end, scaled to [0, 250].

    After a rollout the world stays as the rollout left it (the same absorbing reading
    as for the values), so the return over a horizon H is ``sum_{t<=T} r_t + (H - T)
    r_T``; divided by H it tends to the last reward ``r_T`` as H grows. The finite
    mean ``sum(r) / T`` also counts *when* progress happened and ranked rollouts by
    their true progress worse (docs/repair.md). Returns 0 for an empty rollout.
    """
    r = np.asarray(rewards, dtype=float)
    return float(RETURN_SCALE * r[-1]) if r.size else 0.0


def cumulative_return(rewards: np.ndarray) -> float:
    """The paper's cumulative reward of a rollout, scaled to [0, 250].

    ``sum_t r_t`` over the rollout's T samples, divided by T (each ``r_t`` lies in
    [0, 1], so T is the largest sum) and multiplied by 250: the paper's "cumulative
    reward (normalized between 0 and 250)". Unlike :func:`normalised_return` it counts
    how long the rollout took to make progress (docs/algorithms.md §10.6). Returns 0 for
    an empty rollout.

    Parameters
    ----------
    rewards : array of shape (T,)
    """
    r = np.asarray(rewards, dtype=float)
    return float(RETURN_SCALE * r.mean()) if r.size else 0.0


def fit_pomrp_reward(
    *,
    transmat_goal: np.ndarray,
    occupancy: np.ndarray,
    goal_paths: Sequence[np.ndarray] | None,
    means_goal: np.ndarray,
    covars_goal: np.ndarray,
    startprob_goal: np.ndarray,
    terminal: np.ndarray | None = None,
    samples_per_keyframe: float = 10.0,
    gamma: float = GAMMA,
    evidence_nats: float | None = EVIDENCE_NATS,
    progress: ProgressAxis | None = None,
    progress_weight: float = PROGRESS_WEIGHT,
    final_states: np.ndarray | None = None,
) -> POMRPReward:
    """Build the POMRP reward from a fitted DBN's goal part (docs/algorithms.md §4).

    Parameters
    ----------
    transmat_goal : array of shape (n_action, n_goal, n_goal)
    occupancy : array of shape (n_action, n_goal)
        Posterior (or Viterbi) occupancy of (a, g) in the demonstrations.
    goal_paths : sequence of int arrays, or None
        Viterbi goal paths of the demonstrations (their last states form F); None
        derives F from ``terminal`` (:func:`final_states_from_terminal`).
    means_goal : array of shape (n_goal, d)
    covars_goal : array of shape (n_goal, d, d)
    startprob_goal : array of shape (n_goal,)
    terminal : array of shape (n_action, n_goal), optional
    samples_per_keyframe : float
        Expected 10 Hz samples per keyframe segment (see :func:`stream_transition`).
    gamma : float
    evidence_nats : float or None
        Sets the emission exponent (:func:`emission_scale`); None keeps kappa = 1.
    progress : ProgressAxis, optional
        Blends continuous progress into the reward (:meth:`POMRPReward.rewards`).
    progress_weight : float in [0, 1]
    final_states : int array of shape (n_final,), optional
        F as chosen when the skill was learned (§11); takes precedence over
        ``goal_paths`` and ``terminal``.

    Returns
    -------
    POMRPReward
    """
    w = action_given_goal(occupancy)
    chain = goal_chain(transmat_goal, w, terminal)
    if final_states is not None:
        final = np.unique(np.asarray(final_states, dtype=int))
        if final.size == 0 or final.min() < 0 or final.max() >= chain.shape[0]:
            raise ValueError(f"final_states must be goal states in [0, {chain.shape[0]}) "
                             f"(got {final.tolist()})")
    elif goal_paths is not None:
        final = final_goal_states(goal_paths)
    elif terminal is not None:
        final = final_states_from_terminal(occupancy, terminal)
    else:
        raise ValueError("need goal_paths or terminal to find the final goal states")
    values = state_values(chain, final, gamma)
    means = np.asarray(means_goal, dtype=float)
    covars = np.asarray(covars_goal, dtype=float)
    return POMRPReward(
        values=values,
        transition=stream_transition(chain, samples_per_keyframe),
        startprob=np.asarray(startprob_goal, dtype=float),
        means=means,
        covars=covars,
        emission_scale=emission_scale(means, covars, evidence_nats) if evidence_nats else 1.0,
        progress=progress,
        progress_weight=float(progress_weight),
    )


def samples_per_keyframe(n_samples: int, n_keyframes: int) -> float:
    """Expected stream samples per keyframe, max(1, n_samples / n_keyframes)."""
    return max(1.0, n_samples / max(n_keyframes, 1))


__all__ = [
    "EVIDENCE_NATS",
    "GAMMA",
    "MIN_END_FRACTION",
    "RETURN_SCALE",
    "PROGRESS_WEIGHT",
    "POMRPReward",
    "action_given_goal",
    "cumulative_return",
    "emission_scale",
    "final_goal_states",
    "final_states_from_ends",
    "final_states_from_terminal",
    "fit_pomrp_reward",
    "forward_filter",
    "gaussian_loglik",
    "goal_chain",
    "normalised_return",
    "occupancy_from_paths",
    "state_values",
    "samples_per_keyframe",
    "stream_transition",
]
