"""The shared executor on a robot that is not the simulator: chunks, perturbations, K."""

import numpy as np
import pytest

from kflog.errors import InputError
from kflog.execution import parse_perturbations, run_chunks
from kflog.robot import Execution, Robot


class LineRobot:
    """A robot without a simulator: it moves its tool in straight 10 Hz steps of 1 cm
    and stops 2 cm short of any pose below z = 0 (a table). No ground truth."""

    def __init__(self) -> None:
        self.pose = np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0])
        self.t = 0

    def _sample(self, rec: list) -> None:
        rec.append((self.t, self.pose.copy()))

    def execute(self, poses, *, capture_clouds=True, capture_keyframe_clouds=True):
        rec: list = []
        self._sample(rec)
        kf, kf_pose = [], []
        for goal in np.asarray(poses, dtype=float):
            target = goal.copy()
            target[2] = max(target[2], 0.02)  # the table stops it
            n = max(1, int(np.ceil(np.linalg.norm(target[:3] - self.pose[:3]) / 0.01)))
            start = self.pose.copy()
            for i in range(1, n + 1):
                self.pose = start + (target - start) * i / n
                self.t += 100_000_000
                self._sample(rec)
            kf.append(len(rec) - 1)
            kf_pose.append(self.pose.copy())
        cloud = np.zeros((4, 3), dtype=np.float32)
        return Execution(
            t_ns=np.array([t for t, _ in rec], dtype=np.int64),
            ee_pose=np.array([p for _, p in rec]),
            clouds=[cloud] * len(rec) if capture_clouds else [], ground_truth=[],
            keyframe_sample=np.array(kf, dtype=np.int64),
            keyframe_clouds=[cloud] * len(kf) if capture_keyframe_clouds else [],
            keyframe_ee_pose=np.array(kf_pose), commanded=np.asarray(poses, dtype=float))

    def ee_pose(self):
        return self.pose.copy()

    def object_cloud(self):
        return np.zeros((4, 3), dtype=np.float32)


def _recorded_skill():
    """The open-box-2 skill of the run recorded at 558b771 (tests/data)."""
    import json
    from pathlib import Path

    from kflog.skill import skill_from_json

    data = json.loads((Path(__file__).parent / "data" / "repair_558b771.json").read_text())
    return skill_from_json(data["skill"])


def _poses(*zs):
    return np.array([[0.1 * i, 0.0, z, 0.0, 0.0, 0.0, 1.0] for i, z in enumerate(zs, 1)])


def test_chunks_join_into_one_execution_from_the_reached_poses():
    assert isinstance(LineRobot(), Robot)
    poses = _poses(0.2, -0.05, 0.2)  # the second pose is below the table
    one = LineRobot().execute(poses)
    robot = LineRobot()
    calls = []
    ex = run_chunks(robot, [p[None] for p in poses], after_chunk=lambda: calls.append(1))
    assert len(calls) == 3
    # the same motion as one execution here (this robot always starts from where it is)
    np.testing.assert_array_equal(ex.ee_pose, one.ee_pose)
    np.testing.assert_array_equal(ex.t_ns, one.t_ns)
    np.testing.assert_array_equal(ex.keyframe_sample, one.keyframe_sample)
    assert np.all(np.diff(ex.t_ns) > 0)  # the repeated first sample of each chunk dropped
    assert len(ex.clouds) == len(ex.t_ns) and len(ex.keyframe_clouds) == 3
    np.testing.assert_array_equal(ex.commanded, poses)
    np.testing.assert_allclose(ex.keyframe_ee_pose[1, 2], 0.02)  # stopped short
    assert ex.final_ground_truth is None  # a real robot has no ground truth


def test_chunks_without_clouds():
    ex = run_chunks(LineRobot(), [_poses(0.2), _poses(0.1, 0.2)], capture_clouds=False,
                    capture_keyframe_clouds=False)
    assert ex.clouds == [] and ex.keyframe_clouds == [] and len(ex.keyframe_sample) == 3


def test_perturbation_keyframes_are_numbered_from_one():
    got = parse_perturbations("3:0,0,0.09;4:0,0,0.06")
    assert sorted(got) == [2, 3]
    np.testing.assert_array_equal(got[2], [0, 0, 0.09])
    with pytest.raises(InputError, match="1-based"):
        parse_perturbations("three:0,0,0.09")
    with pytest.raises(InputError, match="K >= 1"):
        parse_perturbations("0:0,0,0.09")


def test_a_keyframe_given_twice_is_refused():
    with pytest.raises(InputError, match="keyframe 3 twice"):
        parse_perturbations("3:0,0,0.09;3:0,0,0.01")


def test_prepare_perturbs_a_copy_and_refuses_another_task():
    from kflog.execution import prepare

    skill = _recorded_skill()
    before = skill.dbn.means_action_.copy()
    ready = prepare(skill, {1: np.array([0.0, 0.0, 0.05])}, task=skill.task)
    np.testing.assert_array_equal(skill.dbn.means_action_, before)  # the caller's skill
    state = int(skill.trajectory().action_states[1])
    assert ready.means[state, 2] == pytest.approx(before[state, 2] + 0.05)
    moved = np.flatnonzero(np.any(ready.means != before, axis=1))
    assert list(moved) == [state]
    with pytest.raises(InputError, match="learned for 'open-box-2', not 'close-box-1'"):
        prepare(skill, None, task="close-box-1")
    with pytest.raises(InputError, match="keyframe 99 is outside"):
        prepare(skill, {98: np.zeros(3)})


def test_a_skill_runs_and_is_judged_on_a_robot_that_is_not_the_simulator():
    from kflog.execution import prepare

    ready = prepare(_recorded_skill())
    run, judged = ready.executor.run_means(LineRobot(), ready.means)
    m = len(ready.executor.action_states)
    assert len(run.kf_sample) == m and run.features.shape[0] == len(run.t_ns)
    assert run.rewards.shape == (len(run.t_ns),) and np.all(np.isfinite(run.rewards))
    assert not run.task_success and run.progress == 0.0  # no ground truth on this robot
    assert judged.decoded_goal.shape == (m,) and judged.poses.shape == (m, 7)
    # the object never moves (its cloud is constant): Alg. 1 must see failed sub-goals
    assert not judged.assessment.success and judged.assessment.pairs
