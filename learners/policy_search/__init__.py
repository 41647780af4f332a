"""Policy search on keyframe skills: PI2-ES-Cov and BO-PI2 (docs/algorithms.md §7-§9).

Three objects and a loop: an immutable :class:`SearchDistribution`, the pure
:func:`update`, a swappable sampler (:class:`GaussianSampler` or
:class:`GPUCBSampler`) and :func:`run_search`, which talks to the world through a
:class:`SegmentRunner`.
"""

import importlib
from typing import Any

#: Public name -> the module that defines it, imported on first use (PEP 562): the method
#: presets and the defaults need neither numpy nor scikit-learn, so a command line can
#: print them without loading the rest.
_WHERE = {
    "OWN_UPDATE": "learners.policy_search.methods",
    "PI2_SETTINGS": "learners.policy_search.methods",
    "SAMPLERS": "learners.policy_search.methods",
    "PAPER_METHODS": "learners.policy_search.methods",
    "UpdatingSampler": "learners.policy_search.samplers",
    "CMAESSampler": "learners.policy_search.strategies",
    "RandomSearchSampler": "learners.policy_search.strategies",
    "ALPHA": "learners.policy_search.defaults",
    "COVARIANCE_FLOOR": "learners.policy_search.defaults",
    "DEFAULT_METHOD": "learners.policy_search.methods",
    "DEFAULT_RULES": "learners.policy_search.defaults",
    "EpisodeRecord": "learners.policy_search.loop",
    "Focus": "learners.policy_search.loop",
    "GPUCBSampler": "learners.policy_search.samplers",
    "GaussianSampler": "learners.policy_search.samplers",
    "H": "learners.policy_search.defaults",
    "METHODS": "learners.policy_search.methods",
    "MeanExecution": "learners.policy_search.loop",
    "Method": "learners.policy_search.methods",
    "N_CANDIDATES": "learners.policy_search.defaults",
    "POSITION_STD": "learners.policy_search.defaults",
    "Proposal": "learners.policy_search.samplers",
    "QUATERNION_STD": "learners.policy_search.defaults",
    "RULES": "learners.policy_search.loop",
    "RolloutContext": "learners.policy_search.loop",
    "RolloutOutcome": "learners.policy_search.loop",
    "Rules": "learners.policy_search.loop",
    "SAMPLER_SETTINGS": "learners.policy_search.methods",
    "SETTINGS": "learners.policy_search.methods",
    "Sampler": "learners.policy_search.samplers",
    "SearchConfig": "learners.policy_search.loop",
    "SearchDistribution": "learners.policy_search.distribution",
    "SearchObserver": "learners.policy_search.loop",
    "SearchResult": "learners.policy_search.loop",
    "SegmentRunner": "learners.policy_search.loop",
    "UpdateRecord": "learners.policy_search.loop",
    "canonical_method": "learners.policy_search.methods",
    "check_settings": "learners.policy_search.methods",
    "displacement": "learners.policy_search.loop",
    "floor_covariance": "learners.policy_search.pi2",
    "get_method": "learners.policy_search.methods",
    "gp_predict": "learners.policy_search.samplers",
    "initial_covariance": "learners.policy_search.distribution",
    "library_defaults": "learners.policy_search.methods",
    "library_method": "learners.policy_search.methods",
    "rollout_weights": "learners.policy_search.pi2",
    "rules_preset": "learners.policy_search.loop",
    "run_search": "learners.policy_search.loop",
    "ucb": "learners.policy_search.samplers",
    "update": "learners.policy_search.pi2",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_WHERE)
