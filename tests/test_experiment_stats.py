"""Confidence intervals and the results report of a sweep."""

import json

import numpy as np
import pytest
from scipy import stats

from kflog.app.experiment.config import Case, ExperimentConfig
from kflog.app.experiment.report import head_to_head, results_table, write_report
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
            "euclidean_displacement_cm": 5.0, "angular_displacement_deg": 1.0,
            "wall_seconds": 10.0, "seed": 0, "suite": "expert"}


@pytest.mark.parametrize(("second", "expected"), [
    ((True, 3, 150, True, 3, 150), "ahead on 1, tied on 1, behind on 0"),
    # float noise in the return is a tie; a real difference is not
    ((True, 2, 249.9999999, True, 2, 250.0), "ahead on 1, tied on 1, behind on 0"),
    ((True, 2, 244.6, True, 2, 250.0), "ahead on 1, tied on 0, behind on 1"),
])
def test_head_to_head_counts(second, expected):
    ok_a, ep_a, ret_a, ok_b, ep_b, ret_b = second
    runs = [_run("close-box-1/s000", "bo-pi2", True, 2, 200),
            _run("close-box-1/s000", "pi2-es-cov", False, 10, 90),
            _run("close-box-1/s001", "bo-pi2", ok_a, ep_a, ret_a),
            _run("close-box-1/s001", "pi2-es-cov", ok_b, ep_b, ret_b)]
    assert expected in head_to_head(runs)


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
    data = json.loads((tmp_path / "results.json").read_text())
    assert len(data["runs"]) == 4 and "episodes" in data["fields"]
    table = results_table("expert", data["runs"], ["close-box-1"])
    assert "| 213 |" in table  # the paper's close-box-1 BO-PI2 return sits beside ours
