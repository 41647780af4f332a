"""Recompute every policy update of an improve log from its logged rollouts alone.

For each ``PolicyUpdate`` (in log order) the search distribution of the updated state
is chained from the previous recomputed update of that state (the first one starts
from its logged old distribution, the initial exploration distribution, whose
covariance is also the update's covariance ceiling), the
rollout parameters and returns are taken from the ``Rollout`` messages of that
episode, and each return is itself recomputed from the rollout's ``StepReward``
messages. The recomputed weights, means and covariances must equal the logged ones
bit for bit (:func:`learners.policy_search.update` is a pure function of those values).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import schemas as s
from kflog.constants import Topic
from kflog.errors import InputError
from kflog.log import LogReader
from learners.policy_search import SearchDistribution, update
from learners.reward import normalised_return


@dataclass
class UpdateCheck:
    """Comparison of one recomputed update with the logged one."""

    episode: int
    state: int
    mean_equal: bool
    covariance_equal: bool
    weights_equal: bool
    returns_equal: bool
    old_equal: bool
    max_abs_mean_diff: float

    @property
    def equal(self) -> bool:
        """True when everything matches bitwise."""
        return (self.mean_equal and self.covariance_equal and self.weights_equal
                and self.returns_equal and self.old_equal)


@dataclass
class ReupdateReport:
    """All checks of a log."""

    path: str
    checks: list[UpdateCheck] = field(default_factory=list)

    @property
    def equal(self) -> bool:
        """True when every update was reproduced bitwise (and there was at least one)."""
        return bool(self.checks) and all(c.equal for c in self.checks)

    def to_json(self) -> dict:
        """Summary as a JSON-serialisable dict."""
        return {"path": self.path, "updates": len(self.checks), "equal": self.equal,
                "mismatches": [c.__dict__ for c in self.checks if not c.equal]}


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def _read(path: Path) -> tuple[list[s.PolicyUpdate], dict, dict]:
    updates: list[s.PolicyUpdate] = []
    rollouts: dict[tuple[int, int], s.Rollout] = {}
    rewards: dict[tuple[int, int], list[tuple[int, float]]] = defaultdict(list)
    topics = [Topic.REPAIR_SETUP, Topic.POLICY_UPDATE, Topic.ROLLOUT, Topic.STEP_REWARD]
    for lm in LogReader(path).messages(topics):
        m = lm.message
        if isinstance(m, s.RepairSetup):
            _check_pi2(path, m.method)
        elif isinstance(m, s.PolicyUpdate):
            updates.append(m)
        elif isinstance(m, s.Rollout):
            rollouts[(m.episode, m.rollout_index)] = m
        elif isinstance(m, s.StepReward):
            rewards[(m.episode, m.rollout)].append((m.step, m.reward))
    return updates, rollouts, rewards


def _check_pi2(path: Path, method: str) -> None:
    """Refuse a log of a method whose update is not PI2-ES-Cov's (CMA-ES, random search)."""
    from learners.policy_search import METHODS

    preset = METHODS.get(method)
    if preset is not None and preset.owns_update:
        raise InputError(f"{path}: a {method} repair; its updates are {method}'s own, not the "
                         "PI2-ES-Cov update that reupdate recomputes (docs/algorithms.md §8)")


def _accepted(u: s.PolicyUpdate) -> bool:
    """An update made by ``Rules.accept``: h 0 and all the weight on the last rollout."""
    w = np.asarray(u.weights, dtype=float)
    return u.h == 0.0 and w.size > 0 and w[-1] == 1.0 and not w[:-1].any()


def _recomputed_return(key: tuple[int, int], rewards: dict) -> float:
    steps = sorted(rewards.get(key, []))
    return normalised_return(np.array([r for _, r in steps], dtype=float))


def reupdate(path: str | Path) -> ReupdateReport:
    """Recompute the policy updates of an improve log and compare them bitwise.

    Parameters
    ----------
    path : str or Path
        An MCAP log written by ``kflog improve``.

    Returns
    -------
    ReupdateReport

    Raises
    ------
    InputError
        If the log has no policy update or an update names a rollout that is missing.
    """
    path = Path(path)
    updates, rollouts, rewards = _read(path)
    if not updates:
        raise InputError(
            f"{path}: no {Topic.POLICY_UPDATE} messages, so nothing to recompute: either it "
            f"is not a kflog improve log, or the run made no update (the skill met its "
            f"sub-goals at once, or every episode was flat: docs/repair.md)")
    report = ReupdateReport(str(path))
    current: dict[int, SearchDistribution] = {}
    ceilings: dict[int, np.ndarray] = {}
    for u in updates:
        missing = [i for i in u.rollout_indices if (u.episode, i) not in rollouts]
        if missing:
            raise InputError(f"{path}: update of episode {u.episode} names rollouts {missing} "
                             f"that are not in {Topic.ROLLOUT}")
        logged_old = SearchDistribution.exact(np.array(u.old_mean), u.old_covariance.to_array())
        old = current.get(u.updated_state, logged_old)
        # the ceiling is the state's initial exploration covariance (its first old one)
        ceiling = ceilings.setdefault(u.updated_state, logged_old.covariance)
        used = [rollouts[(u.episode, i)] for i in u.rollout_indices]
        samples = np.array([r.parameters for r in used], dtype=float)
        returns = np.array([_recomputed_return((u.episode, i), rewards)
                            for i in u.rollout_indices])
        if _accepted(u):  # Rules.accept: the passing rollout became the mean (§9.2.7)
            k = int(np.argmax(u.weights))
            new = SearchDistribution(samples[k], old.covariance)
            weights = np.eye(len(returns))[k]
        else:
            new, weights = update(old, samples, returns, u.h, u.covariance_floor, ceiling)
        current[u.updated_state] = new
        report.checks.append(UpdateCheck(
            episode=u.episode, state=u.updated_state,
            mean_equal=_same(new.mean, u.new_mean),
            covariance_equal=_same(new.covariance, u.new_covariance.to_array()),
            weights_equal=_same(weights, u.weights),
            returns_equal=_same(returns, u.returns)
            and _same(returns, [r.normalised_return for r in used]),
            old_equal=_same(old.mean, u.old_mean)
            and _same(old.covariance, u.old_covariance.to_array()),
            max_abs_mean_diff=float(np.max(np.abs(new.mean - np.array(u.new_mean)))),
        ))
    return report
