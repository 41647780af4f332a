"""Samplers that also own the update: CMA-ES and pure random search (docs/algorithms.md §8).

BO-PI2 and PI2-ES-Cov only choose rollouts; the loop updates their distribution with
the PI2-ES-Cov rule (§7). The two baselines here replace that rule too, so each keeps a
state per (sub-goal, action state) that lives across the episodes of that sub-goal:

- :class:`CMAESSampler` (``cma-es``): one CMA-ES generation of K candidates per episode
  (pycma's ``CMAEvolutionStrategy``, popsize K), on the 7-D theta in the coordinates
  whitened by the state's search distribution when the sub-goal starts, so its first
  generation is drawn from exactly the distribution PI2's first episode draws from.
  After the K rollouts CMA-ES is told their returns and its mean and ``sigma^2 C``,
  mapped back, become the state's search distribution (and the mean the DBN's mean).
- :class:`RandomSearchSampler` (``random``): theta ~ N(m_0, Sigma_0), the state's
  distribution when the sub-goal starts, never adapted; the update moves the mean to
  the episode's best rollout when it beats the current mean's return (keep the best).

The loop owns the states (:class:`learners.policy_search.loop.run_search` keeps them
in a dict keyed by (pair, state)); a state is created by :meth:`start` from the loop's
generator, so a run is a function of its seed. pycma is given its own
``numpy.random.Generator`` (option ``randn``) and never touches numpy's global one.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from learners.policy_search.distribution import POSE_DIM, SearchDistribution
from learners.policy_search.samplers import Proposal
from learners.quaternion import align_hemisphere, normalize_poses


def _pose(raw: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """A raw 7-D draw as a pose: quaternion re-normalised, in ``reference``'s hemisphere."""
    pose = normalize_poses(np.asarray(raw, dtype=float).reshape(POSE_DIM))
    pose[3:7] = align_hemisphere(pose[None, 3:7], reference[3:7], normalise=False)[0]
    return pose


@dataclass
class CMAState:
    """CMA-ES of one (sub-goal, action state).

    Attributes
    ----------
    es : cma.CMAEvolutionStrategy
        In whitened coordinates y, theta = origin + chol @ y.
    origin : array of shape (7,)
        The state's search mean when the sub-goal started.
    chol : array of shape (7, 7)
        Cholesky factor of the state's search covariance then.
    pending : list of arrays of shape (7,)
        The current generation's candidates (y) not yet proposed.
    asked : list of arrays of shape (7,)
        The current generation's candidates (y) proposed so far, in order.
    """

    es: Any
    origin: np.ndarray
    chol: np.ndarray
    pending: list[np.ndarray] = field(default_factory=list)
    asked: list[np.ndarray] = field(default_factory=list)


@dataclass(frozen=True)
class CMAESSampler:
    """CMA-ES (pycma) proposing each episode's K rollouts and owning the update.

    Attributes
    ----------
    popsize : int
        CMA-ES's population, the loop's K (rollouts per episode), >= 3 (pycma's least).
    name : str
    """

    popsize: int = 6
    name: str = "cma-es"

    def start(self, distribution: SearchDistribution, rng: np.random.Generator) -> CMAState:
        """A new CMA-ES at ``distribution`` (its generator seeded from ``rng``)."""
        import cma

        if self.popsize < 3:
            raise ValueError(f"cma-es.rollouts_per_episode: CMA-ES (pycma) needs a population "
                             f"of at least 3 (got {self.popsize})")
        own = np.random.default_rng(int(rng.integers(2**63 - 1)))
        opts = {"seed": np.nan, "randn": lambda *shape: own.standard_normal(shape),
                "popsize": int(self.popsize), "verbose": -9, "verb_log": 0, "verb_disp": 0,
                "CMA_mirrors": 0}
        es = cma.CMAEvolutionStrategy(np.zeros(POSE_DIM), 1.0, opts)
        return CMAState(es, np.array(distribution.mean), np.linalg.cholesky(
            np.asarray(distribution.covariance, dtype=float)))

    def propose_from(self, state: CMAState, widen: float,
                     rng: np.random.Generator) -> Proposal:
        """The next candidate of the current generation (a new generation when none is left).

        A new generation is drawn with its step size times ``widen`` (the loop's widening
        after held flat episodes, §9.2.4; 1 otherwise); an earlier generation that was not
        told (a held flat episode) is dropped. ``rng`` is not used: CMA-ES samples with
        its own generator.
        """
        if not state.pending:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # pycma's notes on its own state
                state.pending = [np.asarray(y, dtype=float)
                                 for y in state.es.ask(sigma_fac=float(widen))]
            state.asked = []
        y = state.pending.pop(0)
        state.asked.append(y)
        return Proposal(_pose(state.origin + state.chol @ y, state.origin))

    def tell(self, state: CMAState, thetas: np.ndarray, returns: np.ndarray,
             reference: float) -> tuple[SearchDistribution, np.ndarray]:
        """Give CMA-ES the generation's returns; its new distribution, and the weight of
        each rollout in its mean (the positive recombination weights by rank, 0 beyond mu).

        Parameters
        ----------
        state : CMAState
        thetas : array of shape (K, 7)
            The proposals as executed (CMA-ES is told its own raw candidates).
        returns : array of shape (K,)
        reference : float
            The current mean's return (not used by CMA-ES).
        """
        r = np.asarray(returns, dtype=float)
        if r.size != len(state.asked) or state.pending:
            raise ValueError(f"cma-es: tell needs the whole generation of {self.popsize} "
                             f"rollouts (got {r.size} returns for {len(state.asked)} asked)")
        es = state.es
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            es.tell(list(state.asked), list(-r))  # pycma minimises
        state.asked = []
        n = POSE_DIM
        scale = np.broadcast_to(np.asarray(es.sigma_vec.scaling, dtype=float), (n,))
        cov_y = es.sigma**2 * (scale[:, None] * np.asarray(es.sm.covariance_matrix) * scale)
        mean = _pose(state.origin + state.chol @ np.asarray(es.mean, dtype=float), state.origin)
        cov = state.chol @ cov_y @ state.chol.T
        order = np.argsort(-r, kind="stable")
        positive = np.clip(np.asarray(es.sp.weights, dtype=float), 0.0, None)
        weights = np.zeros(r.size)
        weights[order] = positive[:r.size] / positive.sum()
        return SearchDistribution(mean, 0.5 * (cov + cov.T)), weights


@dataclass(frozen=True)
class RandomState:
    """Random search of one (sub-goal, action state): its fixed sampling distribution."""

    distribution: SearchDistribution


@dataclass(frozen=True)
class RandomSearchSampler:
    """Pure random search: draws from the sub-goal's initial distribution, keeps the best.

    Attributes
    ----------
    name : str
    """

    name: str = "random"

    def start(self, distribution: SearchDistribution, rng: np.random.Generator) -> RandomState:
        """Fix the sampling distribution: the state's search distribution now."""
        return RandomState(distribution)

    def propose_from(self, state: RandomState, widen: float,
                     rng: np.random.Generator) -> Proposal:
        """theta ~ N(m_0, widen^2 Sigma_0) (``widen``: the loop's factor after held flat
        episodes, §9.2.4; 1 otherwise)."""
        dist = state.distribution
        if widen != 1.0:
            dist = SearchDistribution(dist.mean, dist.covariance * float(widen) ** 2)
        return Proposal(dist.sample(1, rng)[0])

    def tell(self, state: RandomState, thetas: np.ndarray, returns: np.ndarray,
             reference: float) -> tuple[SearchDistribution, np.ndarray] | None:
        """Move the mean to the best rollout if it beats ``reference`` (the current mean's
        return), with weight 1 on it; None (no update) otherwise.

        Parameters
        ----------
        thetas : array of shape (K, 7)
        returns : array of shape (K,)
        reference : float
        """
        r = np.asarray(returns, dtype=float)
        best = int(np.argmax(r))
        if not r[best] > reference:
            return None
        weights = np.zeros(r.size)
        weights[best] = 1.0
        return SearchDistribution(np.asarray(thetas, dtype=float)[best],
                                  state.distribution.covariance), weights


__all__ = ["CMAESSampler", "CMAState", "RandomSearchSampler", "RandomState"]
