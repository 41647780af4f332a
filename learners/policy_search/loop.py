"""The policy-search loop shared by BO-PI2 and PI2-ES-Cov (docs/algorithms.md §9, paper Alg. 2).

The loop owns all learning state (search distributions, GP data, the switch rule),
follows the :class:`Rules` it is given (kflog's or the paper's) and talks to the world
through a :class:`SegmentRunner` (executes rollouts and the mean skill, computes
returns and the sub-goal assessment) and an optional :class:`SearchObserver` (logging).
The sampler is the only method-specific piece; a sampler that owns its update
(:class:`UpdatingSampler`: CMA-ES, random search) replaces the PI2-ES-Cov update too
(docs/algorithms.md §8).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from learners.policy_search.defaults import (
    COVARIANCE_FLOOR,
    MAX_EPISODES,
    ROLLOUTS_PER_EPISODE,
    H,
)
from learners.policy_search.distribution import (
    POSITION_STD,
    QUATERNION_STD,
    SearchDistribution,
    initial_covariance,
)
from learners.policy_search.pi2 import floor_covariance, update
from learners.policy_search.samplers import Proposal, Sampler, UpdatingSampler
from learners.quaternion import angle
from learners.subgoals import Assessment

Pair = tuple[int, int]


#: Sources of a state's first search covariance (``Rules.exploration``).
EXPLORATIONS = ("fixed", "emission")


@dataclass(frozen=True)
class Rules:
    """Which of kflog's additions to the paper's loop are on (docs/algorithms.md §9.2).

    Each rule's reason and the measurement behind it are written once, in the docs;
    :data:`RULES` holds the two presets, ``"kflog"`` (every rule, the default) and
    ``"paper"`` (none: the paper's Alg. 2).

    Attributes
    ----------
    upstream : bool
        The states executed before s join the switch cycle, one at a time, when every
        state of the cycle is flat (§9.2.1). False: s <-> e only.
    hold_flat : bool
        A flat episode (no rollout beats the mean by the switch threshold) makes no
        update (§9.2.2). False: every episode updates.
    skip_flat : bool
        The switch skips states whose latest episode was flat (§9.2.3). False: the
        switch steps through the cycle in order.
    widen, max_widen : float
        Exploration std factor applied to a state's next rollouts after each held flat
        episode, up to ``max_widen`` in total; reset by its next update (§9.2.4). 1.0:
        never widen. Needs ``hold_flat``.
    give_up_flat : bool
        Leave a sub-goal once every state of its cycle, with none in reserve, was flat
        since the mean last improved, if the latest assessment has another failed pair
        not yet tried (§9.2.5). False: each sub-goal uses its whole budget.
    goal_return : float or None
        Stop the repair once the mean skill's return reaches this (§9.2.6). None: only
        Alg. 1 reporting no failure ends it.
    accept : bool
        A rollout whose window passes the sub-goal test (the runner says so,
        :class:`RolloutOutcome`) ends its episode at once and becomes the state's mean;
        the episode's mean execution confirms it (§9.2.7). False: every episode runs
        all K rollouts and updates from them.
    exploration : {"fixed", "emission"}
        Where a state's first search covariance comes from (§7, §9.4): ``"fixed"``, the
        diagonal of ``SearchConfig.position_std`` and ``quaternion_std``; ``"emission"``,
        the action state's emission covariance in the skill's DBN (the paper's choice),
        its eigenvalues floored at ``SearchConfig.cov_floor``.
    """

    upstream: bool = True
    hold_flat: bool = True
    skip_flat: bool = True
    widen: float = 1.5
    max_widen: float = 2.25
    give_up_flat: bool = True
    goal_return: float | None = 245.0
    accept: bool = False
    exploration: str = "fixed"

    def __post_init__(self) -> None:
        if self.exploration not in EXPLORATIONS:
            raise ValueError(f"Rules.exploration must be one of {EXPLORATIONS} "
                             f"(got {self.exploration!r})")
        if not 1.0 <= self.widen <= self.max_widen:
            raise ValueError(f"Rules need 1 <= widen <= max_widen (got widen "
                             f"{self.widen!r}, max_widen {self.max_widen!r})")
        if self.widen != 1.0 and not self.hold_flat:
            raise ValueError(f"Rules.widen {self.widen!r} needs hold_flat (only held flat "
                             "episodes widen); set widen=1.0 without it")

    @property
    def name(self) -> str:
        """The preset these rules equal ("kflog", "paper"), or "custom"."""
        return next((k for k, v in RULES.items() if v == self), "custom")


#: The rule presets (docs/algorithms.md §9.3): kflog's loop, the paper's, and kflog's with
#: the rules that save robot executions (§9.2.7).
RULES: dict[str, Rules] = {
    "kflog": Rules(),
    "paper": Rules(upstream=False, hold_flat=False, skip_flat=False, widen=1.0, max_widen=1.0,
                   give_up_flat=False, goal_return=None, exploration="emission"),
    "lean": Rules(accept=True),
}


#: The preset of ``--rules`` when none is given.


def rules_preset(name: str) -> Rules:
    """The rule preset called ``name`` (a key of :data:`RULES`)."""
    try:
        return RULES[name]
    except KeyError:
        raise ValueError(f"unknown rules {name!r}; choose one of {sorted(RULES)}") from None


@dataclass(frozen=True)
class SearchConfig:
    """Hyper-parameters of the loop (docs/algorithms.md §9.1; reasons in docs/repair.md).

    Attributes
    ----------
    rollouts_per_episode : int
        K, rollouts per episode.
    max_episodes : int
        Episode budget per sub-goal.
    h : float
        Eagerness of the weights (PI2 default 10).
    cov_floor : float
        Minimum variance of the search covariance along any direction.
    switch_threshold : float
        On the [0, 250] return scale: an episode whose mean-skill return improves by
        less than this counts as stalled; a rollout must beat the mean by this for the
        episode not to be flat.
    patience : int
        Stalled episodes in a row before the updated state moves on along the cycle.
    position_std, quaternion_std : float
        Initial exploration std (m; per quaternion component).
    rules : Rules
        Which of kflog's rules are on (:data:`RULES`); the same exploration, budget and
        rollouts apply under every preset.
    """

    rollouts_per_episode: int = ROLLOUTS_PER_EPISODE
    max_episodes: int = MAX_EPISODES
    h: float = H
    cov_floor: float = COVARIANCE_FLOOR
    switch_threshold: float = 5.0
    patience: int = 1
    position_std: float = POSITION_STD
    quaternion_std: float = QUATERNION_STD
    rules: Rules = field(default_factory=Rules)

    def __post_init__(self) -> None:
        if self.rollouts_per_episode < 1:
            raise ValueError(f"SearchConfig.rollouts_per_episode must be >= 1 "
                             f"(got {self.rollouts_per_episode!r})")
        if self.max_episodes < 0:
            raise ValueError(f"SearchConfig.max_episodes must be >= 0 (got "
                             f"{self.max_episodes!r})")


@dataclass(frozen=True)
class RolloutOutcome:
    """What a rollout showed, when the runner can say more than its return.

    Attributes
    ----------
    normalised_return : float
        The rollout's return (what :meth:`SegmentRunner.rollout` returns otherwise).
    subgoal_passed : bool
        The rollout's window passed the sub-goal test: the goal state decoded at the
        keyframe the pair ends at is the expected one, with its progress floor met.
    """

    normalised_return: float
    subgoal_passed: bool = False


def _outcome(out: float | RolloutOutcome) -> RolloutOutcome:
    return out if isinstance(out, RolloutOutcome) else RolloutOutcome(float(out))


@dataclass(frozen=True)
class RolloutContext:
    """Everything the runner needs to execute and log one rollout.

    Attributes
    ----------
    episode, rollout_index : int
        Search episode (from 0) and rollout index in it (from 0).
    pair : (int, int)
        The sub-goal (s, e), action states.
    state : int
        The action state the rollout's theta replaces (e, s or one executed before s).
    proposal : Proposal
        The sampler's proposal (theta, GP prediction, candidates).
    sampler : str
    keyframe : int
        Index of the keyframe the pair ends at (e's), where the assessment that opened
        the sub-goal found it failing: the rollout's window ends there.
    mean : MeanExecution or None
        The latest mean execution, which the rollout starts from.
    """

    episode: int
    rollout_index: int
    pair: Pair
    state: int
    proposal: Proposal
    sampler: str
    keyframe: int
    mean: MeanExecution | None = None


@dataclass(frozen=True)
class MeanExecution:
    """What executing the current mean skill showed.

    Attributes
    ----------
    assessment : Assessment
        Sub-goal assessment (paper Alg. 1) of the executed keyframes.
    segment_returns : dict
        Normalised return of each failed segment (s, e) of the skill, and of the focus
        pair, at the keyframe the pair ends at; keyed by pair.
    skill_return : float
        Normalised return of the whole execution.
    world : object
        What the runner needs of this execution to start rollouts from it (opaque to
        the search, e.g. :class:`kflog.execution.MeanRun`); given back to the runner in
        :attr:`RolloutContext.mean`, so a runner keeps no state between calls.
    """

    assessment: Assessment
    segment_returns: dict[Pair, float]
    skill_return: float
    world: object = None


@dataclass(frozen=True)
class Focus:
    """The sub-goal an episode works on, the state it updates and where the pair ends.

    Given to :meth:`SegmentRunner.execute_mean`, so the runner reports the pair's return
    at the keyframe its rollouts end at, and logs the mean execution with them.
    """

    pair: Pair
    state: int
    sampler: str
    keyframe: int


class SegmentRunner(Protocol):
    """Executes rollouts of one segment and the whole mean skill.

    Everything a call needs is in its arguments; a runner keeps only what the world
    holds (e.g. the simulator states saved during the latest mean execution).
    """

    def rollout(self, context: RolloutContext, means: np.ndarray,
                theta: np.ndarray) -> float | RolloutOutcome:
        """Run segment context.pair with state context.state at pose theta (7,); means is
        (l_A, 7); return the normalised return, or a :class:`RolloutOutcome` that also
        says whether the window passed the sub-goal test (used by ``Rules.accept``)."""
        ...

    def execute_mean(self, episode: int, means: np.ndarray,
                     focus: Focus | None = None) -> MeanExecution:
        """Execute the whole skill with action means (l_A, 7) (episode -1: initial,
        ``focus`` None)."""
        ...

    def upstream(self, pair: Pair, keyframe: int) -> tuple[int, ...]:
        """The action states executed before ``pair[0]``, nearest first, for the pair
        ending at keyframe index ``keyframe`` (an action-state pair may occur twice).

        Returning ``()`` gives the paper's s <-> e switch. With states, a rollout of the
        k-th of them starts k + 1 keyframes before s and commands [theta, ..., mu_s,
        mu_e] (docs/algorithms.md §9.2.1).
        """
        ...


@dataclass(frozen=True)
class UpdateRecord:
    """One policy update (for logging)."""

    episode: int
    pair: Pair
    state: int
    old: SearchDistribution
    new: SearchDistribution
    weights: np.ndarray
    returns: np.ndarray
    h: float
    cov_floor: float
    cov_ceiling: np.ndarray


@dataclass(frozen=True)
class EpisodeRecord:
    """End of one episode."""

    episode: int
    pair: Pair
    state: int
    mean_return: float
    best_rollout_return: float
    subgoal_success: bool
    skill_success: bool
    skill_return: float
    euclidean_displacement: float
    angular_displacement: float
    assessment: Assessment
    rollouts: int = 0  # rollouts the episode ran (K, or fewer with Rules.accept)


class SearchObserver(Protocol):
    """Receives every update and episode (e.g. to log them)."""

    def on_update(self, record: UpdateRecord, means: np.ndarray) -> None:
        """Called after each update with the new action means (l_A, 7)."""
        ...

    def on_episode(self, record: EpisodeRecord) -> None:
        """Called at the end of each episode."""
        ...


@dataclass
class SearchResult:
    """Outcome of :func:`run_search`."""

    success: bool
    episodes: int
    initial_means: np.ndarray
    means: np.ndarray
    final_return: float
    initial_return: float
    initial_assessment: Assessment
    final_assessment: Assessment
    episode_records: list[EpisodeRecord] = field(default_factory=list)
    mean_executions: list[MeanExecution] = field(default_factory=list)

    @property
    def euclidean_displacement(self) -> float:
        """Sum over action states of the position change (m)."""
        return displacement(self.initial_means, self.means)[0]

    @property
    def angular_displacement(self) -> float:
        """Sum over action states of the orientation change (rad)."""
        return displacement(self.initial_means, self.means)[1]


def displacement(initial: np.ndarray, current: np.ndarray) -> tuple[float, float]:
    """Summed Euclidean (m) and angular (rad) displacement of the means (l_A, 7)."""
    euc = float(np.linalg.norm(current[:, :3] - initial[:, :3], axis=1).sum())
    ang = float(sum(angle(a[3:], b[3:]) for a, b in zip(initial, current, strict=True)))
    return euc, ang


@dataclass
class _PairState:
    """Mutable per-sub-goal state of the loop.

    ``cycle`` is the order in which stalls hand the update on: (e, s) or (e, s, p).
    ``flat_runs`` counts, per state, its flat episodes (nothing beat the mean, see
    :func:`_flat`) since the mean return last improved; ``flat`` is the set of those
    states: the segment does not respond to them, so the switch rule skips them until
    the mean return improves. ``reserve`` holds the states further upstream (nearest
    first); the next one joins the cycle when every state of the cycle is flat.
    ``keyframe`` is the index of the keyframe the pair ends at, from the assessment that
    opened it.
    """

    pair: Pair
    state: int
    last_return: float
    cycle: tuple[int, ...] = ()
    keyframe: int = 0
    stalled: int = 0
    reserve: tuple[int, ...] = ()
    flat_runs: dict[int, int] = field(default_factory=dict)

    @property
    def flat(self) -> set[int]:
        """States whose latest episode was flat (since the mean last improved)."""
        return set(self.flat_runs)

    def cycle_flat(self) -> bool:
        """True when every state of the cycle has had a flat episode since the mean
        return last improved."""
        return all(self.flat_runs.get(u, 0) >= 1 for u in self.cycle)


def _next_pair(assessment: Assessment, tried: set[Pair]) -> Pair | None:
    for pair in assessment.pairs:
        if pair not in tried:
            return pair
    return None


def _flat(returns: np.ndarray, reference: float, config: SearchConfig) -> bool:
    """True when no rollout return beats ``reference`` (the return of the mean the
    rollouts were drawn around) by the switch threshold: the episode gave nothing to move
    towards (docs/algorithms.md §9.2.2)."""
    return float(np.max(returns)) - reference < config.switch_threshold


def goal_reached(execution: MeanExecution, config: SearchConfig) -> bool:
    """True when the mean skill succeeded: Alg. 1 found no failure, or its return reached
    ``config.rules.goal_return``."""
    if execution.assessment.success:
        return True
    goal = config.rules.goal_return
    return goal is not None and execution.skill_return >= goal


def _next_state(ps: _PairState, skip_flat: bool) -> int:
    """The state after ``ps.state`` in the cycle, skipping flat ones (unless all are)
    when ``skip_flat``."""
    i = ps.cycle.index(ps.state)
    order = ps.cycle[i + 1:] + ps.cycle[:i + 1]
    if not skip_flat:
        return order[0]
    return next((u for u in order if u not in ps.flat), order[0])


def _switch(ps: _PairState, mean_return: float, returns: np.ndarray,
            config: SearchConfig) -> None:
    """Paper §IV-A: switch the updated state after `patience` stalled episodes.

    The paper toggles s <-> e; with ``Rules.upstream`` the cycle may hold the upstream
    state p too, and with ``Rules.skip_flat`` states whose rollouts were flat are skipped
    (:class:`_PairState`).
    """
    flat = _flat(returns, ps.last_return, config)
    improved = mean_return - ps.last_return >= config.switch_threshold
    if improved:
        ps.flat_runs.clear()  # the world changed: every state may respond again
    if flat:
        ps.flat_runs[ps.state] = ps.flat_runs.get(ps.state, 0) + 1
    else:
        ps.flat_runs.pop(ps.state, None)
    if ps.reserve and ps.cycle_flat():
        # nothing in the cycle moves the return: look one keyframe further back
        ps.cycle, ps.reserve = ps.cycle + ps.reserve[:1], ps.reserve[1:]
    ps.stalled = 0 if improved else ps.stalled + 1
    ps.last_return = mean_return
    if ps.stalled >= config.patience:
        ps.state = _next_state(ps, config.rules.skip_flat)
        ps.stalled = 0


class _Search:
    """One run of the loop; see :func:`run_search`."""

    def __init__(self, runner: SegmentRunner, sampler: Sampler | UpdatingSampler,
                 config: SearchConfig,
                 observer: SearchObserver | None, rng: np.random.Generator,
                 means: np.ndarray, exploration: np.ndarray | None = None) -> None:
        self.runner, self.sampler, self.config = runner, sampler, config
        self.exploration = exploration  # per-state first covariances, or None: fixed
        self.observer, self.rng = observer, rng
        self.means = np.array(means, dtype=float)
        self.latest: MeanExecution | None = None  # the latest mean execution
        self.history: list[MeanExecution] = []  # every mean execution, in order
        self.dists: dict[int, SearchDistribution] = {}
        self.scale: dict[int, float] = {}  # exploration std factor per state (widen)
        self.gp_data: dict[tuple[Pair, int], tuple[list[np.ndarray], list[float]]] = {}
        # an UpdatingSampler's state per (pair, state), made when the pair first updates it
        self.owns_update = isinstance(sampler, UpdatingSampler)
        self.sampler_states: dict[tuple[Pair, int], object] = {}
        self.episode = 0

    def initial_cov(self, state: int) -> np.ndarray:
        """The first search covariance of ``state`` (``Rules.exploration``), (7, 7)."""
        if self.exploration is None:
            return initial_covariance(self.config.position_std, self.config.quaternion_std)
        return floor_covariance(self.exploration[state], self.config.cov_floor)

    def distribution(self, state: int) -> SearchDistribution:
        if state not in self.dists:
            self.dists[state] = SearchDistribution(self.means[state], self.initial_cov(state))
        return self.dists[state]

    def sampling(self, state: int) -> SearchDistribution:
        """The distribution rollouts of ``state`` are drawn from: its search
        distribution, widened after flat episodes (``SearchConfig.widen``)."""
        dist = self.distribution(state)
        scale = self.scale.get(state, 1.0)
        if scale == 1.0:
            return dist
        return SearchDistribution(dist.mean, dist.covariance * scale**2)

    def sampler_state(self, ps: _PairState) -> object:
        """The :class:`UpdatingSampler`'s state of (pair, state), made on first use."""
        key = (ps.pair, ps.state)
        if key not in self.sampler_states:
            self.sampler_states[key] = self.sampler.start(self.distribution(ps.state),
                                                          self.rng)
        return self.sampler_states[key]

    def propose(self, ps: _PairState, dist: SearchDistribution, xs: list, ys: list) -> Proposal:
        if self.owns_update:
            return self.sampler.propose_from(self.sampler_state(ps),
                                             self.scale.get(ps.state, 1.0), self.rng)
        pos = np.asarray(xs).reshape(-1, 3)
        return self.sampler.propose(dist, pos, np.asarray(ys, dtype=float), self.rng)

    def rollouts(self, ps: _PairState) -> tuple[np.ndarray, np.ndarray, int | None]:
        """The episode's rollouts: thetas (k, 7), returns (k,), and the index of the one
        accepted (``Rules.accept``; it is the last, k - 1), or None."""
        dist = self.sampling(ps.state)
        xs, ys = self.gp_data.setdefault((ps.pair, ps.state), ([], []))
        thetas, returns = [], []
        for k in range(self.config.rollouts_per_episode):
            prop = self.propose(ps, dist, xs, ys)
            ctx = RolloutContext(self.episode, k, ps.pair, ps.state, prop, self.sampler.name,
                                 ps.keyframe, mean=self.latest)
            out = _outcome(self.runner.rollout(ctx, self.means, prop.theta))
            ret = float(out.normalised_return)
            xs.append(prop.theta[:3].copy())
            ys.append(ret)  # paper Alg. 2 line 9: update GP
            thetas.append(prop.theta)
            returns.append(ret)
            if self.config.rules.accept and out.subgoal_passed:
                return np.asarray(thetas), np.asarray(returns), k
        return np.asarray(thetas), np.asarray(returns), None

    def accept(self, ps: _PairState, old: SearchDistribution, thetas: np.ndarray,
               returns: np.ndarray, k: int) -> None:
        """Make rollout ``k``'s theta the state's mean, its covariance unchanged
        (``Rules.accept``, docs/algorithms.md §9.2.7); a sampler that owns its update
        starts again from there."""
        new = SearchDistribution(thetas[k], old.covariance)
        weights = np.zeros(len(returns))
        weights[k] = 1.0
        self.sampler_states.pop((ps.pair, ps.state), None)
        self.commit(UpdateRecord(self.episode, ps.pair, ps.state, old, new, weights, returns,
                                 0.0, 0.0, self.initial_cov(ps.state)))

    def own_update(self, ps: _PairState, old: SearchDistribution, thetas: np.ndarray,
                   returns: np.ndarray) -> None:
        """The :class:`UpdatingSampler`'s update in place of PI2-ES-Cov's (docs/algorithms.md
        §8); h, floor and ceiling are not used and are logged as 0, 0 and the initial
        covariance."""
        told = self.sampler.tell(self.sampler_state(ps), thetas, returns, ps.last_return)
        if told is None:
            return
        new, weights = told
        self.commit(UpdateRecord(self.episode, ps.pair, ps.state, old, new, weights, returns,
                                 0.0, 0.0, self.initial_cov(ps.state)))

    def commit(self, record: UpdateRecord) -> None:
        """Make ``record.new`` the state's distribution and its mean the policy's."""
        self.dists[record.state] = record.new
        self.means[record.state] = record.new.mean  # the policy is the model
        if self.observer is not None:
            self.observer.on_update(record, self.means.copy())

    def episode_step(self, ps: _PairState, initial: np.ndarray) -> EpisodeRecord:
        cfg = self.config
        thetas, returns, accepted = self.rollouts(ps)
        old = self.distribution(ps.state)
        rules = cfg.rules
        if accepted is not None:
            self.scale.pop(ps.state, None)
            self.accept(ps, old, thetas, returns, accepted)
        elif rules.hold_flat and _flat(returns, ps.last_return, cfg):
            # no update; the state's next rollouts are drawn wider
            scale = self.scale.get(ps.state, 1.0) * rules.widen
            self.scale[ps.state] = min(scale, rules.max_widen)
        elif self.owns_update:
            self.scale.pop(ps.state, None)
            self.own_update(ps, old, thetas, returns)
        else:
            self.scale.pop(ps.state, None)
            ceiling = self.initial_cov(ps.state)
            new, weights = update(old, thetas, returns, cfg.h, cfg.cov_floor, ceiling)
            self.commit(UpdateRecord(self.episode, ps.pair, ps.state, old, new, weights,
                                     returns, cfg.h, cfg.cov_floor, ceiling))
        focus = Focus(ps.pair, ps.state, self.sampler.name, ps.keyframe)
        result = self.runner.execute_mean(self.episode, self.means.copy(), focus)
        self.latest = result
        self.history.append(result)
        mean_ret = float(result.segment_returns.get(ps.pair, result.skill_return))
        xs, ys = self.gp_data[(ps.pair, ps.state)]
        xs.append(self.means[ps.state, :3].copy())
        ys.append(mean_ret)  # paper Alg. 2 line 15
        euc, ang = displacement(initial, self.means)
        rec = EpisodeRecord(
            self.episode, ps.pair, ps.state, mean_ret, float(returns.max()),
            ps.pair not in result.assessment.pairs, goal_reached(result, cfg),
            result.skill_return, euc, ang, result.assessment, len(returns))
        if self.observer is not None:
            self.observer.on_episode(rec)
        self.episode += 1
        _switch(ps, mean_ret, returns, cfg)
        return rec


def _cycle(runner: SegmentRunner, pair: Pair, keyframe: int,
           config: SearchConfig) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The switch cycle of a pair and the upstream states in reserve."""
    s, e = pair
    found = runner.upstream(pair, keyframe) if config.rules.upstream else ()
    before = [int(p) for p in found if p not in (s, e)]
    before = list(dict.fromkeys(before))  # a state executed twice counts once
    return (e, s, *before[:1]), tuple(before[1:])


def run_search(
    runner: SegmentRunner,
    sampler: Sampler | UpdatingSampler,
    initial_means: np.ndarray,
    *,
    config: SearchConfig | None = None,
    observer: SearchObserver | None = None,
    seed: int = 0,
    emission_covariances: np.ndarray | None = None,
) -> SearchResult:
    """Repair a skill: assess, then per failed sub-goal run episodes until it succeeds.

    Parameters
    ----------
    runner : SegmentRunner
    sampler : Sampler or UpdatingSampler
        :class:`GaussianSampler` (PI2-ES-Cov) or :class:`GPUCBSampler` (BO-PI2), whose
        rollouts the PI2-ES-Cov update learns from; or a sampler that owns its update
        (:class:`learners.policy_search.strategies.CMAESSampler`,
        :class:`~learners.policy_search.strategies.RandomSearchSampler`).
    initial_means : array of shape (l_A, 7)
        Action-state means of the (perturbed) skill.
    config : SearchConfig, optional
    observer : SearchObserver, optional
    seed : int
        Seeds the sampler's generator.
    emission_covariances : array of shape (l_A, 7, 7), optional
        The action states' emission covariances in the skill's DBN; needed (and only
        used) when ``config.rules.exploration == "emission"``.

    Returns
    -------
    SearchResult
    """
    cfg = config or SearchConfig()
    initial = np.array(initial_means, dtype=float)
    exploration = None
    if cfg.rules.exploration == "emission":
        if emission_covariances is None:
            raise ValueError("Rules.exploration 'emission' needs the action states' "
                             "emission_covariances")
        exploration = np.asarray(emission_covariances, dtype=float)
        if exploration.shape != (len(initial), *initial.shape[1:], initial.shape[1]):
            raise ValueError(f"emission_covariances must have shape ({len(initial)}, 7, 7) "
                             f"(got {exploration.shape})")
    search = _Search(runner, sampler, cfg, observer, np.random.default_rng(seed), initial,
                     exploration)
    first = runner.execute_mean(-1, initial.copy())  # paper Alg. 2 line 1
    search.latest = first
    search.history.append(first)
    records: list[EpisodeRecord] = []
    tried: set[Pair] = set()
    pair = None if goal_reached(first, cfg) else _next_pair(first.assessment, tried)
    while pair is not None:
        tried.add(pair)
        # the reference return of a new pair is its window in the latest mean execution
        # (earlier pairs' repairs have changed it since the initial one)
        now = search.latest
        keyframe = now.assessment.keyframe_of(pair)
        cycle, reserve = _cycle(runner, pair, keyframe, cfg)
        ps = _PairState(pair, pair[1], now.segment_returns.get(pair, now.skill_return),
                        cycle, reserve=reserve, keyframe=keyframe)
        for _ in range(cfg.max_episodes):
            rec = search.episode_step(ps, initial)
            records.append(rec)
            if rec.subgoal_success or rec.skill_success:
                break
            if (cfg.rules.give_up_flat and not ps.reserve and ps.cycle_flat()
                    and _next_pair(search.latest.assessment, tried) is not None):
                break  # no state of the sub-goal's cycle helps: try the next pair
        if goal_reached(search.latest, cfg):
            break
        pair = _next_pair(search.latest.assessment, tried)
    latest = search.latest
    return SearchResult(
        success=goal_reached(latest, cfg), episodes=search.episode, initial_means=initial,
        means=search.means.copy(), final_return=latest.skill_return,
        initial_return=first.skill_return, initial_assessment=first.assessment,
        final_assessment=latest.assessment,
        episode_records=records, mean_executions=list(search.history))
