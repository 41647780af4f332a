"""Repairing a skill: the runner on a robot, ``kflog improve``, its log, ``kflog reupdate``.

- :mod:`kflog.repair.runner`: :class:`RobotRunner`, the mean skill and the segment
  rollouts executed through :mod:`kflog.execution`;
- :mod:`kflog.repair.improve`: :func:`improve` (``kflog improve``) and its result;
- :mod:`kflog.repair.log`: :class:`RepairLog`, every message of a repair;
- :mod:`kflog.repair.reupdate`: every policy update recomputed from a log alone.
"""

from kflog.repair.improve import ImproveResult, improve
from kflog.repair.log import RepairLog, SessionClock
from kflog.repair.runner import RobotRunner

__all__ = ["ImproveResult", "RepairLog", "RobotRunner", "SessionClock", "improve"]
