"""``kflog compare``: the pre-registered tests of results folders, re-scored from their runs."""

import json

import pytest

from kflog.app.cli import main
from kflog.app.experiment.config import Case, ExperimentConfig
from kflog.app.experiment.report import write_report
from kflog.errors import InputError


def _write_sweep(out, outcomes, methods=("bo-pi2", "pi2-es-cov"), rules="kflog"):
    """A results folder whose case s gives each method's first passing episode
    (None: never) from ``outcomes[s][method]``."""
    config = ExperimentConfig(tasks=("close-box-1",), seeds=tuple(range(len(outcomes))),
                              methods=tuple(methods), rules=rules)
    out.mkdir()
    (out / "config.json").write_text(config.to_json())
    for seed, per_method in enumerate(outcomes):
        d = Case("expert", "close-box-1", seed).directory(out)
        d.mkdir(parents=True)
        (d / "case.json").write_text(json.dumps({"case": f"close-box-1/s{seed:03d}",
                                                 "excluded": False}))
        for m in methods:
            first = per_method[m]
            episodes = 8 if first is None else first
            per = [False] * episodes + [first is not None]
            run = {"case": f"close-box-1/s{seed:03d}", "task": "close-box-1", "method": m,
                   "success": first is not None, "episodes": episodes, "final_return": 200.0,
                   "task_success_per_episode": per, "initial_pairs": [[2, 3]],
                   "returns_per_episode": [200.0] * episodes, "seed": seed}
            (d / f"{m}.json").write_text(json.dumps(run))
    write_report(out, config, "kflog experiment", 1.0, [])
    return out


OUTCOMES = [{"bo-pi2": 1, "pi2-es-cov": 3}, {"bo-pi2": 2, "pi2-es-cov": None},
            {"bo-pi2": 2, "pi2-es-cov": 2}, {"bo-pi2": 1, "pi2-es-cov": 4},
            {"bo-pi2": 3, "pi2-es-cov": 2}]


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_compare_one_folder_matches_its_report(tmp_path, capsys):
    out = _write_sweep(tmp_path / "a", OUTCOMES)
    got = _json(capsys, ["compare", str(out), "--json"])
    report = json.loads((out / "results.json").read_text())["tests"]
    assert got["tests"] == report
    (t,) = got["tests"]
    assert (t["a"], t["b"], t["n"]) == ("bo-pi2", "pi2-es-cov", 5)
    assert t["a_values"] == [8, 15, 15, 8, 22] and t["b_values"][1] == 1 + 8 * 7 + 1
    assert (t["a_ahead"], t["tied"], t["a_behind"]) == (3, 1, 1)
    assert main(["compare", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| a/expert | bo-pi2 | pi2-es-cov | 5 |" in text
    assert "bo-pi2 ahead on 3, tied on 1, behind on 1 cases against pi2-es-cov" in text


def test_compare_two_folders_case_by_case_and_within_under_one_holm(tmp_path, capsys):
    a = _write_sweep(tmp_path / "kflog", OUTCOMES)
    swapped = [{"bo-pi2": o["pi2-es-cov"], "pi2-es-cov": o["bo-pi2"]} for o in OUTCOMES]
    b = _write_sweep(tmp_path / "paper", swapped, rules="paper")
    got = _json(capsys, ["compare", str(a), str(b), "--json"])
    assert [(t["a"], t["b"]) for t in got["tests"]] == [
        ("kflog/expert:bo-pi2", "paper/expert:bo-pi2"),
        ("kflog/expert:pi2-es-cov", "paper/expert:pi2-es-cov")]
    assert got["tests"][0]["a_values"] == got["tests"][1]["b_values"]
    only = _json(capsys, ["compare", str(a), str(b), "--json", "--methods", "pi2-es-cov"])
    assert len(only["tests"]) == 1
    within = _json(capsys, ["compare", "--within", str(a), str(b), "--json"])["tests"]
    assert [t["sweep"] for t in within] == ["kflog/expert", "paper/expert"]
    ps = sorted(t["p"] for t in within)  # Holm over both: m = 2
    assert sorted(t["p_holm"] for t in within) == pytest.approx(
        [min(1, 2 * ps[0]), min(1, max(2 * ps[0], ps[1]))])


def test_compare_power_and_errors(tmp_path, capsys):
    out = _write_sweep(tmp_path / "a", OUTCOMES)
    got = _json(capsys, ["compare", str(out), "--power", "--json"])
    (plan,) = got["power"]
    assert plan["pilot_n"] == 5 and plan["n"] >= 2 and 0.0 <= plan["simulated_power"] <= 1.0
    assert main(["compare", str(out), "--power"]) == 0
    assert "paired cases to detect 20% of pi2-es-cov's mean" in capsys.readouterr().out
    assert main(["compare", str(tmp_path / "missing")]) == 1  # reported, not raised
    assert "no such results folder" in capsys.readouterr().err
    from kflog.app.cli.cmd_compare import collect_tests

    with pytest.raises(InputError, match="share no method"):
        other = _write_sweep(tmp_path / "c", [{"random": 1}] * 2, methods=("random",))
        collect_tests([out, other], None, within=False)
    single = _write_sweep(tmp_path / "one", [{"cma-es": 1}] * 2, methods=("cma-es",))
    assert main(["compare", str(single)]) == 1
    assert "nothing to compare" in capsys.readouterr().err
