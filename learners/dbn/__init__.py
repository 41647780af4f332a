"""The keyframe DBN: two coupled hidden chains learned by EM (docs/algorithms.md §2).

Besides the model, the Gaussian log density of its emissions (:func:`log_density`,
:func:`full_covars`) and the goal-chain filter (:func:`forward_filter`) are public:
:mod:`learners.reward` builds on them.
"""

from learners.dbn._gaussian import full_covars, log_density
from learners.dbn._structs import SequenceBatch
from learners.dbn._validate import DemoError
from learners.dbn.goal_filter import forward_filter
from learners.dbn.model import (
    PARAM_NAMES,
    ConvergenceMonitor,
    GoalFilter,
    KeyframeDBN,
    Posteriors,
    Trajectory,
)

__all__ = [
    "PARAM_NAMES",
    "ConvergenceMonitor",
    "DemoError",
    "GoalFilter",
    "KeyframeDBN",
    "Posteriors",
    "SequenceBatch",
    "Trajectory",
    "forward_filter",
    "full_covars",
    "log_density",
]
