"""Policy search on keyframe skills: PI2-ES-Cov and BO-PI2 (docs/algorithms.md §7-§9),
with CMA-ES and random search as further baselines in the same loop.

Three objects and a loop: an immutable :class:`SearchDistribution`, the pure
:func:`update`, a swappable sampler (:class:`GaussianSampler` or
:class:`GPUCBSampler`; :class:`CMAESSampler` and :class:`RandomSearchSampler` also own
the update) and :func:`run_search`, which talks to the world through a
:class:`SegmentRunner`.
"""

from learners.policy_search.distribution import (
    POSITION_STD,
    QUATERNION_STD,
    SearchDistribution,
    initial_covariance,
)
from learners.policy_search.loop import (
    DEFAULT_RULES,
    RULES,
    EpisodeRecord,
    Focus,
    MeanExecution,
    RolloutContext,
    Rules,
    SearchConfig,
    SearchObserver,
    SearchResult,
    SegmentRunner,
    UpdateRecord,
    displacement,
    rules_preset,
    run_search,
)
from learners.policy_search.methods import (
    DEFAULT_METHOD,
    METHODS,
    OWN_UPDATE,
    PI2_SETTINGS,
    SAMPLER_SETTINGS,
    SAMPLERS,
    SETTINGS,
    Method,
    canonical_method,
    check_settings,
    get_method,
    library_defaults,
    library_method,
)
from learners.policy_search.samplers import (
    ALPHA,
    N_CANDIDATES,
    GaussianSampler,
    GPUCBSampler,
    Proposal,
    Sampler,
    UpdatingSampler,
    gp_predict,
    ucb,
)
from learners.policy_search.strategies import CMAESSampler, RandomSearchSampler
from learners.policy_search.update import (
    COVARIANCE_FLOOR,
    H,
    floor_covariance,
    rollout_weights,
    update,
)

__all__ = [
    "ALPHA",
    "CMAESSampler",
    "DEFAULT_METHOD",
    "METHODS",
    "OWN_UPDATE",
    "PI2_SETTINGS",
    "RandomSearchSampler",
    "SAMPLERS",
    "SAMPLER_SETTINGS",
    "SETTINGS",
    "Method",
    "canonical_method",
    "check_settings",
    "get_method",
    "library_defaults",
    "library_method",
    "COVARIANCE_FLOOR",
    "DEFAULT_RULES",
    "H",
    "N_CANDIDATES",
    "POSITION_STD",
    "QUATERNION_STD",
    "RULES",
    "EpisodeRecord",
    "Focus",
    "GPUCBSampler",
    "GaussianSampler",
    "MeanExecution",
    "Proposal",
    "RolloutContext",
    "Rules",
    "Sampler",
    "UpdatingSampler",
    "SearchConfig",
    "SearchDistribution",
    "SearchObserver",
    "SearchResult",
    "SegmentRunner",
    "UpdateRecord",
    "displacement",
    "floor_covariance",
    "gp_predict",
    "initial_covariance",
    "rollout_weights",
    "rules_preset",
    "run_search",
    "ucb",
    "update",
]
