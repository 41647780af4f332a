"""Executing a skill on a robot: the one executor, perturbations, ``kflog execute``.

- :mod:`kflog.execution.executor`: :class:`SkillExecutor`, :func:`run_chunks` and the
  rollout window, through which every execution of kflog runs (``kflog execute``, the
  repair, the replay, the Gymnasium env);
- :mod:`kflog.execution.perturbation`: ``--perturb`` drawn at random or from the paper;
- :mod:`kflog.execution.execute`: ``kflog execute`` (one run, optionally logged).
"""

from __future__ import annotations

from kflog._lazy import lazy_getattr

#: Public name -> the module that defines it; imported on first use, so that importing
#: a light sub-module (e.g. for ``kflog --help``) does not load the learners.
_WHERE = {
    "MAX_PERTURBATION_M": "kflog.execution.executor",
    "PERTURB_HELP": "kflog.execution.executor",
    "Judgement": "kflog.execution.executor",
    "MeanRun": "kflog.execution.executor",
    "Prepared": "kflog.execution.executor",
    "RolloutWindow": "kflog.execution.executor",
    "Run": "kflog.execution.executor",
    "SkillExecutor": "kflog.execution.executor",
    "check_commanded": "kflog.execution.executor",
    "execute_mean": "kflog.execution.executor",
    "execute_rollout": "kflog.execution.executor",
    "expected_samples_per_keyframe": "kflog.execution.executor",
    "parse_perturbations": "kflog.execution.executor",
    "perturb_skill": "kflog.execution.executor",
    "prepare": "kflog.execution.executor",
    "reset_seed": "kflog.execution.executor",
    "rollout_window": "kflog.execution.executor",
    "run_chunks": "kflog.execution.executor",
    "skill_reward": "kflog.execution.executor",
    "upstream_states": "kflog.execution.executor",
    "window_poses": "kflog.execution.executor",
}

__getattr__ = lazy_getattr(__name__, _WHERE)


__all__ = sorted(_WHERE)
