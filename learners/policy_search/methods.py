"""Method presets: each policy-search method as data, its sampler plus its settings.

One owner of what "BO-PI2" or "PI2-ES-Cov" means (docs/algorithms.md §10.7): the
Python API (:func:`kflog.repair.improve`), ``kflog improve``, ``kflog experiment`` and
``make demo`` all resolve a method name here, and ``--set`` / ``settings=`` override
single values on top of the preset. The rule presets (:data:`RULES`) choose the loop;
the method presets choose how rollouts are sampled and the loop's numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING, NamedTuple

from learners.policy_search import defaults

if TYPE_CHECKING:  # the loop and the samplers need numpy and scikit-learn: imported on use
    from learners.policy_search.loop import SearchConfig
    from learners.policy_search.samplers import Sampler, UpdatingSampler

#: Settings a method preset (or ``--set``) may give, with their types: the exploration
#: (``position_std``, ``quaternion_std``), PI2's temperature ``h`` and the rollouts per
#: episode ``rollouts_per_episode`` (K) of :class:`SearchConfig`, and the GP-UCB
#: sampler's weight ``alpha`` and ``candidates`` (N). CMA-ES and random search have the
#: exploration (their initial distribution) and K (CMA-ES's population) only.
SETTINGS: Mapping[str, type] = MappingProxyType({
    "position_std": float, "quaternion_std": float, "h": float,
    "rollouts_per_episode": int, "alpha": float, "candidates": int,
})
#: Settings only the GP-UCB sampler has.
SAMPLER_SETTINGS = ("alpha", "candidates")
#: Settings of the PI2-ES-Cov update (§7), which only methods without an update of their
#: own use.
PI2_SETTINGS = ("h",)
#: The samplers: how rollouts are drawn (and, for the last two, how the mean is updated).
SAMPLERS = ("gp-ucb", "gaussian", "cma-es", "random")
#: Samplers that own the update (``learners.policy_search.UpdatingSampler``, §8).
OWN_UPDATE = ("cma-es", "random")


class Method(NamedTuple):
    """A policy-search method: a sampler and the settings it runs with.

    Attributes
    ----------
    name : str
        What users type (``--method``) and what logs and tables print.
    sampler : {"gp-ucb", "gaussian", "cma-es", "random"}
        How rollout parameters are drawn: the best of N candidates by the UCB of a GP
        (BO-PI2) or one draw from the search distribution (PI2-ES-Cov), both updated by
        PI2-ES-Cov; or CMA-ES's generation, or a draw from the sub-goal's initial
        distribution (random search), each with its own update (docs/algorithms.md §8).
    settings : mapping of str to float
        Values of :data:`SETTINGS` that differ from the library defaults.
    description : str
    """

    name: str
    sampler: str
    settings: Mapping[str, float] = MappingProxyType({})
    description: str = ""

    @property
    def owns_update(self) -> bool:
        """True when the sampler replaces the PI2-ES-Cov update (CMA-ES, random search)."""
        return self.sampler in OWN_UPDATE

    def has_setting(self, name: str) -> bool:
        """True when ``name`` (a key of :data:`SETTINGS`) applies to this method."""
        if name in SAMPLER_SETTINGS:
            return self.sampler == "gp-ucb"
        if name in PI2_SETTINGS:
            return not self.owns_update
        return name in SETTINGS

    def resolve(self, overrides: Mapping[str, float] | None = None) -> dict[str, float]:
        """The preset's settings with ``overrides`` over them (checked, ValueError)."""
        out = dict(self.settings)
        out.update(overrides or {})
        check_settings(self, out)
        return out

    def search_config(self, overrides: Mapping[str, float] | None = None, *,
                      rules: str | None = None, max_episodes: int | None = None,
                      ) -> SearchConfig:
        """The loop's :class:`SearchConfig` of this method (rules default ``DEFAULT_RULES``)."""
        import dataclasses

        from learners.policy_search.loop import SearchConfig, rules_preset

        values = {k: v for k, v in self.resolve(overrides).items() if k not in SAMPLER_SETTINGS}
        if "rollouts_per_episode" in values:
            values["rollouts_per_episode"] = int(values["rollouts_per_episode"])
        config = SearchConfig(rules=rules_preset(rules or defaults.DEFAULT_RULES), **values)
        if max_episodes is not None:
            config = dataclasses.replace(config, max_episodes=int(max_episodes))
        return config

    def make_sampler(self, overrides: Mapping[str, float] | None = None,
                     ) -> Sampler | UpdatingSampler:
        """This method's sampler, with the preset's and ``overrides``' sampler settings."""
        from learners.policy_search.samplers import GaussianSampler, GPUCBSampler
        from learners.policy_search.strategies import CMAESSampler, RandomSearchSampler

        values = self.resolve(overrides)
        if self.sampler == "gp-ucb":
            return GPUCBSampler(n_candidates=int(values.get("candidates", defaults.N_CANDIDATES)),
                                alpha=float(values.get("alpha", defaults.ALPHA)), name=self.name)
        if self.sampler == "cma-es":
            k = values.get("rollouts_per_episode", defaults.ROLLOUTS_PER_EPISODE)
            return CMAESSampler(popsize=int(k), name=self.name)
        if self.sampler == "random":
            return RandomSearchSampler(name=self.name)
        return GaussianSampler(name=self.name)


#: The method presets. BO-PI2's h and PI2-ES-Cov's exploration std were chosen on the
#: tuning seeds by ``benchmarks/tune_methods.py`` (docs/results/tuning.md).
METHODS: Mapping[str, Method] = MappingProxyType({
    "bo-pi2": Method("bo-pi2", "gp-ucb", MappingProxyType({"h": 5.0}),
                     "PI2-ES-Cov with a GP, UCB-chosen rollout (the paper's method)"),
    "pi2-es-cov": Method("pi2-es-cov", "gaussian", MappingProxyType({"position_std": 0.08}),
                         "PI2 with evolution-strategy covariance adaptation (the baseline)"),
    # not tuned yet: the library's exploration and K (docs/algorithms.md §10.8)
    "cma-es": Method("cma-es", "cma-es", MappingProxyType({}),
                     "CMA-ES (pycma), one generation of K per episode, its own update"),
    "random": Method("random", "random", MappingProxyType({}),
                     "pure random search from the sub-goal's initial distribution, "
                     "keeping the best rollout"),
})
#: The method of ``kflog improve`` and of :func:`kflog.repair.improve` when none is named.
DEFAULT_METHOD = "bo-pi2"
#: The methods of a sweep by default (``kflog experiment``): the paper's two.
PAPER_METHODS: tuple[str, ...] = ("bo-pi2", "pi2-es-cov")


def canonical_method(name: str) -> str:
    """``"bo_pi2"`` / ``"BO-PI2"`` -> ``"bo-pi2"``; ValueError for an unknown method."""
    key = str(name).strip().lower().replace("_", "-")
    if key not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose one of {', '.join(METHODS)}")
    return key


def get_method(name: str | Method) -> Method:
    """The preset called ``name`` (:func:`canonical_method`), or ``name`` itself."""
    return name if isinstance(name, Method) else METHODS[canonical_method(name)]


def library_method(name: str | Method) -> Method:
    """The method with none of its preset's settings: the library defaults (how runs made
    before the presets ran; tests that replay them use it)."""
    return get_method(name)._replace(settings=MappingProxyType({}))


def check_settings(method: Method | str, values: Mapping[str, float]) -> None:
    """Refuse unknown settings, a sampler setting of a method without it, bad values.

    Raises
    ------
    ValueError
        Naming ``<method>.<setting>`` and the value.
    """
    m = get_method(method)
    for name, value in values.items():
        if name not in SETTINGS:
            raise ValueError(f"{m.name}: unknown setting {name!r} (one of "
                             f"{', '.join(SETTINGS)})")
        if name in SAMPLER_SETTINGS and m.sampler != "gp-ucb":
            raise ValueError(f"{m.name}.{name}: only methods with the GP-UCB sampler "
                             f"(bo-pi2) have {name}")
        if name in PI2_SETTINGS and m.owns_update:
            raise ValueError(f"{m.name}.{name}: only methods with the PI2-ES-Cov update "
                             f"(bo-pi2, pi2-es-cov) have {name}; {m.name} owns its update")
        kind = SETTINGS[name]
        if isinstance(value, bool) or not isinstance(value, int | float) or (
                kind is int and not float(value).is_integer()):
            raise ValueError(f"{m.name}.{name}: expected {kind.__name__}, got {value!r}")
        low_ok = value >= 0 if name == "alpha" else value > 0
        if not (math.isfinite(value) and low_ok):
            raise ValueError(f"{m.name}.{name}: must be finite and "
                             f"{'>= 0' if name == 'alpha' else '> 0'} (got {value!r})")
        if name == "rollouts_per_episode" and m.sampler == "cma-es" and value < 3:
            raise ValueError(f"{m.name}.{name}: CMA-ES (pycma) needs a population of at least 3 "
                             f"(got {value!r})")


def library_defaults() -> dict[str, float]:
    """Every setting of :data:`SETTINGS` at its library default (no preset applied)."""
    return {"position_std": defaults.POSITION_STD, "quaternion_std": defaults.QUATERNION_STD,
            "h": defaults.H, "rollouts_per_episode": defaults.ROLLOUTS_PER_EPISODE,
            "alpha": defaults.ALPHA, "candidates": defaults.N_CANDIDATES}


__all__ = [
    "DEFAULT_METHOD",
    "METHODS",
    "PAPER_METHODS",
    "OWN_UPDATE",
    "PI2_SETTINGS",
    "SAMPLERS",
    "SAMPLER_SETTINGS",
    "SETTINGS",
    "Method",
    "canonical_method",
    "check_settings",
    "get_method",
    "library_defaults",
    "library_method",
]
