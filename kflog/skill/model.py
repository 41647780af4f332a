"""Save and load learned skills as versioned JSON (``schemas.skill.SkillFile``). No pickle.

A loaded file is validated field by field; any problem raises ``InputError`` naming
the file, the field and the offending value, so a skill file from someone else can
only ever be data.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pydantic

from kflog import __version__
from kflog import _json as strict_json
from kflog._files import write_text
from kflog.errors import InputError, describe_validation_error
from learners.dbn import KeyframeDBN, Trajectory, full_covars
from learners.features import GoalFeatureModel, PointCloudEncoder, make_encoder
from learners.progress import ProgressAxis, axis_states, fit_progress_axis
from schemas import Matrix
from schemas.skill import (
    SKILL_FORMAT,
    SKILL_SCHEMA_VERSION,
    DBNSpec,
    DemoRef,
    EncoderSpec,
    FlaggedDemo,
    GoalStateScore,
    PCASpec,
    SkillFile,
    Tensor,
    dump_json,
)

#: Largest skill file (bytes) and deepest JSON nesting a skill file may have (a valid one
#: is 5 deep); larger or deeper input is refused before it is parsed or validated.
MAX_SKILL_BYTES = 64 << 20
MAX_JSON_DEPTH = 32
_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"')
_OPEN, _CLOSE = np.frombuffer(b"[{", dtype=np.uint8), np.frombuffer(b"]}", dtype=np.uint8)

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
    final_goal_states : tuple of int or None
        Goal states F the reward pays for and the trajectory ends in
        (docs/algorithms.md §11); None for skill files before version 2.
    flagged_demos : list of FlaggedDemo
        Demonstrations flagged when the skill was learned (§11).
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
    final_goal_states: tuple[int, ...] | None = None
    flagged_demos: list[FlaggedDemo] = field(default_factory=list)

    def goal_features(self, cloud: np.ndarray) -> np.ndarray:
        """Goal features y of one object cloud (N, 3) in the object frame, shape (k,)."""
        return self.goal_model.transform(self.encoder.encode(cloud))

    def trajectory(self) -> Trajectory:
        """The skill's keyframe trajectory (deterministic for ``generation_seed``).

        It ends in a final goal state when the skill has them (docs/algorithms.md §11).
        """
        final = None if self.final_goal_states is None else np.array(self.final_goal_states)
        return self.dbn.generate_trajectory(random_state=self.generation_seed,
                                            final_states=final)

    def action_covariances(self) -> np.ndarray:
        """The action states' emission covariances, array of shape (l_A, 7, 7).

        Full matrices whatever the DBN's ``covariance_type``; ``--rules paper`` draws a
        state's first rollouts from them (docs/algorithms.md §9.4).
        """
        return full_covars(self.dbn.covars_action_, self.dbn.covariance_type)

    def progress_axis(self) -> ProgressAxis | None:
        """Progress from the trajectory's first to its last expected goal state.

        See :mod:`learners.progress`; None when both are the same goal state.
        """
        final = None if self.final_goal_states is None else np.array(self.final_goal_states)
        start, end = axis_states(self.trajectory().goal_states, final)  # §5, §11
        return fit_progress_axis(self.dbn.means_goal_, self.dbn.covars_goal_, start, end)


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
        final_goal_states=(None if skill.final_goal_states is None
                           else [int(g) for g in skill.final_goal_states]),
        flagged_demos=list(skill.flagged_demos),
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
    try:
        encoder = make_encoder(model.encoder.name, dict(model.encoder.config))
    except (TypeError, ValueError) as e:
        raise ValueError(f"field encoder.config: {e}") from None
    if encoder.dim != model.encoder.dim:
        raise ValueError(
            f"encoder {model.encoder.name!r} with this config gives {encoder.dim} values, "
            f"but the skill was learned with {model.encoder.dim}"
        )
    return Skill(task=model.task, dbn=dbn, goal_model=goal_model, encoder=encoder,
                 demos=list(model.demos), generation_seed=model.generation_seed,
                 after_episode=model.after_episode, software_version=model.software_version,
                 created_utc=model.created_utc, notes=model.notes,
                 final_goal_states=(None if model.final_goal_states is None
                                    else tuple(model.final_goal_states)),
                 flagged_demos=list(model.flagged_demos))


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
    if len(text) > MAX_SKILL_BYTES:
        raise InputError(f"{source}: {len(text)} characters, more than a skill file may have "
                         f"({MAX_SKILL_BYTES})")
    deep = _too_deep(text)
    if deep is not None:
        raise InputError(f"{source}: JSON nested more than {MAX_JSON_DEPTH} levels deep (at "
                         f"character {deep}); not a kflog skill file")
    raw = strict_json.loads(text, source)  # duplicate keys and huge integers refused
    if not isinstance(raw, dict) or raw.get("format") != SKILL_FORMAT:
        got = raw.get("format") if isinstance(raw, dict) else type(raw).__name__
        raise InputError(f"{source}: field format: not a kflog skill file "
                         f"(expected {SKILL_FORMAT!r}, got {got!r})")
    if "schema_version" not in raw:
        raise InputError(f"{source}: field schema_version: missing (every kflog skill file "
                         f"has one; this kflog reads 1 to {SKILL_SCHEMA_VERSION})")
    version = raw.get("schema_version")
    if type(version) is int and version > SKILL_SCHEMA_VERSION:
        raise InputError(f"{source}: field schema_version: {version} is newer than this kflog "
                         f"supports ({SKILL_SCHEMA_VERSION}); upgrade kflog")
    try:  # strict: "1" is not 1, true is not 1, "0.5" is not a number
        model = SkillFile.model_validate(raw, strict=True)
    except pydantic.ValidationError as e:
        raise InputError(describe_validation_error(e, source)) from None
    try:
        return skill_from_model(model)
    except (ValueError, np.linalg.LinAlgError) as e:
        raise InputError(f"{source}: {e}") from None


def _too_deep(text: str) -> int | None:
    """Offset (in ``text`` without its strings) of the first bracket nested deeper than
    ``MAX_JSON_DEPTH``, else None. Brackets inside strings do not count; no recursion."""
    bare = _JSON_STRING.sub('""', text).encode("utf-8", "replace")
    b = np.frombuffer(bare, dtype=np.uint8)
    step = np.isin(b, _OPEN).astype(np.int32) - np.isin(b, _CLOSE).astype(np.int32)
    depth = np.cumsum(step)
    over = np.flatnonzero(depth > MAX_JSON_DEPTH)
    return int(over[0]) if over.size else None


def save_skill(path: str | Path, skill: Skill, *, overwrite: bool = False) -> None:
    """Write a skill file atomically (temporary file, then rename), mode 0666 - umask.

    Raises
    ------
    InputError
        If ``path`` exists and ``overwrite`` is false, or it cannot be written.
    """
    write_text(path, skill_to_json(skill), overwrite=overwrite, what="skill file")


def load_skill(path: str | Path) -> Skill:
    """Read and validate a skill file.

    Raises
    ------
    InputError
        If the file is missing, not JSON, or any field is invalid (file, field, value); a
        log, a bag or a folder passed instead is named as such, with what to pass.
    """
    from kflog._kinds import not_a_skill_file

    why = not_a_skill_file(path)
    if why is not None:
        raise InputError(why)
    try:
        size = Path(path).stat().st_size
        if size > MAX_SKILL_BYTES:
            raise InputError(f"{path}: {size} bytes, more than a skill file may have "
                             f"({MAX_SKILL_BYTES})")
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
