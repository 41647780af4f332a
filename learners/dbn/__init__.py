"""The keyframe DBN: two coupled hidden chains learned by EM (ALGORITHMS.md §2)."""

from learners.dbn._validate import DemoError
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
    "Trajectory",
]
