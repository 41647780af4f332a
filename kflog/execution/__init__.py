"""Executing a skill on a robot: the one executor, perturbations, ``kflog execute``.

- :mod:`kflog.execution.executor`: :class:`SkillExecutor`, :func:`run_chunks` and the
  rollout window, through which every execution of kflog runs (``kflog execute``, the
  repair, the replay, the Gymnasium env);
- :mod:`kflog.execution.perturbation`: ``--perturb`` drawn at random or from the paper;
- :mod:`kflog.execution.execute`: ``kflog execute`` (one run, optionally logged).
"""

from kflog.execution.executor import (
    MAX_PERTURBATION_M,
    PERTURB_HELP,
    Judgement,
    Prepared,
    Run,
    SkillExecutor,
    check_commanded,
    expected_samples_per_keyframe,
    parse_perturbations,
    perturb_skill,
    prepare,
    run_chunks,
    skill_reward,
)

__all__ = [
    "MAX_PERTURBATION_M",
    "PERTURB_HELP",
    "Judgement",
    "Prepared",
    "Run",
    "SkillExecutor",
    "check_commanded",
    "expected_samples_per_keyframe",
    "parse_perturbations",
    "perturb_skill",
    "prepare",
    "run_chunks",
    "skill_reward",
]
