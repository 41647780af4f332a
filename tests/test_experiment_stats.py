"""Confidence intervals and the results report of a sweep."""

import json

import numpy as np
import pytest
from scipy import stats

from kflog.app.experiment.config import Case, ExperimentConfig
from kflog.app.experiment.report import results_table, write_report
from kflog.app.experiment.stats import mean_ci, wilson


def test_wilson_known_values():
    # 8 of 10: Wilson 95% interval is [0.490, 0.943] (textbook value)
    iv = wilson(8, 10)
    assert iv.value == pytest.approx(0.8)
    assert iv.low == pytest.approx(0.4902, abs=1e-3)
    assert iv.high == pytest.approx(0.9433, abs=1e-3)
    assert wilson(0, 5).low == 0.0 and wilson(5, 5).high == pytest.approx(1.0)
    assert wilson(0, 0).n == 0


def test_mean_ci_matches_scipy():
    x = np.array([1.0, 2.0, 4.0, 7.0])
    iv = mean_ci(x)
    lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    assert (iv.low, iv.high) == pytest.approx((lo, hi))
    assert mean_ci([3.0]).low == 3.0
    assert mean_ci([float("nan")]).n == 0


def _run(case, method, success, episodes, ret):
    task = case.split("/")[0]
    return {"case": case, "task": task, "method": method, "success": success,
            "episodes": episodes, "final_return": ret, "returns_per_episode": [ret / 2, ret],
            "task_success_per_episode": [False] * episodes + [success],
            "initial_pairs": [[2, 3]],
            "euclidean_displacement_cm": 5.0, "angular_displacement_deg": 1.0,
            "wall_seconds": 10.0, "seed": 0, "suite": "expert"}


def _scored_run(case, method, per_episode, k=6, pairs=1, max_episodes=8):
    return {"case": case, "method": method, "episodes": len(per_episode) - 1,
            "task_success_per_episode": per_episode, "success": per_episode[-1],
            "initial_pairs": [[1, 2]] * pairs, "rollouts_per_episode": k,
            "max_episodes": max_episodes}


def test_primary_metric_counts_every_execution_and_a_failure_as_budget_plus_one():
    from kflog.app.experiment.stats import (
        execution_budget,
        executions_to_task_success,
        primary_metric,
        run_executions,
        scored,
    )

    ok = _scored_run("c/s000", "bo-pi2", [False, False, True])  # passes after episode 2
    assert run_executions(ok) == 1 + 2 * 7 == executions_to_task_success(ok) == 15
    assert primary_metric(ok) == 15
    assert primary_metric(_scored_run("c", "m", [True])) == 1  # the perturbed skill passes
    # a run that gave up after 2 episodes still counts its whole budget, plus one
    quit_early = _scored_run("c", "m", [False, False, False], pairs=2)
    assert execution_budget(quit_early) == 1 + 8 * 2 * 7 == 113
    assert executions_to_task_success(quit_early) is None
    assert primary_metric(quit_early) == 114
    # a run that opened sub-goals beyond its first assessment's: what it ran, plus one
    longer = _scored_run("c", "m", [False] * 12, pairs=1)  # 11 episodes > the budget of 8
    assert primary_metric(longer) == run_executions(longer) + 1 == 1 + 11 * 7 + 1
    # old results: K from the settings (or the library's 6), the budget from the sweep
    old = {"case": "c", "method": "m", "episodes": 3, "success": False,
           "task_success_per_episode": [False] * 4, "initial_pairs": [[1, 2]],
           "settings": {"rollouts_per_episode": 4}}
    assert run_executions(old) == 16 and primary_metric(old, max_episodes=8) == 1 + 8 * 5 + 1
    with pytest.raises(ValueError, match="no max_episodes"):
        primary_metric(old)
    s = scored(old, 8)
    assert (s["executions"], s["executions_to_task_success"], s["primary_executions"]) == (
        16, None, 42)
    # episodes that ran fewer rollouts (the lean rules' accept) count what they ran
    lean = {**_scored_run("c", "m", [False, False, True]), "rollouts_run": [6, 2]}
    assert run_executions(lean) == executions_to_task_success(lean) == 1 + 7 + 3 == 11
    assert execution_budget(lean) == 1 + 8 * 1 * 7  # the budget is still K's


def test_holm_known_values():
    from kflog.app.experiment.stats import holm

    # m = 4: sorted 0.01, 0.02, 0.03, 0.5 -> 0.04, 0.06, 0.06, 0.5 (monotone step-down)
    assert holm([0.03, 0.01, 0.5, 0.02]) == pytest.approx([0.06, 0.04, 0.5, 0.06])
    assert holm([0.9, 0.8]) == pytest.approx([1.0, 1.0])


def test_pair_test_wilcoxon_bootstrap_and_seed_for_seed_counts():
    from kflog.app.experiment.stats import pair_test

    a_vals = [8, 8, 15, 22, 1, 50, 57, 15]
    b_vals = [15, 22, 15, 57, 8, 57, 57, 22]
    a = [{"case": f"c/s{i:03d}", "method": "a", "primary": v} for i, v in enumerate(a_vals)]
    b = [{"case": f"c/s{i:03d}", "method": "b", "primary": v} for i, v in enumerate(b_vals)]
    for r in a + b:  # a run that passes after episode e counts 1 + 7 e executions
        e = (r["primary"] - 1) // 7
        r.update(_scored_run(r["case"], r["method"], [False] * e + [True]))
    t = pair_test("s", "a", "b", a, b)
    assert (t.a_values, t.b_values) == (a_vals, b_vals)
    assert (t.ahead, t.tied, t.behind) == (6, 2, 0)  # no tie-break beyond the metric
    d = np.array(a_vals) - np.array(b_vals)
    want = stats.wilcoxon(d, zero_method="wilcox")
    assert (t.statistic, t.p) == pytest.approx((want.statistic, want.pvalue))
    assert t.median.value == np.median(d) and t.median.low <= t.median.value <= t.median.high
    again = pair_test("s", "a", "b", a, b)  # the bootstrap is seeded
    assert (again.median.low, again.median.high) == (t.median.low, t.median.high)
    # identical arms: no non-zero difference, p = 1
    same = pair_test("s", "a", "a2", a, [{**r, "method": "a2"} for r in a])
    assert same.p == 1.0 and same.tied == 8


def test_power_rule_known_answer():
    from kflog.app.experiment.stats import WILCOXON_ARE, required_n, simulated_power

    # differences of sd exactly 10 (ddof 1), reference mean 50: delta = 20% of 50 = 10,
    # n = (1.959964 + 0.841621)^2 * (10 / 10)^2 / 0.864 = 7.849 / 0.864 = 9.08 -> 10
    d = np.array([-10.0, 10.0] * 3)
    d = d * 10.0 / d.std(ddof=1)
    plan = required_n(d, 50.0)
    assert plan.delta == pytest.approx(10.0) and plan.sd == pytest.approx(10.0)
    assert plan.n == 10 == int(np.ceil(7.8489 / WILCOXON_ARE))
    # half the effect needs four times the cases
    assert required_n(d, 25.0).n == int(np.ceil(4 * 7.8489 / WILCOXON_ARE))
    # on normal differences the simulated power at the planned n reaches 80%
    rng = np.random.default_rng(0)
    pilot = rng.normal(0.0, 1.0, 400)
    plan = required_n(pilot, 2.5)  # delta = 0.5 sd: n = 31.4 / 0.864 -> about 37
    assert 34 <= plan.n <= 40
    assert simulated_power(pilot, plan.n, 0.5, n_sim=400) >= 0.78
    with pytest.raises(ValueError, match="at least 2 pilot"):
        required_n(np.array([1.0]), 10.0)
    with pytest.raises(ValueError, match="reference mean must be > 0"):
        required_n(d, 0.0)


def test_report_files(tmp_path):
    config = ExperimentConfig(tasks=("close-box-1",), seeds=(0, 1))
    for seed, (a, b) in enumerate([(True, False), (True, True)]):
        d = Case("expert", "close-box-1", seed).directory(tmp_path)
        d.mkdir(parents=True)
        for m, ok in (("bo-pi2", a), ("pi2-es-cov", b)):
            r = _run(f"close-box-1/s{seed:03d}", m, ok, 3 if ok else 10, 200 if ok else 80)
            (d / f"{m}.json").write_text(json.dumps(r))
        (d / "case.json").write_text(json.dumps({"case": f"close-box-1/s{seed:03d}",
                                                 "excluded": False}))
    md = write_report(tmp_path, config, "kflog experiment --seeds 2", 12.0, [])
    text = md.read_text()
    assert "| close-box-1 | bo-pi2 | 2 | 100 [" in text
    assert "| close-box-1 | pi2-es-cov | 2 | 50 [" in text
    assert (tmp_path / "returns_expert.png").stat().st_size > 1000
    assert "Primary metric: robot executions to physical success" in text
    assert "| bo-pi2 | pi2-es-cov | 2 |" in text  # the paired test's row
    assert "bo-pi2 ahead on 1, tied on 1, behind on 0 cases against pi2-es-cov" in text
    data = json.loads((tmp_path / "results.json").read_text())
    assert len(data["runs"]) == 4 and "episodes" in data["fields"]
    assert data["methods"] == ["bo-pi2", "pi2-es-cov"]
    (test,) = data["tests"]
    assert (test["a"], test["b"], test["n"]) == ("bo-pi2", "pi2-es-cov", 2)
    assert test["a_values"] == [22, 22]  # 1 + 3 * 7 each
    # never: its budget (1 + 8 * 7) + 1, or here what it ran (10 episodes) + 1
    assert test["b_values"] == [1 + 10 * 7 + 1, 22]
    for r in data["runs"]:
        assert r["executions"] == 1 + r["episodes"] * 7
        assert (r["executions_to_task_success"] is None) == (not r["success"])
    table = results_table("expert", data["runs"], ["close-box-1"])
    assert "| 213 |" in table  # the paper's close-box-1 BO-PI2 return sits beside ours
