"""Save and load learned skills as versioned JSON (``schemas.skill.SkillFile``). No pickle.

A loaded file is validated field by field; any problem raises ``InputError`` naming
the file, the field and the offending value, so a skill file from someone else can
only ever be data.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pydantic

from kflog import __version__
from kflog.errors import InputError, describe_validation_error
from learners.dbn import KeyframeDBN, Trajectory
from learners.features import GoalFeatureModel, PointCloudEncoder, make_encoder
from learners.progress import ProgressAxis, fit_progress_axis
from schemas import Matrix
from schemas.skill import (
    SKILL_FORMAT,
    SKILL_SCHEMA_VERSION,
    DBNSpec,
    DemoRef,
    EncoderSpec,
    GoalStateScore,
    PCASpec,
    SkillFile,
    Tensor,
    dump_json,
)

_TENSOR_FIELDS = ("transmat_action", "transmat_goal", "terminal", "means_action",
                  "covars_action", "means_goal", "covars_goal", "goal_occupancy")


@dataclass
class Skill:
    """A learned skill in memory: the models plus where they came from.

    Attributes
    ----------
    task : str
    dbn : fitted KeyframeDBN
    goal_model : fitted GoalFeatureModel
    encoder : PointCloudEncoder
    demos : list of DemoRef
    generation_seed : int, seed of ``dbn.generate_trajectory``
    after_episode : int, policy-search episode the parameters are from (-1: as learned)
    software_version, created_utc, notes : str
    """

    task: str
    dbn: KeyframeDBN
    goal_model: GoalFeatureModel
    encoder: PointCloudEncoder
    demos: list[DemoRef]
    generation_seed: int = 0
    after_episode: int = -1
    software_version: str = __version__
    created_utc: str = ""
    notes: str = field(default="")

    def goal_features(self, cloud: np.ndarray) -> np.ndarray:
        """Goal features y of one object cloud (N, 3) in the object frame, shape (k,)."""
        return self.goal_model.transform(self.encoder.encode(cloud))

    def trajectory(self) -> Trajectory:
        """The skill's keyframe trajectory (deterministic for ``generation_seed``)."""
        return self.dbn.generate_trajectory(random_state=self.generation_seed)

    def progress_axis(self) -> ProgressAxis | None:
        """Progress from the trajectory's first to its last expected goal state.

        See :mod:`learners.progress`; None when both are the same goal state.
        """
        goals = self.trajectory().goal_states
        return fit_progress_axis(self.dbn.means_goal_, self.dbn.covars_goal_,
                                 int(goals[0]), int(goals[-1]))


def sha256_file(path: str | Path) -> str:
    """Hex sha256 digest of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def demo_ref(path: str | Path, n_keyframes: int) -> DemoRef:
    """Reference to a demonstration log: its path as given, its sha256 and keyframe count."""
    return DemoRef(file=str(path), sha256=sha256_file(path), n_keyframes=n_keyframes)


def _dbn_spec(dbn: KeyframeDBN) -> DBNSpec:
    p = dbn.get_params_arrays()
    ll = p["log_likelihood"]
    return DBNSpec(
        covariance_type=p["covariance_type"],
        reg_covar=p["reg_covar"],
        pseudo_count=p["pseudo_count"],
        n_action_states=dbn.n_action_states_,
        n_goal_states=dbn.n_goal_states_,
        n_goal_features=dbn.means_goal_.shape[1],
        startprob_action=p["startprob_action_"].tolist(),
        startprob_goal=p["startprob_goal_"].tolist(),
        quat_reference=p["quat_reference_"].tolist(),
        log_likelihood=None if not np.isfinite(ll) else ll,
        goal_state_scores=[GoalStateScore(n_goal_states=g, bic=b)
                           for g, b in sorted(getattr(dbn, "bic_", {}).items())],
        **{name: Tensor.from_array(p[name + "_"]) for name in _TENSOR_FIELDS},
    )


def skill_to_model(skill: Skill) -> SkillFile:
    """The validated file model of a skill."""
    pca = skill.goal_model.get_params_arrays()
    return SkillFile(
        format=SKILL_FORMAT,
        schema_version=SKILL_SCHEMA_VERSION,
        software_version=skill.software_version,
        created_utc=skill.created_utc or datetime.now(UTC).isoformat(timespec="seconds"),
        task=skill.task,
        demos=list(skill.demos),
        encoder=EncoderSpec(name=skill.encoder.name, config=skill.encoder.get_config(),
                            dim=skill.encoder.dim),
        goal_features=PCASpec(
            n_components=pca["n_components"], whiten=pca["whiten"], mean=pca["mean"].tolist(),
            components=Matrix.from_array(pca["components"]),
            explained_variance=pca["explained_variance"].tolist(),
        ),
        dbn=_dbn_spec(skill.dbn),
        generation_seed=skill.generation_seed,
        after_episode=skill.after_episode,
        notes=skill.notes,
    )


def skill_from_model(model: SkillFile) -> Skill:
    """Rebuild the in-memory skill from a validated file model.

    Raises
    ------
    ValueError
        If the encoder is not registered or does not produce ``encoder.dim`` values.
    """
    d = model.dbn
    params: dict = {name + "_": d.array(name) for name in (*_TENSOR_FIELDS, "startprob_action",
                                                          "startprob_goal", "quat_reference")}
    params.update(covariance_type=d.covariance_type, reg_covar=d.reg_covar,
                  pseudo_count=d.pseudo_count,
                  log_likelihood=np.nan if d.log_likelihood is None else d.log_likelihood)
    dbn = KeyframeDBN.from_arrays(params)
    dbn.bic_ = {s.n_goal_states: s.bic for s in d.goal_state_scores}
    g = model.goal_features
    goal_model = GoalFeatureModel.from_arrays({
        "n_components": g.n_components, "whiten": g.whiten, "mean": g.mean,
        "components": g.components.to_array(), "explained_variance": g.explained_variance,
    })
    encoder = make_encoder(model.encoder.name, dict(model.encoder.config))
    if encoder.dim != model.encoder.dim:
        raise ValueError(
            f"encoder {model.encoder.name!r} with this config gives {encoder.dim} values, "
            f"but the skill was learned with {model.encoder.dim}"
        )
    return Skill(task=model.task, dbn=dbn, goal_model=goal_model, encoder=encoder,
                 demos=list(model.demos), generation_seed=model.generation_seed,
                 after_episode=model.after_episode, software_version=model.software_version,
                 created_utc=model.created_utc, notes=model.notes)


def skill_to_json(skill: Skill) -> str:
    """JSON text of a skill (also the payload of ``ModelSnapshot.skill_json``)."""
    return dump_json(skill_to_model(skill))


def skill_from_json(text: str, source: str = "<string>") -> Skill:
    """Parse and validate skill JSON; ``source`` names it in errors.

    Raises
    ------
    InputError
        Naming ``source``, the field and the value.
    """
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"{source}: not valid JSON (line {e.lineno}, column {e.colno}: "
                         f"{e.msg})") from None
    if not isinstance(raw, dict) or raw.get("format") != SKILL_FORMAT:
        got = raw.get("format") if isinstance(raw, dict) else type(raw).__name__
        raise InputError(f"{source}: field format: not a kflog skill file "
                         f"(expected {SKILL_FORMAT!r}, got {got!r})")
    version = raw.get("schema_version")
    if isinstance(version, int) and version > SKILL_SCHEMA_VERSION:
        raise InputError(f"{source}: field schema_version: {version} is newer than this kflog "
                         f"supports ({SKILL_SCHEMA_VERSION}); upgrade kflog")
    try:
        model = SkillFile.model_validate(raw)
    except pydantic.ValidationError as e:
        raise InputError(describe_validation_error(e, source)) from None
    try:
        return skill_from_model(model)
    except ValueError as e:
        raise InputError(f"{source}: {e}") from None


def save_skill(path: str | Path, skill: Skill) -> None:
    """Write a skill file atomically (temporary file, then rename)."""
    path = Path(path)
    text = skill_to_json(skill)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent or ".")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_skill(path: str | Path) -> Skill:
    """Read and validate a skill file.

    Raises
    ------
    InputError
        If the file is missing, not JSON, or any field is invalid (file, field, value).
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as e:
        raise InputError(f"{path}: cannot read skill file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text (UTF-8 JSON) file") from None
    return skill_from_json(text, source=str(path))


__all__ = [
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
