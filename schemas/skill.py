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
import re
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, JsonValue, model_validator

from schemas._types import Finite, Matrix, NonNegInt

#: Current version of the skill-file format (2 added ``final_goal_states`` and
#: ``flagged_demos``; version-1 files load unchanged).
SKILL_SCHEMA_VERSION = 2
#: Value of the ``format`` field of every skill file.
SKILL_FORMAT = "kflog.skill"
#: Tolerance on sums of probability vectors.
SUM_TOL = 1e-6
#: Bounds on what a skill file may hold, so that a file that loads is also cheap to use:
#: states per chain, goal features, descriptor length, action-mean positions (m, any
#: axis, object frame), goal-feature magnitudes, and every covariance eigenvalue
#: (diagonal variance). The robot's own workspace is checked when a skill is executed.
MAX_STATES = 256
MAX_GOAL_FEATURES = 64
MAX_ENCODER_DIM = 1 << 20
MAX_POSITION_M = 10.0
MAX_FEATURE = 1e6
COVAR_MIN = 1e-12
COVAR_MAX = 1e6
#: A task name: 1-100 characters, no path separator or control character, not starting
#: with "." (so it can never name a file or folder).
TASK_PATTERN = re.compile(r"[^/\\\x00-\x1f.][^/\\\x00-\x1f]{0,99}")


def _task_name(v: str) -> str:
    if not TASK_PATTERN.fullmatch(v):
        raise ValueError("a task name has 1-100 characters, no '/', '\\' or control "
                         "character, and does not start with '.'")
    return v


TaskName = Annotated[str, AfterValidator(_task_name)]


class Tensor(BaseModel):
    """A dense n-d array stored row-major: ``data`` has ``prod(shape)`` finite values."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    shape: list[NonNegInt] = Field(max_length=4)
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


class FlaggedDemo(BaseModel):
    """A demonstration that disagreed with the rest when the skill was learned.

    docs/algorithms.md §11: ``check`` is ``end_state`` (its end posterior puts less than
    half its mass on the final goal states) or ``likelihood`` (its log-likelihood per
    keyframe has a robust z-score below -3.5).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    path: str = Field(description="the demonstration as given to kflog learn")
    check: Literal["end_state", "likelihood"]
    score: Finite = Field(description="end-posterior mass on F, or the robust z-score")
    reason: str = Field("", description="one sentence for a person")
    dropped: bool = Field(description="left out of the fit (else kept, --keep-flagged)")


class EncoderSpec(BaseModel):
    """The point-cloud encoder: a registered name and the keyword arguments that build it."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1)
    config: dict[str, JsonValue] = Field(default_factory=dict)
    dim: int = Field(ge=1, le=MAX_ENCODER_DIM, description="descriptor length D")


class PCASpec(BaseModel):
    """The goal-feature PCA (``learners.features.GoalFeatureModel``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    n_components: int = Field(ge=1, le=MAX_GOAL_FEATURES)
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
        if min(self.explained_variance) <= 0 or max(self.explained_variance) > COVAR_MAX:
            raise ValueError(f"explained_variance must be in (0, {COVAR_MAX:g}]")
        if (self.mean and max(map(abs, self.mean)) > MAX_FEATURE) or (
                self.components.data and max(map(abs, self.components.data)) > MAX_FEATURE):
            raise ValueError(f"mean and components must be at most {MAX_FEATURE:g} in size")
        return self


def _check_stochastic(name: str, a: np.ndarray) -> None:
    if not a.size:
        return
    rows = np.abs(a.sum(axis=-1) - 1.0)
    if a.min() < 0 or rows.max() > SUM_TOL:
        bad = np.unravel_index(int(np.argmax(rows)), rows.shape)
        raise ValueError(f"{name} must be non-negative and sum to 1 along its last axis "
                         f"(row {list(map(int, bad))} sums to {float(a.sum(axis=-1)[bad]):.9g}, "
                         f"min value {float(a.min()):.3g})")


def _check_covariances(name: str, c: np.ndarray, covariance_type: str) -> None:
    if covariance_type == "diag":
        lo, hi = float(c.min()), float(c.max())
        if lo <= 0:
            raise ValueError(f"{name}: diagonal variances must be > 0 (got min {lo!r})")
    else:
        if not np.allclose(c, c.transpose(0, 2, 1), atol=1e-10):
            raise ValueError(f"{name}: covariance matrices must be symmetric")
        try:
            np.linalg.cholesky(c)
        except np.linalg.LinAlgError:
            raise ValueError(f"{name}: covariance matrices must be positive definite") from None
        eig = np.linalg.eigvalsh(c)
        lo, hi = float(eig.min()), float(eig.max())
        if lo <= 0:
            raise ValueError(f"{name}: covariance matrices must be positive definite "
                             f"(smallest eigenvalue {lo!r})")
    if lo < COVAR_MIN or hi > COVAR_MAX:
        raise ValueError(f"{name}: variances (eigenvalues) must lie in [{COVAR_MIN:g}, "
                         f"{COVAR_MAX:g}] (got {lo:.3g} to {hi:.3g})")


class GoalStateScore(BaseModel):
    """BIC of one candidate number of goal states (``n_goal_states="auto"``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    n_goal_states: int = Field(ge=1)
    bic: Finite


class DBNSpec(BaseModel):
    """Parameters of ``learners.dbn.KeyframeDBN`` (docs/algorithms.md §2)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    covariance_type: Literal["full", "diag"]
    reg_covar: Finite = Field(ge=0, le=1)
    pseudo_count: Finite = Field(gt=0, le=1e6)
    n_action_states: int = Field(ge=1, le=MAX_STATES)
    n_goal_states: int = Field(ge=1, le=MAX_STATES)
    n_goal_features: int = Field(ge=1, le=MAX_GOAL_FEATURES)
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
        if self.array("goal_occupancy").min() < 0:
            raise ValueError("goal_occupancy must be non-negative")
        means = self.array("means_action")
        far = np.abs(means[:, :3]).max()
        if far > MAX_POSITION_M:
            raise ValueError(f"means_action: positions must be within {MAX_POSITION_M:g} m of "
                             f"the object frame's origin on every axis (got {far:.6g} m)")
        qn = np.linalg.norm(means[:, 3:], axis=1)
        if qn.min() < 0.5 or qn.max() > 1.5:
            raise ValueError(f"means_action: quaternions (columns 3-6) must be near unit norm, "
                             f"in [0.5, 1.5] (got norms {qn.min():.6g} to {qn.max():.6g})")
        if np.abs(self.array("means_goal")).max() > MAX_FEATURE:
            raise ValueError(f"means_goal must be at most {MAX_FEATURE:g} in size")
        _check_covariances("covars_action", self.array("covars_action"), self.covariance_type)
        _check_covariances("covars_goal", self.array("covars_goal"), self.covariance_type)
        qr = float(np.sqrt(sum(min(abs(v), 1e100) ** 2 for v in self.quat_reference)))
        if not 0.5 <= qr <= 1.5:
            raise ValueError(f"quat_reference must be a quaternion of near unit norm, in "
                             f"[0.5, 1.5] (got norm {qr:.6g})")
        return self


class SkillFile(BaseModel):
    """A learned skill, as written by ``kflog.skill.save_skill``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    format: Literal["kflog.skill"] = SKILL_FORMAT
    schema_version: int = Field(SKILL_SCHEMA_VERSION, ge=1, le=SKILL_SCHEMA_VERSION, strict=True)
    software_version: str
    created_utc: str = Field("", description="ISO 8601 time the file was written")
    task: TaskName
    demos: list[DemoRef] = Field(min_length=1)
    encoder: EncoderSpec
    goal_features: PCASpec
    dbn: DBNSpec
    generation_seed: NonNegInt = Field(0, description="seed of the trajectory generation")
    after_episode: int = Field(-1, ge=-1, description="policy-search episode; -1: as learned")
    notes: str = ""
    final_goal_states: list[NonNegInt] | None = Field(
        None, description="goal states F rewarded and ended in (§11); None: files before "
        "version 2, F from the terminal counts")
    flagged_demos: list[FlaggedDemo] = Field(default_factory=list,
                                             description="demonstrations flagged (§11)")

    @model_validator(mode="after")
    def _consistent(self) -> SkillFile:
        if self.final_goal_states is not None:
            bad = [g for g in self.final_goal_states if g >= self.dbn.n_goal_states]
            if not self.final_goal_states or bad:
                raise ValueError(
                    f"final_goal_states must be a non-empty list of goal states below "
                    f"n_goal_states={self.dbn.n_goal_states} (got {self.final_goal_states})")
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
    "COVAR_MAX",
    "COVAR_MIN",
    "MAX_ENCODER_DIM",
    "MAX_GOAL_FEATURES",
    "MAX_POSITION_M",
    "MAX_STATES",
    "SKILL_FORMAT",
    "SKILL_SCHEMA_VERSION",
    "DBNSpec",
    "DemoRef",
    "EncoderSpec",
    "FlaggedDemo",
    "GoalStateScore",
    "PCASpec",
    "SkillFile",
    "Tensor",
    "dump_json",
]
