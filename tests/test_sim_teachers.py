"""Keyframe teachers and the paper's perturbations."""

from __future__ import annotations

import numpy as np
import pytest

from kflog.sim import PAPER_PERTURBATIONS, TASKS, expert_keyframes, naive_keyframes, perturb


@pytest.mark.parametrize("task", list(TASKS))
def test_expert_is_close_to_nominal_and_deterministic(task):
    poses, labels = expert_keyframes(task, np.random.default_rng(4))
    nominal = TASKS[task].keyframes
    assert poses.shape == nominal.shape and labels == list(TASKS[task].labels)
    err = np.linalg.norm(poses[:, :3] - nominal[:, :3], axis=1)
    assert err.max() < 0.03 and err.mean() > 0.001  # ~5 mm per axis, never exact
    np.testing.assert_allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0)
    again, _ = expert_keyframes(task, np.random.default_rng(4))
    np.testing.assert_array_equal(poses, again)
    other, _ = expert_keyframes(task, np.random.default_rng(5))
    assert not np.array_equal(poses, other)


def test_naive_is_noisier_and_sometimes_misses_or_adds_a_keyframe():
    task = "close-box-2"
    nominal = TASKS[task].keyframes
    lengths, errs = set(), []
    for seed in range(40):
        poses, labels = naive_keyframes(task, np.random.default_rng(seed))
        assert len(poses) == len(labels)
        lengths.add(len(poses))
        if len(poses) == len(nominal) and "extra" not in labels:
            errs.append(np.linalg.norm(poses[:, :3] - nominal[:, :3], axis=1).mean())
    assert {len(nominal) - 1, len(nominal), len(nominal) + 1} <= lengths
    assert np.mean(errs) > 0.015  # vs ~0.008 for the expert


def test_paper_perturbations_match_the_paper_magnitudes():
    # docs/algorithms.md §10.4 (cm, 1-based keyframes): close box 1: 3, 4 by 9, 6; close
    # box 2: 3, 4 by 10.2, 14; open box 2: 2, 4 by 5, 10.4; open drawer: 3 by 9.8.
    expected = {"close-box-1": {2: 9.0, 3: 6.0}, "close-box-2": {2: 10.2, 3: 14.0},
                "open-box-2": {1: 5.0, 3: 10.4}, "open-drawer": {2: 9.8}}
    for task, per in expected.items():
        pert = PAPER_PERTURBATIONS[task]
        got = {i: round(float(np.linalg.norm(off)) * 100, 3) for i, off in pert}
        assert got == per


def test_perturb_offsets_positions_only_and_checks_indices():
    poses, _ = expert_keyframes("open-drawer", np.random.default_rng(0))
    out = perturb(poses, PAPER_PERTURBATIONS["open-drawer"])
    diff = out - poses
    np.testing.assert_allclose(diff[2, :3], PAPER_PERTURBATIONS["open-drawer"][0][1])
    assert np.count_nonzero(np.delete(diff, 2, axis=0)) == 0 and np.all(diff[:, 3:] == 0)
    with pytest.raises(IndexError, match="keyframe 10"):
        perturb(poses, [(9, np.zeros(3))])
