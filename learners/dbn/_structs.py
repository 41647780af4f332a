"""Small containers of the DBN: posteriors, trajectories, the EM monitor, batched sequences."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np


class Posteriors(NamedTuple):
    """State posteriors of one sequence of m keyframes."""

    joint: np.ndarray  #: (m, l_A, l_G)
    action: np.ndarray  #: (m, l_A)
    goal: np.ndarray  #: (m, l_G)


class Trajectory(NamedTuple):
    """A generated keyframe trajectory (docs/algorithms.md §3)."""

    poses: np.ndarray  #: (m, 7) action-state means, unit quaternions
    action_states: np.ndarray  #: (m,) int
    goal_states: np.ndarray  #: (m,) int, the expected goal state at each keyframe
    log_prob: float  #: log P(joint state path), emissions excluded
    valid: bool  #: False when no sampled path avoided revisits (fallback used)


@dataclass
class ConvergenceMonitor:
    """Log-likelihood history of one EM run."""

    tol: float
    n_iter: int
    history: list[float] = field(default_factory=list)

    def report(self, ll: float) -> bool:
        """Record ``ll``; return True when EM should stop."""
        self.history.append(ll)
        if len(self.history) >= self.n_iter:
            return True
        return len(self.history) > 1 and self.history[-1] - self.history[-2] < self.tol

    @property
    def converged(self) -> bool:
        """True if the last improvement was below ``tol``."""
        h = self.history
        return len(h) > 1 and h[-1] - h[-2] < self.tol


class SequenceBatch:
    """Observations of several sequences pooled (N, .) plus their padded layout.

    Parameters
    ----------
    xs : list of arrays of shape (m_i, 7)
        Aligned action observations (``KeyframeDBN.align_actions``) of each sequence.
    ys : list of arrays of shape (m_i, d)
        Goal observations of each sequence.
    """

    def __init__(self, xs: list[np.ndarray], ys: list[np.ndarray]) -> None:
        self.x = np.concatenate(xs)
        self.y = np.concatenate(ys)
        self.lengths = np.array([len(x) for x in xs], dtype=np.intp)
        self.t_max = int(self.lengths.max())
        starts = np.concatenate([[0], np.cumsum(self.lengths)[:-1]])
        self.seq = np.repeat(np.arange(len(xs)), self.lengths)
        self.t = np.arange(len(self.x)) - np.repeat(starts, self.lengths)
        self.flat = self.seq * self.t_max + self.t
        self.rel_time = self.t / np.maximum(np.repeat(self.lengths, self.lengths) - 1, 1)

    def padded(self, frames: np.ndarray) -> np.ndarray:
        """(N, S) -> (n, T, S) with zero padding."""
        out = np.zeros((len(self.lengths) * self.t_max, frames.shape[1]))
        out[self.flat] = frames
        return out.reshape(len(self.lengths), self.t_max, -1)


__all__ = ["ConvergenceMonitor", "Posteriors", "SequenceBatch", "Trajectory"]
