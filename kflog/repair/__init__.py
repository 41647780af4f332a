"""Repairing a skill: the runner on a robot, ``kflog improve``, its log, ``kflog reupdate``.

- :mod:`kflog.repair.runner`: :class:`RobotRunner`, the mean skill and the segment
  rollouts executed through :mod:`kflog.execution`;
- :mod:`kflog.repair.session`: :func:`improve` (``kflog improve``) and its result;
- :mod:`kflog.repair.log`: :class:`RepairLog`, every message of a repair;
- :mod:`kflog.repair.reupdate`: every policy update recomputed from a log alone.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Public name -> the module that defines it; imported on first use, so that importing
#: a light sub-module (e.g. for ``kflog --help``) does not load the learners.
_WHERE = {
    "ImproveResult": "kflog.repair.session",
    "improve": "kflog.repair.session",
    "RepairLog": "kflog.repair.log",
    "SessionClock": "kflog.repair.log",
    "RobotRunner": "kflog.repair.runner",
}



def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_WHERE)
