"""Online forward filter over the goal chain (docs/algorithms.md §2.7).

:class:`GoalFilter` filters a fitted KeyframeDBN's goal observations one at a time;
:func:`forward_filter` filters a whole stream of log-likelihoods from a prior (the POMRP
reward's beliefs, :mod:`learners.reward`). Both run :func:`_kernels.filter_step`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from sklearn.utils.validation import check_is_fitted

from learners.dbn import _kernels as k

if TYPE_CHECKING:
    from learners.dbn.model import KeyframeDBN


def forward_filter(
    log_emission: np.ndarray, transition: np.ndarray, prior: np.ndarray
) -> np.ndarray:
    """Online forward filter b_t(g) = P(g_t | y_1..t) in log space.

    Unlike :class:`GoalFilter`, whose first observation corrects the start
    probabilities directly, ``prior`` is the belief *before* the stream: it is
    propagated once, then updated.

    Parameters
    ----------
    log_emission : array of shape (T, n_goal)
        log p(y_t | g).
    transition : array of shape (n_goal, n_goal)
        Stream-rate transition matrix.
    prior : array of shape (n_goal,)
        Belief before the first observation.

    Returns
    -------
    array of shape (T, n_goal)
        Filtered beliefs, rows sum to 1.
    """
    log_t = k.safe_log(transition)
    log_b = k.safe_log(np.asarray(prior, dtype=float))
    out = np.empty_like(log_emission, dtype=float)
    for t, le in enumerate(log_emission):
        log_b = k.filter_step(log_b, None, log_t, le)
        out[t] = np.exp(log_b)
    return out


class GoalFilter:
    """Online forward filter over the goal chain only (docs/algorithms.md §2.7).

    Parameters
    ----------
    model : fitted KeyframeDBN
    transmat : array of shape (l_G, l_G), default ``model.goal_transmat()`` (e.g. pass
        a transition slowed to the 10 Hz stream rate)
    startprob : array of shape (l_G,), default ``model.startprob_goal_``
    """

    def __init__(
        self,
        model: KeyframeDBN,
        transmat: np.ndarray | None = None,
        startprob: np.ndarray | None = None,
    ) -> None:
        check_is_fitted(model)
        self.model = model
        p = model.goal_transmat() if transmat is None else np.asarray(transmat, dtype=float)
        s = model.startprob_goal_ if startprob is None else np.asarray(startprob, dtype=float)
        self.log_transmat = k.safe_log(p)
        self.log_startprob = k.safe_log(s)
        self.reset()

    def reset(self) -> None:
        """Forget all observations."""
        self.log_belief: np.ndarray | None = None

    def update(self, y: np.ndarray) -> np.ndarray:
        """Add one goal observation y (shape (d,)); return the belief, shape (l_G,)."""
        lfp = self.model.goal_log_likelihood(np.asarray(y, dtype=float).reshape(1, -1))[0]
        self.log_belief = k.filter_step(self.log_belief, self.log_startprob,
                                        self.log_transmat, lfp)
        return np.exp(self.log_belief)


__all__ = ["GoalFilter", "forward_filter"]
