"""The paper's experiments as one sweep: ``kflog experiment`` (docs/algorithms.md §10.6).

Public names (imported lazily, so ``kflog --help`` stays fast): ``ExperimentConfig``,
``Case``, ``ALL_TASKS``, ``METHODS`` (``config``), ``run_sweep``, ``CaseOutcome``
(``runner``), ``write_report`` (``report``).
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "ALL_TASKS": "config", "METHODS": "config", "Case": "config", "ExperimentConfig": "config",
    "CaseOutcome": "runner", "run_sweep": "runner", "write_report": "report",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
