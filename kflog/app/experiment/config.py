"""What a sweep runs: the suite, tasks, seeds, methods and their settings."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

from kflog.constants import (
    CAMERA_HEIGHT,
    CAMERA_NOISE_STD,
    CAMERA_WIDTH,
    N_DEMOS,
    RESET_MODES,
    SWEEP_JOBS,
    SWEEP_SEEDS,
    TASK_NAMES,
)
from kflog.constants import PERTURBATION_PROTOCOLS as PROTOCOLS
from learners.policy_search.defaults import RULE_NAMES

Suite = Literal["expert", "naive"]
Backend = Literal["local", "ray"]

ALL_TASKS: tuple[str, ...] = TASK_NAMES
#: The methods of a sweep by default: the paper's two.
METHODS: tuple[str, ...] = ("bo-pi2", "pi2-es-cov")
#: Every method preset (``learners.policy_search.METHODS``), written out so that ``kflog
#: --help`` need not import the learners (a test checks them).
ALL_METHODS: tuple[str, ...] = ("bo-pi2", "pi2-es-cov", "cma-es", "random")
#: Seeds of a sweep by default (0 .. N_SEEDS - 1).
N_SEEDS = SWEEP_SEEDS
#: Parallel worker processes of a sweep by default.
JOBS = SWEEP_JOBS
#: The repair loop's rule presets (``learners.policy_search.RULES``), the default first;
#: written out so that ``kflog --help`` need not import the learners (a test checks them).
RULE_PRESETS: tuple[str, ...] = RULE_NAMES
#: How skills are executed (docs/algorithms.md §10.1): 3 = as 2, and replay resets draw
#: their seeds from the run's seed, episode and rollout (logged, so a replay reproduces
#: them); 2 = one keyframe per chunk for the skill check as for the repair (the shared
#: executor); 1 = the check sent the whole trajectory as one call. Configs saved before
#: the field existed are version 1, so a sweep started then is not resumed with another.
EXECUTION_VERSION = 3
#: Fields of configs saved by earlier versions, read and ignored (``extra``: never used).
_RETIRED_FIELDS = ("extra",)


def _search_max_episodes() -> int:
    """``SearchConfig``'s episode budget (imported here: ``kflog --help`` stays fast)."""
    from learners.policy_search import SearchConfig

    return int(SearchConfig.max_episodes)


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings of one sweep (docs/algorithms.md §10.6).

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
        Policy-search methods (keys of :data:`ALL_METHODS`), run on the same cases in
        this order; default the paper's two (``--methods``).
    n_demos : int
        Demonstrations recorded per case (default ``kflog.constants.N_DEMOS``, the
        paper's 6).
    camera_width, camera_height : int
        Simulated depth-camera resolution (default ``kflog.constants.CAMERA_WIDTH`` x
        ``CAMERA_HEIGHT``; low: the goal features do not need more).
    max_episodes : int
        Episode budget per sub-goal (default ``learners.policy_search.SearchConfig``'s;
        the saved config holds the number used).
    redo_failed_demos : int
        Repeat a demonstration that fails the physical test up to this many times
        (:func:`kflog.record.record_demonstrations`); 0 keeps every demonstration.
    rules : {"kflog", "paper", "lean"}
        The repair loop's rule preset (``learners.policy_search.RULES``), the same for
        every method. Configs saved before it existed load as "kflog", which they ran.
    execution : int
        :data:`EXECUTION_VERSION` of the code that ran the sweep (only the current one
        runs; an older value makes a resume refuse).
    reset : {"snapshot", "replay"}
        How rollouts reach their window (``kflog.robot.RESET_MODES``): restore a
        simulator snapshot, or reset the scene and re-execute the mean skill.
    method_settings : dict of str to dict of str to number
        Per method, overrides of its preset's settings
        (:data:`learners.policy_search.METHODS`, names in
        :data:`learners.policy_search.SETTINGS`), e.g. ``{"pi2-es-cov": {"h": 5.0}}``;
        default none. Configs saved before it existed load as the library defaults they
        ran (every preset value undone), so such a sweep is not resumed with others.
    perturbation : {"paper", "random"}
        How the expert suite perturbs a case's skill (``kflog.execution.perturbation.PROTOCOLS``,
        docs/algorithms.md §10.4): the paper's fixed offsets, or their magnitudes in
        random directions drawn from the case seed until the skill fails. Configs saved
        before it existed load as "paper", which they ran. The naive suite is never
        perturbed.
    camera_noise : float
        The simulated camera's depth noise (m, std at 1 m; ``CameraConfig.noise_std``) of
        every demonstration, check and repair of the sweep (default
        ``kflog.constants.CAMERA_NOISE_STD``, Kinect-like). Configs saved before it existed
        load as 0.0, the noise-free camera they ran.
    """

    suite: Suite = "expert"
    tasks: tuple[str, ...] = ALL_TASKS
    seeds: tuple[int, ...] = tuple(range(N_SEEDS))
    methods: tuple[str, ...] = METHODS
    n_demos: int = N_DEMOS
    camera_width: int = CAMERA_WIDTH
    camera_height: int = CAMERA_HEIGHT
    max_episodes: int = field(default_factory=_search_max_episodes)
    redo_failed_demos: int = 0
    rules: str = RULE_PRESETS[0]
    execution: int = EXECUTION_VERSION
    reset: str = RESET_MODES[0]
    perturbation: str = PROTOCOLS[0]
    method_settings: dict[str, dict[str, float]] = field(default_factory=dict)
    camera_noise: float = CAMERA_NOISE_STD

    def __post_init__(self) -> None:
        unknown = [m for m in self.methods if m not in ALL_METHODS]
        if unknown or len(set(self.methods)) != len(self.methods):  # () only prepares cases
            raise ValueError(f"ExperimentConfig.methods must be distinct names of "
                             f"{', '.join(ALL_METHODS)} (got {list(self.methods)!r})")
        if not (isinstance(self.camera_noise, int | float) and 0.0 <= self.camera_noise < 1.0):
            raise ValueError(f"ExperimentConfig.camera_noise must be in [0, 1) m "
                             f"(got {self.camera_noise!r})")
        check_method_settings(self.method_settings)
        if self.perturbation not in PROTOCOLS:
            raise ValueError(f"ExperimentConfig.perturbation must be one of {PROTOCOLS} "
                             f"(got {self.perturbation!r})")
        if self.rules not in RULE_PRESETS:
            raise ValueError(f"ExperimentConfig.rules must be one of {RULE_PRESETS} "
                             f"(got {self.rules!r})")
        if self.reset not in RESET_MODES:
            raise ValueError(f"ExperimentConfig.reset must be one of {RESET_MODES} "
                             f"(got {self.reset!r})")

    def to_json(self) -> str:
        """Serialise (for the results directory, so a resumed sweep can check it)."""
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> ExperimentConfig:
        """Inverse of :meth:`to_json`; also reads configs with retired fields."""
        d = json.loads(text)
        for k in _RETIRED_FIELDS:
            d.pop(k, None)
        d.setdefault("execution", 1)  # saved before the shared executor
        d.setdefault("camera_noise", 0.0)  # saved before the noisy camera: noise-free
        if "method_settings" not in d:  # saved before per-method settings: the library's
            d["method_settings"] = undo_presets(d.get("methods", METHODS))
        for k in ("tasks", "seeds", "methods"):
            d[k] = tuple(d[k])
        return cls(**d)


def check_method_settings(settings: dict[str, dict[str, float]]) -> None:
    """Refuse unknown methods or settings and values out of range (ValueError)."""
    from learners.policy_search import METHODS as PRESETS
    from learners.policy_search import check_settings

    for method, values in settings.items():
        if method not in PRESETS:
            raise ValueError(f"method_settings: unknown method {method!r} "
                             f"(one of {', '.join(PRESETS)})")
        try:
            check_settings(method, values)
        except ValueError as e:
            raise ValueError(f"method_settings.{e}") from None


def undo_presets(methods) -> dict[str, dict[str, float]]:
    """Overrides that run each method's preset at the library defaults (old configs)."""
    from learners.policy_search import METHODS as PRESETS
    from learners.policy_search import library_defaults

    base = library_defaults()
    return {m: {k: base[k] for k in PRESETS[m].settings} for m in methods if m in PRESETS}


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
