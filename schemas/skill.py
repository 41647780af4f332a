"""The skill file: a learned skill as versioned JSON (no pickle, validated on load).

A skill file holds everything needed to run and repair a skill: the task, the
demonstrations it was learned from (file names and sha256), the point-cloud encoder
(name + config), the goal-feature PCA, and the DBN's parameters. Shapes and
probability constraints are checked here, so a file that loads is usable.

Versioning: ``schema_version`` is an integer bumped on any change to this model;
fields are only ever added with defaults, and a loader refuses files newer than
``SKILL_SCHEMA_VERSION``.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, JsonValue, model_validator

from schemas._types import Finite, Matrix, NonNegInt

#: Current version of the skill-file format.
SKILL_SCHEMA_VERSION = 1
#: Value of the ``format`` field of every skill file.
SKILL_FORMAT = "kflog.skill"
#: Tolerance on sums of probability vectors.
SUM_TOL = 1e-6


class Tensor(BaseModel):
    """A dense n-d array stored row-major: ``data`` has ``prod(shape)`` finite values."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    shape: list[NonNegInt]
    data: list[Finite]

    @model_validator(mode="after")
    def _check_size(self) -> Tensor:
        n = math.prod(self.shape)
        if len(self.data) != n:
            raise ValueError(f"data must have prod(shape) = {n} values (got {len(self.data)})")
        return self

    def to_array(self) -> np.ndarray:
        """Return an array of shape ``shape``."""
        return np.asarray(self.data, dtype=float).reshape(self.shape)

    @classmethod
    def from_array(cls, a: np.ndarray) -> Tensor:
        """Build from an array of any shape."""
        a = np.asarray(a, dtype=float)
        return cls(shape=list(a.shape), data=a.reshape(-1).tolist())


class DemoRef(BaseModel):
    """One demonstration the skill was learned from."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    file: str = Field(description="path of the demonstration log as given to kflog learn")
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$", description="hex digest of the file")
    n_keyframes: int = Field(ge=2)


class EncoderSpec(BaseModel):
    """The point-cloud encoder: a registered name and the keyword arguments that build it."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1)
    config: dict[str, JsonValue] = Field(default_factory=dict)
    dim: int = Field(ge=1, description="descriptor length D")


class PCASpec(BaseModel):
    """The goal-feature PCA (``learners.features.GoalFeatureModel``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    n_components: int = Field(ge=1)
    whiten: bool
    mean: list[Finite] = Field(description="shape (D,)")
    components: Matrix = Field(description="shape (k, D)")
    explained_variance: list[Finite] = Field(description="shape (k,), > 0")

    @model_validator(mode="after")
    def _shapes(self) -> PCASpec:
        k, d = len(self.explained_variance), len(self.mean)
        if (self.components.rows, self.components.cols) != (k, d):
            raise ValueError(
                f"components must be {k}x{d} (got {self.components.rows}x{self.components.cols})"
            )
        if k < 1 or k > self.n_components:
            raise ValueError(f"need 1 <= k <= n_components={self.n_components} (got k={k})")
        if min(self.explained_variance) <= 0:
            raise ValueError("explained_variance must be > 0")
        return self


def _check_stochastic(name: str, a: np.ndarray) -> None:
    if a.size and (a.min() < 0 or np.abs(a.sum(axis=-1) - 1.0).max() > SUM_TOL):
        raise ValueError(f"{name} must be non-negative and sum to 1 along its last axis")


def _check_covariances(name: str, c: np.ndarray, covariance_type: str) -> None:
    if covariance_type == "diag":
        if c.min() <= 0:
            raise ValueError(f"{name}: diagonal variances must be > 0 (got min {c.min()!r})")
        return
    if not np.allclose(c, c.transpose(0, 2, 1), atol=1e-10):
        raise ValueError(f"{name}: covariance matrices must be symmetric")
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name}: covariance matrices must be positive definite") from None


class GoalStateScore(BaseModel):
    """BIC of one candidate number of goal states (``n_goal_states="auto"``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    n_goal_states: int = Field(ge=1)
    bic: Finite


class DBNSpec(BaseModel):
    """Parameters of ``learners.dbn.KeyframeDBN`` (docs/algorithms.md §2)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    covariance_type: Literal["full", "diag"]
    reg_covar: Finite = Field(ge=0)
    pseudo_count: Finite = Field(gt=0)
    n_action_states: int = Field(ge=1)
    n_goal_states: int = Field(ge=1)
    n_goal_features: int = Field(ge=1)
    startprob_action: list[Finite]
    startprob_goal: list[Finite]
    transmat_action: Tensor = Field(description="shape (l_A, l_G, l_A)")
    transmat_goal: Tensor = Field(description="shape (l_A, l_G, l_G)")
    terminal: Tensor = Field(description="shape (l_A, l_G), in [0, 1]")
    means_action: Tensor = Field(description="shape (l_A, 7)")
    covars_action: Tensor = Field(description="shape (l_A, 7, 7) or (l_A, 7)")
    means_goal: Tensor = Field(description="shape (l_G, d)")
    covars_goal: Tensor = Field(description="shape (l_G, d, d) or (l_G, d)")
    goal_occupancy: Tensor = Field(description="shape (l_A, l_G), posterior occupancy")
    quat_reference: list[Finite] = Field(min_length=4, max_length=4)
    log_likelihood: Finite | None = None
    goal_state_scores: list[GoalStateScore] = Field(default_factory=list)

    def expected_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shape each array field must have."""
        a, g, d = self.n_action_states, self.n_goal_states, self.n_goal_features
        full = self.covariance_type == "full"
        return {
            "startprob_action": (a,), "startprob_goal": (g,),
            "transmat_action": (a, g, a), "transmat_goal": (a, g, g), "terminal": (a, g),
            "means_action": (a, 7), "covars_action": (a, 7, 7) if full else (a, 7),
            "means_goal": (g, d), "covars_goal": (g, d, d) if full else (g, d),
            "goal_occupancy": (a, g),
        }

    def array(self, name: str) -> np.ndarray:
        """The field ``name`` as a numpy array."""
        v = getattr(self, name)
        return v.to_array() if isinstance(v, Tensor) else np.asarray(v, dtype=float)

    @model_validator(mode="after")
    def _consistent(self) -> DBNSpec:
        for name, shape in self.expected_shapes().items():
            got = self.array(name).shape
            if got != shape:
                raise ValueError(f"{name} must have shape {shape} (got {got})")
        for name in ("startprob_action", "startprob_goal", "transmat_action", "transmat_goal"):
            _check_stochastic(name, self.array(name))
        term = self.array("terminal")
        if term.min() < 0 or term.max() > 1:
            raise ValueError("terminal probabilities must be in [0, 1]")
        _check_covariances("covars_action", self.array("covars_action"), self.covariance_type)
        _check_covariances("covars_goal", self.array("covars_goal"), self.covariance_type)
        if np.linalg.norm(self.quat_reference) < 1e-6:
            raise ValueError("quat_reference must be a non-zero quaternion")
        return self


class SkillFile(BaseModel):
    """A learned skill, as written by ``kflog.skill.save_skill``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    format: Literal["kflog.skill"] = SKILL_FORMAT
    schema_version: int = Field(SKILL_SCHEMA_VERSION, ge=1, le=SKILL_SCHEMA_VERSION)
    software_version: str
    created_utc: str = Field("", description="ISO 8601 time the file was written")
    task: str = Field(min_length=1)
    demos: list[DemoRef] = Field(min_length=1)
    encoder: EncoderSpec
    goal_features: PCASpec
    dbn: DBNSpec
    generation_seed: NonNegInt = Field(0, description="seed of the trajectory generation")
    after_episode: int = Field(-1, ge=-1, description="policy-search episode; -1: as learned")
    notes: str = ""

    @model_validator(mode="after")
    def _consistent(self) -> SkillFile:
        k = len(self.goal_features.explained_variance)
        if self.dbn.n_goal_features != k:
            raise ValueError(
                f"dbn.n_goal_features ({self.dbn.n_goal_features}) must equal the number of "
                f"PCA components ({k})"
            )
        if len(self.goal_features.mean) != self.encoder.dim:
            raise ValueError(
                f"goal_features.mean has {len(self.goal_features.mean)} values but the "
                f"encoder's descriptor has {self.encoder.dim}"
            )
        return self


def dump_json(model: BaseModel) -> str:
    """Serialise a skill-file model as indented JSON text."""
    return model.model_dump_json(indent=1)


__all__: list[Any] = [
    "SKILL_FORMAT",
    "SKILL_SCHEMA_VERSION",
    "DBNSpec",
    "DemoRef",
    "EncoderSpec",
    "GoalStateScore",
    "PCASpec",
    "SkillFile",
    "Tensor",
    "dump_json",
]
