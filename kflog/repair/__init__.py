"""Repairing a skill: the runner on a robot, ``kflog improve``, its log, ``kflog reupdate``.

- :mod:`kflog.repair.runner`: :class:`RobotRunner`, the mean skill and the segment
  rollouts executed through :mod:`kflog.execution`;
- :mod:`kflog.repair.session`: :func:`improve` (``kflog improve``) and its result;
- :mod:`kflog.repair.log`: :class:`RepairLog`, every message of a repair;
- :mod:`kflog.repair.reupdate`: every policy update recomputed from a log alone.
"""

from __future__ import annotations

from kflog._lazy import lazy_getattr

#: Public name -> the module that defines it; imported on first use, so that importing
#: a light sub-module (e.g. for ``kflog --help``) does not load the learners.
_WHERE = {
    "ImproveResult": "kflog.repair.session",
    "improve": "kflog.repair.session",
    "RepairLog": "kflog.repair.log",
    "SessionClock": "kflog.repair.log",
    "RobotRunner": "kflog.repair.runner",
}

__getattr__ = lazy_getattr(__name__, _WHERE)


__all__ = sorted(_WHERE)
