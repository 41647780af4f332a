"""What a repair log needs so that every execution in it can be re-executed.

``RepairSetup`` (once, at the start of an improve log) holds what the repair was given:
the skill as learned, the perturbation, the method and its resolved settings, the
rules, the reset mode, the seed and the robot's timing. ``RobotExecution`` (one per
execution, mean skill and rollouts alike) holds how the robot got to its start state
(the reset's seed, or the snapshot of which mean execution) and what it commanded, in
which chunks. ``kflog replay LOG --in-sim --all`` reads only these to reproduce a run.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas._types import Finite, KflogMessage, Matrix, NonNegInt


class Setting(BaseModel):
    """One named number (a method setting)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    value: Finite


class KeyframeOffset(BaseModel):
    """A perturbation: the offset (m, object frame) added to keyframe ``keyframe_index``'s
    action-state mean (0-based)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    keyframe_index: NonNegInt
    offset: list[Finite] = Field(description="dx, dy, dz (m), shape (3,)")

    @model_validator(mode="after")
    def _three(self) -> KeyframeOffset:
        if len(self.offset) != 3:
            raise ValueError(f"offset must have 3 values (dx, dy, dz) (got {len(self.offset)})")
        return self


class RepairSetup(KflogMessage):
    """What a repair was given, resolved: enough to rebuild its executor and reward."""

    schema_name = "kflog.RepairSetup"

    method: str
    sampler: str = Field(description="the sampler's name, e.g. 'bo-pi2'")
    settings: list[Setting] = Field(default_factory=list,
                                    description="the method's settings after overrides")
    rules: str
    reset: str = Field(description="'snapshot' or 'replay'")
    seed: NonNegInt
    rollouts_per_episode: NonNegInt
    max_episodes: NonNegInt
    perturbations: list[KeyframeOffset] = Field(default_factory=list)
    skill_json: str = Field(description="the skill as given, before the perturbation")
    samples_per_keyframe: Finite = Field(description="the reward's timing law (§4)")
    linear_speed: Finite = Field(description="robot timing, m/s")
    min_segment_s: Finite
    dwell_s: Finite
    sample_hz: Finite
    camera: str = Field("", description="the simulated camera's settings as JSON ('' on "
                                        "another robot)")


class RobotExecution(KflogMessage):
    """One execution of a repair on the robot: how it started and what it commanded.

    ``episode`` and ``rollout_index`` number it as the Rollout message and the
    StepRewards do (the mean execution of episode E has rollout_index K). A mean
    execution starts from the scene's reset with ``reset_seed`` and commands one pose per
    keyframe. A rollout starts at keyframe ``window_start`` of the mean execution of
    episode ``start_episode``: restored from the snapshot saved there (``reset_seed``
    None), or, after a reset with ``reset_seed``, by re-executing that mean's keyframes
    0..window_start; ``window_start`` -1 starts from the reset itself.
    """

    schema_name = "kflog.RobotExecution"

    episode: NonNegInt
    rollout_index: NonNegInt
    is_mean: bool
    reset_seed: NonNegInt | None = None
    start_episode: NonNegInt | None = Field(
        None, description="episode of the mean execution a rollout starts from")
    window_start: int = Field(-1, ge=-1)
    window_end: int = Field(-1, ge=-1)
    commanded: Matrix = Field(description="the poses sent to the robot, exactly, (K, 7)")
    chunk_sizes: list[NonNegInt] = Field(default_factory=list,
                                         description="poses per motion, in order")
    means: Matrix | None = Field(None, description="action means that ran, (l_A, 7)")
    start_time_ns: NonNegInt = 0
    end_time_ns: NonNegInt = 0
    normalised_return: Finite
    task_success: bool | None = Field(None, description="physical test (simulation only)")
    progress: Finite | None = Field(None, description="true task progress (simulation only)")

    @model_validator(mode="after")
    def _chunks(self) -> RobotExecution:
        if self.commanded.cols != 7:
            raise ValueError(f"commanded must have 7 columns (got {self.commanded.cols})")
        if sum(self.chunk_sizes) != self.commanded.rows:
            raise ValueError(f"chunk_sizes sum to {sum(self.chunk_sizes)} but there are "
                             f"{self.commanded.rows} commanded poses")
        return self
