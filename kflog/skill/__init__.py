"""Skills: the learned model, its file format, learning it from demonstrations.

- :mod:`kflog.skill.model`: :class:`Skill` (DBN, goal features, progress axis) and its
  validated JSON file (``load_skill``, ``save_skill``);
- :mod:`kflog.skill.demos`: reading demonstration logs into arrays;
- :mod:`kflog.skill.learn`: fitting a skill to them (``kflog learn``) and its learn log.
"""

from kflog.skill.model import (
    MAX_JSON_DEPTH,
    MAX_SKILL_BYTES,
    Skill,
    demo_ref,
    load_skill,
    save_skill,
    sha256_file,
    skill_from_json,
    skill_from_model,
    skill_to_json,
    skill_to_model,
)

__all__ = [
    "MAX_JSON_DEPTH",
    "MAX_SKILL_BYTES",
    "Skill",
    "demo_ref",
    "load_skill",
    "save_skill",
    "sha256_file",
    "skill_from_json",
    "skill_from_model",
    "skill_to_json",
    "skill_to_model",
]
