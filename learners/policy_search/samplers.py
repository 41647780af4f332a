"""How a rollout's parameters are chosen: the one piece BO-PI2 and PI2-ES-Cov differ in.

- :class:`GaussianSampler` (PI2-ES-Cov): theta ~ N(mu_u, Sigma_u).
- :class:`GPUCBSampler` (BO-PI2): N candidates from the same Gaussian, the one with
  the highest UCB of the return predicted by a Gaussian process on the 3-D position
  (docs/algorithms.md §8, paper Eqn. 2).

Samplers are stateless: the GP data set (positions and returns seen so far for this
sub-goal and state) is passed in, so the loop owns all state.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from learners.policy_search.defaults import ALPHA, N_CANDIDATES
from learners.policy_search.distribution import SearchDistribution


def ucb(mu: np.ndarray, sigma: np.ndarray, alpha: float = ALPHA) -> np.ndarray:
    """Upper confidence bound mu + alpha * sigma (paper Eqn. 2).

    Parameters
    ----------
    mu, sigma : arrays of shape (n,)
    alpha : float, >= 0

    Returns
    -------
    array of shape (n,)
    """
    return np.asarray(mu, dtype=float) + alpha * np.asarray(sigma, dtype=float)


@dataclass(frozen=True)
class Proposal:
    """A chosen rollout parameter and, for BO-PI2, what the GP thought of it.

    Attributes
    ----------
    theta : array of shape (7,)
        The pose to execute.
    gp_mean, gp_std : float or None
        The GP's predicted return at ``theta`` (BO-PI2 with data), else None.
    candidates : array of shape (n_candidates, 3) or None
        Positions (m) of every candidate BO-PI2 scored, ``theta``'s among them; None
        for PI2-ES-Cov and for BO-PI2's first rollout (nothing to score with).
    scores : array of shape (n_candidates,) or None
        UCB score of each candidate, in the GP's return units;
        ``candidates[argmax(scores)] == theta[:3]``.
    """

    theta: np.ndarray
    gp_mean: float | None = None
    gp_std: float | None = None
    candidates: np.ndarray | None = None
    scores: np.ndarray | None = None


class Sampler(Protocol):
    """Chooses the parameter of the next rollout."""

    name: str

    def propose(
        self, distribution: SearchDistribution, positions: np.ndarray, returns: np.ndarray,
        rng: np.random.Generator,
    ) -> Proposal:
        """Return the next parameter given the data (positions (n, 3), returns (n,))."""
        ...


@runtime_checkable
class UpdatingSampler(Protocol):
    """Chooses rollouts and also owns the update (CMA-ES, random search; docs §8).

    The loop keeps one opaque state per (sub-goal, action state), made by :meth:`start`
    when the pair first updates the state, and hands it back on every call; after an
    episode's K rollouts :meth:`tell` returns the state's new search distribution (and
    each rollout's weight in it) instead of the PI2-ES-Cov update of §7, or None to
    leave the distribution as it is.
    """

    name: str

    def start(self, distribution: SearchDistribution, rng: np.random.Generator) -> Any:
        """A new state at the action state's current search distribution."""
        ...

    def propose_from(self, state: Any, widen: float, rng: np.random.Generator) -> Proposal:
        """The next rollout parameter; ``widen`` scales the exploration std (§9.2.4)."""
        ...

    def tell(self, state: Any, thetas: np.ndarray, returns: np.ndarray, reference: float,
             ) -> tuple[SearchDistribution, np.ndarray] | None:
        """The new distribution and weights (K,) after rollouts thetas (K, 7) with returns
        (K,); ``reference`` is the current mean's return."""
        ...


@dataclass(frozen=True)
class GaussianSampler:
    """PI2-ES-Cov: adaptive random sampling from the search distribution."""

    name: str = "pi2-es-cov"

    def propose(
        self, distribution: SearchDistribution, positions: np.ndarray, returns: np.ndarray,
        rng: np.random.Generator,
    ) -> Proposal:
        """Draw one theta ~ N(mu, Sigma); the data are ignored."""
        return Proposal(distribution.sample(1, rng)[0])


#: Extra random restarts of the GP's marginal-likelihood optimisation.
GP_RESTARTS = 2
#: Smallest spread the GP's targets are scaled by (return points on the [0, 250] scale;
#: the loop's switch threshold): returns that differ by less are treated as equal rather
#: than blown up to unit variance (docs/algorithms.md §8).
TARGET_SCALE_FLOOR = 5.0


def make_gp(random_state: int, restarts: int = GP_RESTARTS) -> GaussianProcessRegressor:
    """GP on 3-D positions: constant * squared-exponential + white noise.

    Length scale starts at 5 cm (the size of the perturbations) within [5 mm, 1 m];
    hyper-parameters by marginal likelihood (``restarts`` extra random starts). The
    targets are given already scaled (:func:`gp_predict`), so the GP does not normalise.
    """
    kernel = ConstantKernel(1.0, (1e-2, 1e2)) * RBF(0.05, (5e-3, 1.0)) + WhiteKernel(
        1e-2, (1e-6, 1.0)
    )
    return GaussianProcessRegressor(
        kernel=kernel, normalize_y=False, n_restarts_optimizer=restarts,
        random_state=random_state
    )


def gp_predict(
    positions: np.ndarray, returns: np.ndarray, query: np.ndarray, random_state: int,
    restarts: int = GP_RESTARTS,
) -> tuple[np.ndarray, np.ndarray]:
    """Fit the GP on (positions (n, 3), returns (n,)) and predict at query (q, 3).

    The returns are centred on their mean and divided by
    ``max(std, TARGET_SCALE_FLOOR)``. Plain standardisation would turn returns that
    differ only by float noise (212.2 against 212.2001 on a plateau) into unit-variance
    targets, and UCB would then follow that noise instead of exploring.

    Returns
    -------
    mu, sigma : arrays of shape (q,)
        In return units.
    """
    y = np.asarray(returns, dtype=float)
    centre = float(y.mean())
    # a floor of 0 is plain standardisation (scikit-learn's normalize_y, the sampler
    # before the floor; tests/test_repair_reproduces.py replays a run recorded with it)
    scale = max(float(y.std()), TARGET_SCALE_FLOOR) or 1.0
    gp = make_gp(random_state, restarts)
    with warnings.catch_warnings():
        # a length scale or noise at its bound is expected with a handful of points
        warnings.simplefilter("ignore", ConvergenceWarning)
        gp.fit(np.asarray(positions, dtype=float), (y - centre) / scale)
    mu, sigma = gp.predict(np.asarray(query, dtype=float), return_std=True)
    return (np.asarray(mu, dtype=float) * scale + centre,
            np.asarray(sigma, dtype=float) * scale)


@dataclass(frozen=True)
class GPUCBSampler:
    """BO-PI2: the best of N Gaussian candidates by UCB of a GP on the position."""

    n_candidates: int = N_CANDIDATES
    alpha: float = ALPHA
    gp_restarts: int = GP_RESTARTS
    name: str = "bo-pi2"

    def propose(
        self, distribution: SearchDistribution, positions: np.ndarray, returns: np.ndarray,
        rng: np.random.Generator,
    ) -> Proposal:
        """Score N candidates with UCB; with no data yet, take the first candidate."""
        candidates = distribution.sample(self.n_candidates, rng)
        y = np.asarray(returns, dtype=float)
        if y.size == 0:
            return Proposal(candidates[0])
        seed = int(rng.integers(2**31 - 1))
        mu, sigma = gp_predict(positions, y, candidates[:, :3], seed, self.gp_restarts)
        scores = ucb(mu, sigma, self.alpha)
        best = int(np.argmax(scores))
        return Proposal(
            candidates[best], float(mu[best]), float(max(sigma[best], 0.0)),
            candidates=candidates[:, :3].copy(), scores=scores,
        )
