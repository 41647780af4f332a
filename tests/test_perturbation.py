"""Perturbation protocols (docs/algorithms.md §10.4): random directions of the paper's
magnitudes, drawn from the seed until the skill fails the physical test."""

import json
from pathlib import Path

import numpy as np
import pytest

from kflog.app.cli import main
from kflog.app.experiment.config import Case, ExperimentConfig
from kflog.app.experiment.worker import _perturbation
from kflog.errors import InputError
from kflog.execution import parse_perturbations
from kflog.execution.perturbation import (
    MAX_DRAWS,
    draw_failing,
    format_offsets,
    paper_offsets,
    random_offsets,
    resolve,
)
from kflog.skill import skill_from_json

GOLDEN = json.loads((Path(__file__).parent / "data" / "repair_558b771.json").read_text())


def test_random_offsets_keep_the_papers_keyframes_and_magnitudes():
    paper = paper_offsets("open-box-2")
    for draw in range(5):
        got = random_offsets(paper, seed=7, draw=draw)
        assert sorted(got) == sorted(paper)
        for k in paper:
            assert np.linalg.norm(got[k]) == pytest.approx(np.linalg.norm(paper[k]), rel=1e-12)


def test_random_offsets_are_seeded_and_differ_between_draws_and_seeds():
    paper = paper_offsets("close-box-1")
    a = random_offsets(paper, seed=3, draw=0)
    assert all(np.array_equal(a[k], random_offsets(paper, 3, 0)[k]) for k in a)
    assert not np.allclose(a[2], random_offsets(paper, 3, 1)[2])
    assert not np.allclose(a[2], random_offsets(paper, 4, 0)[2])


def test_random_directions_are_uniform_on_the_sphere():
    paper = {0: np.array([0.0, 0.0, 1.0])}
    dirs = np.array([random_offsets(paper, s, 0)[0] for s in range(4000)])
    # uniform on the sphere: mean ~ 0 and each coordinate's second moment ~ 1/3
    assert np.abs(dirs.mean(0)).max() < 0.05
    assert np.allclose((dirs ** 2).mean(0), 1 / 3, atol=0.03)


def test_the_perturb_text_round_trips_bit_for_bit():
    offsets = random_offsets(paper_offsets("open-box-2"), seed=11, draw=2)
    parsed = parse_perturbations(format_offsets(offsets))
    assert sorted(parsed) == sorted(offsets)
    for k in offsets:
        assert np.array_equal(parsed[k], offsets[k])


def test_draw_failing_takes_the_first_failing_draw_or_reports_none():
    paper = paper_offsets("open-drawer")
    seen: list[np.ndarray] = []

    def third_fails(offsets):
        seen.append(offsets[2])
        return len(seen) == 3

    drawn = draw_failing(paper, 5, third_fails)
    assert drawn.draws == 3
    assert np.array_equal(drawn.offsets[2], random_offsets(paper, 5, 2)[2])
    never = draw_failing(paper, 5, lambda _o: False)
    assert never.offsets is None and never.draws == MAX_DRAWS and never.text is None


def test_random_is_refused_on_a_robot_and_outside_the_simulation_tasks():
    skill = skill_from_json(GOLDEN["skill"], source="golden")
    with pytest.raises(InputError, match="physical test"):
        resolve("random", "open-box-2", skill, 0, width=80, height=60, robot=True)
    with pytest.raises(InputError, match="simulation task"):
        resolve("random", "my-lab-task", skill, 0, width=80, height=60)


@pytest.mark.slow
def test_execute_and_the_experiment_draw_the_same_failing_perturbation(tmp_path, capsys):
    """`kflog execute --perturb random` prints the first failing draw; the experiment's
    case preparation takes the same one, so a case can be reproduced by hand."""
    g = GOLDEN
    skill_path = tmp_path / "skill.json"
    skill_path.write_text(g["skill"])  # the skill file text, as kflog learn wrote it
    seed = int(g["seed"])
    code = main(["execute", str(skill_path), "--perturb", "random", "--seed", str(seed),
                 "--width", str(g["camera"][0]), "--height", str(g["camera"][1]), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 3 and out["task_success"] is False
    drawn = out["perturbation"]
    assert drawn["protocol"] == "random" and 1 <= drawn["draws"] <= MAX_DRAWS
    offsets = parse_perturbations(drawn["perturb"])
    paper = paper_offsets(g["task"])
    assert {k: round(float(np.linalg.norm(v)), 9) for k, v in offsets.items()} == {
        k: round(float(np.linalg.norm(v)), 9) for k, v in paper.items()}
    config = ExperimentConfig(tasks=(g["task"],), seeds=(seed,), perturbation="random",
                              camera_width=g["camera"][0], camera_height=g["camera"][1])
    meta = _perturbation(Case("expert", g["task"], seed), config, tmp_path)
    assert meta == {"perturb": drawn["perturb"], "perturbation_draws": drawn["draws"]}
