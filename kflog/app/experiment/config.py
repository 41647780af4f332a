"""What a sweep runs: the suite, tasks, seeds, methods and their settings."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

Suite = Literal["expert", "naive"]
Backend = Literal["local", "ray"]

ALL_TASKS: tuple[str, ...] = ("close-box-1", "close-box-2", "open-box-2", "open-drawer")
METHODS: tuple[str, ...] = ("bo-pi2", "pi2-es-cov")


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings of one sweep (ALGORITHMS.md §6).

    Attributes
    ----------
    suite : {"expert", "naive"}
        Teacher of the demonstrations. The expert suite perturbs a successful skill by
        the paper's offsets; the naive suite keeps the cases whose learned skill fails.
    tasks : tuple of str
        Tasks to run.
    seeds : tuple of int
        Experiment seeds; each (task, seed) is one case, shared by both methods.
    methods : tuple of str
        Policy-search methods, run on the same cases.
    n_demos : int
        Demonstrations recorded per case (the paper used 6).
    camera_width, camera_height : int
        Simulated depth-camera resolution (low: the goal features do not need more).
    max_episodes : int
        Episode budget per sub-goal.
    redo_failed_demos : int
        Repeat a demonstration that fails the physical test up to this many times
        (:func:`kflog.record.record_demonstrations`); 0 keeps every demonstration.
    """

    suite: Suite = "expert"
    tasks: tuple[str, ...] = ALL_TASKS
    seeds: tuple[int, ...] = tuple(range(10))
    methods: tuple[str, ...] = METHODS
    n_demos: int = 6
    camera_width: int = 80
    camera_height: int = 60
    max_episodes: int = 8
    redo_failed_demos: int = 0
    extra: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> str:
        """Serialise (for the results directory, so a resumed sweep can check it)."""
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> ExperimentConfig:
        """Inverse of :meth:`to_json`."""
        d = json.loads(text)
        for k in ("tasks", "seeds", "methods"):
            d[k] = tuple(d[k])
        return cls(**d)


@dataclass(frozen=True)
class Case:
    """One (suite, task, seed): demonstrations, a learned skill, then every method."""

    suite: Suite
    task: str
    seed: int

    @property
    def name(self) -> str:
        """Directory name of the case, e.g. ``close-box-1/s003``."""
        return f"{self.task}/s{self.seed:03d}"

    def directory(self, out: Path) -> Path:
        """Where the case's files live below the results directory ``out``."""
        return out / "runs" / self.suite / self.task / f"s{self.seed:03d}"
