"""The paper's experiments as one sweep: ``kflog experiment`` (ALGORITHMS.md §6)."""

from kflog.experiment.config import ALL_TASKS, METHODS, Case, ExperimentConfig
from kflog.experiment.report import write_report
from kflog.experiment.runner import CaseOutcome, run_sweep

__all__ = [
    "ALL_TASKS",
    "METHODS",
    "Case",
    "CaseOutcome",
    "ExperimentConfig",
    "run_sweep",
    "write_report",
]
