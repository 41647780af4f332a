"""Messages produced while learning and repairing a skill (DBN, reward, policy search)."""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from schemas._types import Finite, KflogMessage, Matrix, NonNegInt, Pose, check_in_workspace

#: Tolerance on the sum of a probability vector.
PROB_TOL = 1e-6


def _check_prob(name: str, p: list[float]) -> None:
    if p and (min(p) < -PROB_TOL or abs(sum(p) - 1.0) > 1e-4):
        raise ValueError(f"{name} must be a probability vector summing to 1 (got sum {sum(p)!r})")


class SubgoalPair(BaseModel):
    """A sub-goal: the pair of action states (start -> end) being repaired."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    start_state: NonNegInt
    end_state: NonNegInt


class DBNStateEstimate(KflogMessage):
    """Belief over action and goal states and Viterbi states of one sequence."""

    schema_name = "kflog.DBNStateEstimate"

    source: str = Field("", description="what was decoded, e.g. 'demo 3' or 'episode 2 rollout 1'")
    keyframe_index: NonNegInt | None = None
    action_belief: list[Finite] = Field(default_factory=list, description="shape (l_A,)")
    goal_belief: list[Finite] = Field(default_factory=list, description="shape (l_G,)")
    viterbi_action: list[NonNegInt] = Field(default_factory=list, description="per keyframe")
    viterbi_goal: list[NonNegInt] = Field(default_factory=list, description="per keyframe")
    expected_goal: list[NonNegInt] = Field(default_factory=list, description="per keyframe")
    log_likelihood: Finite | None = None

    @model_validator(mode="after")
    def _probs(self) -> DBNStateEstimate:
        _check_prob("action_belief", self.action_belief)
        _check_prob("goal_belief", self.goal_belief)
        if len(self.viterbi_action) != len(self.viterbi_goal):
            raise ValueError(
                f"viterbi_action has {len(self.viterbi_action)} states but viterbi_goal has "
                f"{len(self.viterbi_goal)}"
            )
        return self


class StepReward(KflogMessage):
    """Dense reward at one 10 Hz step of an executed segment (docs/algorithms.md §4)."""

    schema_name = "kflog.StepReward"

    episode: NonNegInt
    rollout: NonNegInt
    step: NonNegInt
    reward: Finite
    goal_belief: list[Finite] = Field(default_factory=list, description="shape (l_G,)")


class Rollout(KflogMessage):
    """One rollout of policy search: the parameters tried and what they earned.

    Version 2 appended ``candidate_positions`` and ``candidate_scores``: the candidates
    BO-PI2 scored before choosing ``parameters`` (empty for PI2-ES-Cov, for BO-PI2's
    first rollout and in version-1 logs).
    """

    schema_name = "kflog.Rollout"
    schema_version = 2

    episode: NonNegInt
    rollout_index: NonNegInt
    subgoal: SubgoalPair
    updated_state: NonNegInt
    parameters: list[Finite] = Field(description="candidate pose theta, shape (7,)")
    commanded_poses: list[Pose] = Field(default_factory=list)
    return_value: Finite = Field(description="sum_t r_t of the rollout (docs/algorithms.md §4)")
    normalised_return: Finite | None = None
    gp_mean: Finite | None = None
    gp_std: Finite | None = None
    sampler: str
    is_mean_rollout: bool = False
    start_time_ns: NonNegInt = 0
    end_time_ns: NonNegInt = 0
    candidate_positions: Matrix | None = Field(
        None, description="BO-PI2's candidates, shape (n_candidates, 3), m, object frame"
    )
    candidate_scores: list[Finite] = Field(
        default_factory=list, description="UCB score of each candidate (GP return units)"
    )

    @field_validator("gp_std")
    @classmethod
    def _std_nonneg(cls, v: float | None) -> float | None:
        if v is not None and v < 0:
            raise ValueError(f"gp_std must be >= 0 (got {v!r})")
        return v

    @model_validator(mode="after")
    def _candidates(self) -> Rollout:
        for k, pose in enumerate(self.commanded_poses):
            check_in_workspace(pose.position, f"commanded pose {k} (object frame)")
        m, n = self.candidate_positions, len(self.candidate_scores)
        if m is None:
            if n:
                raise ValueError(
                    f"candidate_scores has {n} values but candidate_positions is None; "
                    "give the positions of the scored candidates too"
                )
            return self
        if m.cols != 3:
            raise ValueError(
                f"candidate_positions must have 3 columns (x, y, z) (got {m.rows}x{m.cols})"
            )
        if m.rows != n:
            raise ValueError(
                f"candidate_positions has {m.rows} rows but candidate_scores has {n} values; "
                "give one UCB score per candidate"
            )
        check_in_workspace(m.to_array(), "candidate positions (object frame)", points=True)
        return self


class PolicyUpdate(KflogMessage):
    """One PI2-ES-Cov update of an action state's search distribution (docs/algorithms.md §7)."""

    schema_name = "kflog.PolicyUpdate"

    episode: NonNegInt
    subgoal: SubgoalPair
    updated_state: NonNegInt
    old_mean: list[Finite]
    new_mean: list[Finite]
    old_covariance: Matrix
    new_covariance: Matrix
    weights: list[Finite]
    returns: list[Finite]
    rollout_indices: list[NonNegInt]
    h: Finite = 10.0
    covariance_floor: Finite = 0.0

    @model_validator(mode="after")
    def _shapes(self) -> PolicyUpdate:
        d = len(self.old_mean)
        if len(self.new_mean) != d:
            raise ValueError(f"new_mean has {len(self.new_mean)} values but old_mean has {d}")
        for name in ("old_covariance", "new_covariance"):
            m = getattr(self, name)
            if (m.rows, m.cols) != (d, d):
                raise ValueError(f"{name} must be {d}x{d} (got {m.rows}x{m.cols})")
        if not (len(self.weights) == len(self.returns) == len(self.rollout_indices)):
            raise ValueError(
                f"weights ({len(self.weights)}), returns ({len(self.returns)}) and "
                f"rollout_indices ({len(self.rollout_indices)}) must have the same length"
            )
        if self.weights and not math.isclose(sum(self.weights), 1.0, abs_tol=1e-6):
            raise ValueError(f"weights must sum to 1 (got {sum(self.weights)!r})")
        return self


class SubgoalFailure(KflogMessage):
    """A failed sub-goal found by the assessment of paper Alg. 1 (docs/algorithms.md §6).

    Version 2 appended ``observed_progress`` and ``progress_floor`` (docs/repair.md):
    a keyframe whose goal state is the expected one also fails when its progress is
    below the floor. Both are None without a progress axis and in version-1 logs.
    """

    schema_name = "kflog.SubgoalFailure"
    schema_version = 2

    episode: NonNegInt
    keyframe_index: NonNegInt
    subgoal: SubgoalPair
    expected_goal_state: NonNegInt
    observed_goal_state: NonNegInt
    observed_progress: Finite | None = Field(
        None, description="progress of the keyframe's goal features along the skill's axis"
    )
    progress_floor: Finite | None = Field(
        None, description="least progress the expected goal state needs"
    )

    @property
    def short_of_floor(self) -> bool:
        """True when the keyframe failed on the progress floor."""
        return (self.observed_progress is not None and self.progress_floor is not None
                and self.observed_progress < self.progress_floor)


class EpisodeSummary(KflogMessage):
    """End of one policy-search episode."""

    schema_name = "kflog.EpisodeSummary"

    episode: NonNegInt
    subgoal: SubgoalPair
    updated_state: NonNegInt
    mean_return: Finite = Field(description="return of the executed mean skill")
    best_rollout_return: Finite
    subgoal_success: bool
    skill_success: bool
    euclidean_displacement: Finite = Field(0.0, description="m, updated means vs initial")
    angular_displacement: Finite = Field(0.0, description="rad, updated means vs initial")


class ModelSnapshot(KflogMessage):
    """The whole skill (the skill-file JSON) after an update or a fit."""

    schema_name = "kflog.ModelSnapshot"

    after_episode: int = Field(-1, ge=-1, description="-1 before any update")
    skill_json: str


__all__ = [
    "DBNStateEstimate",
    "EpisodeSummary",
    "ModelSnapshot",
    "PolicyUpdate",
    "Rollout",
    "StepReward",
    "SubgoalFailure",
    "SubgoalPair",
]
