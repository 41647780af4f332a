"""Policy search on keyframe skills: PI2-ES-Cov and BO-PI2 (ALGORITHMS.md §5).

Three objects and a loop: an immutable :class:`SearchDistribution`, the pure
:func:`update`, a swappable sampler (:class:`GaussianSampler` or
:class:`GPUCBSampler`) and :func:`run_search`, which talks to the world through a
:class:`SegmentRunner`.
"""

from learners.policy_search.distribution import (
    POSITION_STD,
    QUATERNION_STD,
    SearchDistribution,
    initial_covariance,
)
from learners.policy_search.loop import (
    EpisodeRecord,
    MeanExecution,
    RolloutContext,
    SearchConfig,
    SearchObserver,
    SearchResult,
    SegmentRunner,
    UpdateRecord,
    displacement,
    run_search,
)
from learners.policy_search.samplers import (
    ALPHA,
    N_CANDIDATES,
    GaussianSampler,
    GPUCBSampler,
    Proposal,
    Sampler,
    gp_predict,
    make_sampler,
    ucb,
)
from learners.policy_search.update import (
    COVARIANCE_FLOOR,
    H,
    floor_covariance,
    rollout_weights,
    update,
)

__all__ = [
    "ALPHA",
    "COVARIANCE_FLOOR",
    "H",
    "N_CANDIDATES",
    "POSITION_STD",
    "QUATERNION_STD",
    "EpisodeRecord",
    "GPUCBSampler",
    "GaussianSampler",
    "MeanExecution",
    "Proposal",
    "RolloutContext",
    "Sampler",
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
    "make_sampler",
    "rollout_weights",
    "run_search",
    "ucb",
    "update",
]
