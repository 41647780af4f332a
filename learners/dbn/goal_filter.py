"""Online forward filter over the goal chain of a fitted KeyframeDBN (ALGORITHMS.md §3)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from learners.dbn import _kernels as k

if TYPE_CHECKING:
    from learners.dbn.model import KeyframeDBN


class GoalFilter:
    """Online forward filter over the goal chain only (ALGORITHMS.md §3).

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


__all__ = ["GoalFilter"]
