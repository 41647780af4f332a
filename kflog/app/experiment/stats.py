"""Summary statistics with 95% confidence intervals, and the pre-registered comparison
(docs/algorithms.md §10.8): the primary metric (robot executions to physical success),
paired Wilcoxon signed-rank tests with Holm's correction, the median paired difference
with a bootstrap interval, seed-for-seed counts, and the power rule."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

# the difference the power rule sizes a sweep for (20% of the reference method's mean),
# with its power and alpha
from kflog.app.experiment.protocol import ALPHA, EFFECT, POWER


@dataclass(frozen=True)
class Interval:
    """A point estimate with a two-sided 95% confidence interval."""

    value: float
    low: float
    high: float
    n: int

    def fmt(self, scale: float = 1.0, digits: int = 1, unit: str = "") -> str:
        """Format as ``value [low, high]`` (``-`` when there is no data)."""
        if self.n == 0 or not math.isfinite(self.value):
            return "-"
        v, lo, hi = (x * scale for x in (self.value, self.low, self.high))
        return f"{v:.{digits}f}{unit} [{lo:.{digits}f}, {hi:.{digits}f}]"


def wilson(successes: int, n: int, z: float = 1.959964) -> Interval:
    """Wilson score interval for a success proportion.

    Parameters
    ----------
    successes : int
        Number of successes, ``0 <= successes <= n``.
    n : int
        Number of trials.
    z : float
        Normal quantile (1.96 for 95%).
    """
    if n == 0:
        return Interval(float("nan"), float("nan"), float("nan"), 0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return Interval(p, max(0.0, centre - half), min(1.0, centre + half), n)


def mean_ci(values: np.ndarray | list[float]) -> Interval:
    """Mean with a Student-t 95% interval, array of shape (n,)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    n = x.size
    if n == 0:
        return Interval(float("nan"), float("nan"), float("nan"), 0)
    m = float(x.mean())
    if n == 1:
        return Interval(m, m, m, 1)
    half = float(stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return Interval(m, m - half, m + half, n)


# --------------------------------------------------------------------------------------
# The comparison protocol (docs/algorithms.md §10.8): robot executions to physical success


#: K of runs whose result predates ``rollouts_per_episode`` and whose settings do not give
#: it (``learners.policy_search.SearchConfig``'s default, written out to stay light).
DEFAULT_ROLLOUTS = 6
#: Bootstrap resamples of the median paired difference's 95% interval, and their seed.
N_BOOTSTRAP = 10_000
BOOTSTRAP_SEED = 20_260_101
#: Asymptotic relative efficiency of the Wilcoxon signed-rank test against the paired
#: t-test, at its lower bound over all distributions (Hodges and Lehmann 1956): the normal
#: approximation's n is divided by it, so the rule holds whatever the differences' shape.
WILCOXON_ARE = 0.864


def rollouts_of(run: dict) -> int:
    """K of a run: ``rollouts_per_episode``, else its settings', else the library default."""
    k = run.get("rollouts_per_episode") or (run.get("settings") or {}).get(
        "rollouts_per_episode") or DEFAULT_ROLLOUTS
    return int(k)


def _episode_executions(run: dict, episodes: int) -> int:
    """Robot executions of the run's first ``episodes`` episodes: per episode its
    rollouts (``rollouts_run``; K for results without it) and one mean execution."""
    ran = run.get("rollouts_run")
    if ran is not None:
        return sum(int(r) + 1 for r in ran[:episodes])
    return episodes * (rollouts_of(run) + 1)


def run_executions(run: dict) -> int:
    """Every robot execution the run made: the first one, then per episode its rollouts
    and one mean execution (``1 + episodes (K + 1)`` when every episode ran K)."""
    return 1 + _episode_executions(run, int(run["episodes"]))


def executions_to_task_success(run: dict) -> int | None:
    """Executions up to and including the first mean execution that passes the physical
    test, ``1 + e (K + 1)`` for the first passing episode e (0: the perturbed skill; fewer
    when episodes ran fewer rollouts, ``rollouts_run``); None
    when none passes, or when the run has no ``task_success_per_episode`` and no
    ``episodes_to_task_success`` (results that predate both)."""
    per = run.get("task_success_per_episode")
    if per is not None:
        first = next((e for e, ok in enumerate(per) if ok), None)
    else:
        first = run.get("episodes_to_task_success")
    return None if first is None else 1 + _episode_executions(run, int(first))


def execution_budget(run: dict, max_episodes: int | None = None) -> int:
    """Most executions the run could make on the sub-goals it was given:
    ``1 + max_episodes * P * (K + 1)``, P the failed sub-goals of the first assessment
    (``initial_pairs``), ``max_episodes`` the run's own (``max_episodes``) or the given one.

    Raises
    ------
    ValueError
        When neither the run nor the caller gives the episode budget.
    """
    budget = run.get("max_episodes", max_episodes)
    if budget is None:
        raise ValueError(f"run {run.get('case')!r} {run.get('method')!r}: no max_episodes in "
                         "the result; give the sweep's (results.json's max_episodes)")
    pairs = len(run.get("initial_pairs") or [])
    return 1 + int(budget) * pairs * (rollouts_of(run) + 1)


def primary_metric(run: dict, max_episodes: int | None = None) -> int | None:
    """The primary metric: executions to physical success, or for a run that never
    succeeds its budget plus one, ``max(budget, executions) + 1`` (a run that opened
    sub-goals beyond the first assessment's can exceed the budget). None when it cannot
    be computed (no per-episode physical test and the run succeeded)."""
    ets = executions_to_task_success(run)
    if ets is not None:
        return ets
    if run.get("task_success_per_episode") is None and run.get("success"):
        return None  # succeeded, but when is not recorded
    return max(execution_budget(run, max_episodes), run_executions(run)) + 1


def scored(run: dict, max_episodes: int | None = None) -> dict:
    """``run`` with ``executions``, ``executions_to_task_success``, ``execution_budget`` and
    ``primary_executions`` (the primary metric) added."""
    out = dict(run)
    out["executions"] = run_executions(run)
    out["executions_to_task_success"] = executions_to_task_success(run)
    try:
        out["execution_budget"] = execution_budget(run, max_episodes)
        out["primary_executions"] = primary_metric(run, max_episodes)
    except ValueError:  # no episode budget known
        out["execution_budget"] = None
        out["primary_executions"] = out["executions_to_task_success"]
    return out


def holm(pvalues: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values (same order as given).

    p_(i) sorted ascending is adjusted to max_{j <= i} min(1, (m - j + 1) p_(j)).
    """
    p = np.asarray(pvalues, dtype=float)
    m = p.size
    order = np.argsort(p, kind="stable")
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()


def wilcoxon_signed_rank(d: np.ndarray) -> tuple[float, float]:
    """Two-sided Wilcoxon signed-rank test of paired differences d (n,).

    ``scipy.stats.wilcoxon(d, zero_method="wilcox", method="auto")``: zero differences are
    dropped; with none left the statistic is 0 and p = 1.

    Returns
    -------
    statistic, pvalue : float
    """
    import warnings

    d = np.asarray(d, dtype=float)
    if not np.any(d != 0):
        return 0.0, 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy's note when it switches to the normal approx
        res = stats.wilcoxon(d, zero_method="wilcox", alternative="two-sided", method="auto")
    return float(res.statistic), float(res.pvalue)


def bootstrap_median_ci(d: np.ndarray, *, n_boot: int = N_BOOTSTRAP,
                        seed: int = BOOTSTRAP_SEED) -> Interval:
    """Median of paired differences d (n,) with a percentile bootstrap 95% interval
    (cases resampled with replacement, ``n_boot`` times, generator seeded by ``seed``)."""
    d = np.asarray(d, dtype=float)
    if d.size == 0:
        return Interval(float("nan"), float("nan"), float("nan"), 0)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, d.size, size=(n_boot, d.size))
    medians = np.median(d[idx], axis=1)
    lo, hi = np.percentile(medians, [2.5, 97.5])
    return Interval(float(np.median(d)), float(lo), float(hi), int(d.size))


@dataclass(frozen=True)
class PairTest:
    """One pre-registered paired comparison of two arms on the primary metric.

    Attributes
    ----------
    sweep : str
        Which sweep (results folder) the pair belongs to.
    a, b : str
        The two arms (a method, or ``folder:method`` across folders).
    cases : list of str
        The cases both arms ran and could be scored on, in order.
    a_values, b_values : list of int
        Their primary metric (executions to physical success; budget + 1 when never).
    statistic, p, p_holm : float
        Wilcoxon signed-rank statistic, its two-sided p, and p after Holm's correction
        over every test of the report.
    median : Interval
        Median paired difference a - b (negative: a needs fewer executions), with a
        bootstrap 95% interval.
    ahead, tied, behind : int
        Cases where a needs fewer, as many, more executions than b (no tie-break).
    """

    sweep: str
    a: str
    b: str
    cases: list[str]
    a_values: list[int]
    b_values: list[int]
    statistic: float
    p: float
    median: Interval
    ahead: int
    tied: int
    behind: int
    p_holm: float = float("nan")

    @property
    def n(self) -> int:
        """Paired cases."""
        return len(self.cases)

    @property
    def differences(self) -> np.ndarray:
        """a - b per case, array of shape (n,)."""
        return np.asarray(self.a_values, dtype=float) - np.asarray(self.b_values, dtype=float)

    def to_json(self) -> dict:
        """JSON-serialisable dict (``results.json``'s ``tests``, ``kflog compare --json``)."""
        m = self.median
        return {"sweep": self.sweep, "a": self.a, "b": self.b, "n": self.n,
                "cases": self.cases, "a_values": self.a_values, "b_values": self.b_values,
                "wilcoxon_statistic": self.statistic, "p": self.p, "p_holm": self.p_holm,
                "median_difference": m.value, "median_difference_ci95": [m.low, m.high],
                "a_median": float(np.median(self.a_values)) if self.a_values else None,
                "b_median": float(np.median(self.b_values)) if self.b_values else None,
                "a_ahead": self.ahead, "tied": self.tied, "a_behind": self.behind}


def paired_values(a_runs: list[dict], b_runs: list[dict], max_episodes: int | None = None,
                  ) -> tuple[list[str], list[int], list[int]]:
    """The cases both arms ran, and each arm's primary metric there (cases sorted)."""
    def by_case(runs):
        return {r["case"]: v for r in runs
                if (v := primary_metric(r, max_episodes)) is not None}

    a, b = by_case(a_runs), by_case(b_runs)
    cases = sorted(set(a) & set(b))
    return cases, [a[c] for c in cases], [b[c] for c in cases]


def pair_test(sweep: str, a: str, b: str, a_runs: list[dict], b_runs: list[dict],
              max_episodes: int | None = None) -> PairTest:
    """The paired test of arm ``a`` against arm ``b`` (p_holm left NaN: :func:`tests_of`)."""
    cases, xa, xb = paired_values(a_runs, b_runs, max_episodes)
    d = np.asarray(xa, dtype=float) - np.asarray(xb, dtype=float)
    statistic, p = wilcoxon_signed_rank(d) if d.size else (float("nan"), float("nan"))
    return PairTest(sweep, a, b, cases, xa, xb, statistic, p, bootstrap_median_ci(d),
                    int((d < 0).sum()), int((d == 0).sum()), int((d > 0).sum()))


def with_holm(tests: list[PairTest]) -> list[PairTest]:
    """``tests`` with Holm's correction over all of them (those with a p)."""
    import dataclasses

    ok = [i for i, t in enumerate(tests) if math.isfinite(t.p)]
    adjusted = holm([tests[i].p for i in ok]) if ok else []
    out = list(tests)
    for i, q in zip(ok, adjusted, strict=True):
        out[i] = dataclasses.replace(tests[i], p_holm=q)
    return out


def method_pairs(methods: list[str]) -> list[tuple[str, str]]:
    """Every pair of methods, in the order given (the paper's method first)."""
    return [(a, b) for i, a in enumerate(methods) for b in methods[i + 1:]]


def tests_of(sweeps: dict[str, tuple[list[dict], int | None]],
             methods: list[str] | None = None) -> list[PairTest]:
    """Every pair of methods within each sweep, with Holm's correction over all of them.

    Parameters
    ----------
    sweeps : dict of str to (runs, max_episodes)
        Per sweep its runs (result dicts with ``case`` and ``method``) and its episode
        budget per sub-goal (for runs that do not carry one).
    methods : list of str, optional
        The methods to pair, in order (default: those of the runs, in the order of
        ``kflog.app.experiment.config.ALL_METHODS``).
    """
    from kflog.app.experiment.config import ALL_METHODS

    tests = []
    for sweep, (runs, max_episodes) in sweeps.items():
        present = [m for m in (methods or ALL_METHODS) if any(r["method"] == m for r in runs)]
        for a, b in method_pairs(present):
            tests.append(pair_test(sweep, a, b, [r for r in runs if r["method"] == a],
                                   [r for r in runs if r["method"] == b], max_episodes))
    return with_holm(tests)


def format_tests(tests: list[PairTest]) -> str:
    """The Markdown table of :func:`tests_of` (also what ``kflog compare`` prints)."""
    head = ("| sweep | A | B | n | median A | median B | median A - B [95% CI] "
            "| A ahead / tied / behind | Wilcoxon p | Holm p |\n"
            "|---|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for t in tests:
        ma = f"{np.median(t.a_values):g}" if t.a_values else "-"
        mb = f"{np.median(t.b_values):g}" if t.b_values else "-"
        p = f"{t.p:.3g}" if math.isfinite(t.p) else "-"
        q = f"{t.p_holm:.3g}" if math.isfinite(t.p_holm) else "-"
        rows.append(f"| {t.sweep} | {t.a} | {t.b} | {t.n} | {ma} | {mb} | "
                    f"{t.median.fmt(1, 1)} | {t.ahead} / {t.tied} / {t.behind} | {p} | {q} |")
    return head + "\n".join(rows) + "\n"


# --------------------------------------------------------------------------------------
# Power: how many cases a sweep needs


@dataclass(frozen=True)
class PowerPlan:
    """The cases needed to detect a relative difference of the primary metric.

    Attributes
    ----------
    n : int
        Paired cases needed (normal approximation, divided by :data:`WILCOXON_ARE`).
    delta : float
        The difference to detect: ``effect`` times the reference arm's mean (executions).
    sd : float
        Standard deviation of the pilot's paired differences (executions).
    pilot_n : int
    reference_mean : float
    effect, alpha, power : float
    simulated_power : float
        Power of the Wilcoxon test at ``n`` cases, simulated by resampling the pilot's
        differences, centred on their mean and shifted by ``delta`` (NaN when not run).
    """

    n: int
    delta: float
    sd: float
    pilot_n: int
    reference_mean: float
    effect: float = EFFECT
    alpha: float = ALPHA
    power: float = POWER
    simulated_power: float = float("nan")

    def to_json(self) -> dict:
        """JSON-serialisable dict."""
        return dict(self.__dict__)


def required_n(differences: np.ndarray, reference_mean: float, *, effect: float = EFFECT,
               alpha: float = ALPHA, power: float = POWER) -> PowerPlan:
    """Cases needed for a two-sided paired test to detect ``effect`` x ``reference_mean``.

    n = ceil((z_{1 - alpha/2} + z_{power})^2 sd^2 / delta^2 / ARE), with sd the pilot's
    paired differences' standard deviation (ddof 1), delta = effect * reference_mean and
    ARE = :data:`WILCOXON_ARE` (the signed-rank test's worst-case efficiency against the
    t-test); at least 2.

    Parameters
    ----------
    differences : array of shape (n_pilot,)
        Pilot paired differences of the primary metric (A - B), n_pilot >= 2.
    reference_mean : float
        Mean primary metric of the reference arm (B) in the pilot, > 0.

    Raises
    ------
    ValueError
        Naming the input that cannot give a plan.
    """
    d = np.asarray(differences, dtype=float)
    if d.size < 2:
        raise ValueError(f"power: need at least 2 pilot paired differences (got {d.size})")
    if not (reference_mean > 0 and math.isfinite(reference_mean)):
        raise ValueError(f"power: reference mean must be > 0 (got {reference_mean!r})")
    if not (0 < alpha < 1 and 0 < power < 1 and effect > 0):
        raise ValueError(f"power: need 0 < alpha, power < 1 and effect > 0 (got alpha "
                         f"{alpha!r}, power {power!r}, effect {effect!r})")
    sd = float(d.std(ddof=1))
    delta = effect * float(reference_mean)
    z = stats.norm.ppf(1 - alpha / 2) + stats.norm.ppf(power)
    n = max(2, math.ceil((z * sd / delta) ** 2 / WILCOXON_ARE)) if sd > 0 else 2
    return PowerPlan(n, delta, sd, int(d.size), float(reference_mean), effect, alpha, power)


def simulated_power(differences: np.ndarray, n: int, delta: float, *, alpha: float = ALPHA,
                    n_sim: int = 2000, seed: int = BOOTSTRAP_SEED) -> float:
    """Power of the two-sided Wilcoxon test on ``n`` cases whose differences are the pilot's
    (centred on their mean) shifted by ``delta``, resampled with replacement ``n_sim``
    times from a generator seeded by ``seed``."""
    d = np.asarray(differences, dtype=float)
    centred = d - d.mean() + delta
    rng = np.random.default_rng(seed)
    hits = 0
    for _ in range(n_sim):
        _, p = wilcoxon_signed_rank(centred[rng.integers(0, d.size, size=n)])
        hits += p < alpha
    return hits / n_sim


def power_plan(test: PairTest, *, effect: float = EFFECT, alpha: float = ALPHA,
               power: float = POWER, simulate: bool = True) -> PowerPlan:
    """:func:`required_n` from a pilot :class:`PairTest` (B the reference), with the
    simulated power at that n."""
    import dataclasses

    plan = required_n(test.differences, float(np.mean(test.b_values)) if test.b_values
                      else float("nan"), effect=effect, alpha=alpha, power=power)
    if simulate:
        plan = dataclasses.replace(plan, simulated_power=simulated_power(
            test.differences, plan.n, -plan.delta, alpha=alpha))
    return plan
