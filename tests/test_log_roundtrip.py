"""Round trip of every message type through LogWriter and LogReader (hypothesis)."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

import schemas as s
from kflog.log import LogReader, LogWriter, file_descriptor_set

FLOATS = st.floats(allow_nan=False, allow_infinity=False, width=64)
SMALL = st.floats(-1e6, 1e6, allow_nan=False)
#: Coordinates (m): anything within the workspace bound (schemas refuse the rest).
METRES = st.floats(-s.WORKSPACE_BOUND_M, s.WORKSPACE_BOUND_M, allow_nan=False)
NONNEG = st.integers(0, 2**62)
INTS = st.integers(-(2**62), 2**62)
TEXT = st.text(max_size=12)
LISTS = st.lists(FLOATS, max_size=6)


@st.composite
def quaternions(draw: st.DrawFn) -> list[float]:
    q = draw(st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4))
    n = math.sqrt(sum(c * c for c in q))
    if n < 1e-3:
        return [0.0, 0.0, 0.0, 1.0]
    return [c / n for c in q]


@st.composite
def probabilities(draw: st.DrawFn, max_size: int = 5) -> list[float]:
    w = draw(st.lists(st.floats(0.01, 1.0), min_size=1, max_size=max_size))
    return [v / sum(w) for v in w]


VEC3 = st.lists(METRES, min_size=3, max_size=3)
POSES = st.builds(s.Pose, position=VEC3, orientation=quaternions())
SUBGOALS = st.builds(s.SubgoalPair, start_state=NONNEG, end_state=NONNEG)
OPT_NONNEG = st.none() | NONNEG


@st.composite
def clouds(draw: st.DrawFn) -> s.PointCloud:
    n = draw(st.integers(0, 20))
    organised = n > 0 and draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    points = rng.normal(size=(n, 3)) * 10
    if organised:
        points[rng.random(n) < 0.3] = np.nan
    colors = rng.integers(0, 256, (n, 4)) if draw(st.booleans()) else None
    return s.PointCloud(
        frame_id=draw(TEXT), pose=draw(POSES), points=points, colors=colors,
        width=n if organised else 0, height=1 if organised else 0,
    )


@st.composite
def dbn_estimates(draw: st.DrawFn) -> s.DBNStateEstimate:
    k = draw(st.integers(0, 5))
    return s.DBNStateEstimate(
        source=draw(TEXT), keyframe_index=draw(OPT_NONNEG),
        action_belief=draw(probabilities()), goal_belief=draw(st.just([]) | probabilities()),
        viterbi_action=draw(st.lists(NONNEG, min_size=k, max_size=k)),
        viterbi_goal=draw(st.lists(NONNEG, min_size=k, max_size=k)),
        expected_goal=draw(st.lists(NONNEG, max_size=4)),
        log_likelihood=draw(st.none() | FLOATS),
    )


@st.composite
def rollouts(draw: st.DrawFn) -> s.Rollout:
    n = draw(st.none() | st.integers(0, 5))  # None: no candidates (PI2-ES-Cov, version 1)
    positions = (
        None if n is None
        else s.Matrix(rows=n, cols=3, data=draw(st.lists(METRES, min_size=3 * n, max_size=3 * n)))
    )
    return s.Rollout(
        episode=draw(NONNEG), rollout_index=draw(NONNEG), subgoal=draw(SUBGOALS),
        updated_state=draw(NONNEG), parameters=draw(st.lists(FLOATS, min_size=7, max_size=7)),
        commanded_poses=draw(st.lists(POSES, max_size=3)), return_value=draw(FLOATS),
        normalised_return=draw(st.none() | FLOATS), gp_mean=draw(st.none() | FLOATS),
        gp_std=draw(st.none() | st.floats(0, 1e9)), sampler=draw(TEXT),
        is_mean_rollout=draw(st.booleans()), start_time_ns=draw(NONNEG),
        end_time_ns=draw(NONNEG), candidate_positions=positions,
        candidate_scores=draw(st.lists(FLOATS, min_size=n or 0, max_size=n or 0)),
    )


@st.composite
def robot_executions(draw: st.DrawFn) -> s.RobotExecution:
    chunks = draw(st.lists(st.integers(0, 3), max_size=4))
    k = sum(chunks)
    means = draw(st.none() | st.integers(0, 3))
    return s.RobotExecution(
        episode=draw(NONNEG), rollout_index=draw(NONNEG), is_mean=draw(st.booleans()),
        reset_seed=draw(st.none() | NONNEG), start_episode=draw(st.none() | NONNEG),
        window_start=draw(st.integers(-1, 50)), window_end=draw(st.integers(-1, 50)),
        commanded=s.Matrix(rows=k, cols=7, data=draw(st.lists(FLOATS, min_size=7 * k,
                                                                max_size=7 * k))),
        chunk_sizes=chunks,
        means=None if means is None else s.Matrix(
            rows=means, cols=7, data=draw(st.lists(FLOATS, min_size=7 * means,
                                                   max_size=7 * means))),
        start_time_ns=draw(NONNEG), end_time_ns=draw(NONNEG),
        normalised_return=draw(FLOATS), task_success=draw(st.none() | st.booleans()),
        progress=draw(st.none() | FLOATS))


@st.composite
def repair_setups(draw: st.DrawFn) -> s.RepairSetup:
    return s.RepairSetup(
        method=draw(TEXT), sampler=draw(TEXT),
        settings=draw(st.lists(st.builds(s.Setting, name=TEXT, value=FLOATS), max_size=4)),
        rules=draw(TEXT), reset=draw(TEXT), seed=draw(NONNEG),
        rollouts_per_episode=draw(NONNEG), max_episodes=draw(NONNEG),
        perturbations=draw(st.lists(st.builds(
            s.KeyframeOffset, keyframe_index=NONNEG,
            offset=st.lists(FLOATS, min_size=3, max_size=3)), max_size=3)),
        skill_json=draw(st.text(max_size=200)), samples_per_keyframe=draw(FLOATS),
        linear_speed=draw(FLOATS), min_segment_s=draw(FLOATS), dwell_s=draw(FLOATS),
        sample_hz=draw(FLOATS), camera=draw(st.text(max_size=50)))


@st.composite
def policy_updates(draw: st.DrawFn) -> s.PolicyUpdate:
    d = draw(st.integers(1, 4))
    k = draw(st.integers(1, 4))
    mat = st.lists(SMALL, min_size=d * d, max_size=d * d).map(
        lambda v: s.Matrix(rows=d, cols=d, data=v)
    )
    return s.PolicyUpdate(
        episode=draw(NONNEG), subgoal=draw(SUBGOALS), updated_state=draw(NONNEG),
        old_mean=draw(st.lists(SMALL, min_size=d, max_size=d)),
        new_mean=draw(st.lists(SMALL, min_size=d, max_size=d)),
        old_covariance=draw(mat), new_covariance=draw(mat),
        weights=draw(probabilities(max_size=k).filter(lambda w: len(w) == k)),
        returns=draw(st.lists(SMALL, min_size=k, max_size=k)),
        rollout_indices=draw(st.lists(NONNEG, min_size=k, max_size=k)),
        h=draw(SMALL), covariance_floor=draw(SMALL),
    )


@st.composite
def ground_truths(draw: st.DrawFn) -> s.ObjectGroundTruth:
    names = draw(st.lists(TEXT, max_size=4))
    return s.ObjectGroundTruth(
        joint_names=names,
        joint_positions=draw(st.lists(FLOATS, min_size=len(names), max_size=len(names))),
        progress=draw(FLOATS), success=draw(st.booleans()),
    )


@st.composite
def joint_states(draw: st.DrawFn) -> s.JointState:
    names = draw(st.lists(TEXT, max_size=9))
    n = len(names)

    def values(optional: bool) -> list[float]:
        sizes = [0, n] if optional else [n]
        k = draw(st.sampled_from(sizes))
        return draw(st.lists(FLOATS, min_size=k, max_size=k))

    return s.JointState(names=names, positions=values(False), velocities=values(True),
                        efforts=values(True))


@st.composite
def raw_images(draw: st.DrawFn) -> s.RawImage:
    w, h = draw(st.integers(0, 6)), draw(st.integers(0, 5))
    step = 2 * w + draw(st.integers(0, 3))  # rows may be padded
    return s.RawImage(frame_id=draw(TEXT), width=w, height=h, image_encoding="16UC1",
                      step=step, data=draw(st.binary(min_size=step * h, max_size=step * h)))


UNIT = st.floats(0.0, 1.0)
RGBA = st.lists(UNIT, min_size=4, max_size=4)
SCENES = st.builds(s.SceneUpdate, entities=st.lists(st.builds(
    s.SceneEntity, id=TEXT, frame_id=TEXT,
    spheres=st.lists(st.builds(s.SphereMarker, pose=POSES, size=VEC3, color=RGBA), max_size=2),
    texts=st.lists(st.builds(s.TextMarker, pose=POSES, text=TEXT, font_size=SMALL, color=RGBA),
                   max_size=2)), max_size=3))


STRATEGIES: dict[type[s.KflogMessage], st.SearchStrategy] = {
    s.SessionInfo: st.builds(
        s.SessionInfo, kind=st.sampled_from(["demonstration", "learn", "replay"]), task=TEXT,
        object_name=TEXT, teacher=TEXT, seed=NONNEG, software_version=TEXT,
        frames=st.builds(s.FrameNames, world=TEXT, object=TEXT), demo_index=OPT_NONNEG,
        notes=TEXT,
    ),
    s.Keyframe: st.builds(
        s.Keyframe, index=NONNEG, pose=POSES, frame_id=TEXT, goal_features=LISTS, label=TEXT
    ),
    s.EndEffectorPose: st.builds(s.EndEffectorPose, frame_id=TEXT, pose=POSES),
    s.FrameTransform: st.builds(
        s.FrameTransform, parent_frame_id=TEXT, child_frame_id=TEXT,
        translation=st.lists(METRES, min_size=3, max_size=3), rotation=quaternions(),
    ),
    s.PointCloud: clouds(),
    s.GoalFeatures: st.builds(
        s.GoalFeatures, values=LISTS, encoder=TEXT, keyframe_index=OPT_NONNEG
    ),
    s.ObjectGroundTruth: ground_truths(),
    s.JointState: joint_states(),
    s.CompressedImage: st.builds(s.CompressedImage, frame_id=TEXT, format=TEXT,
                                 data=st.binary(max_size=64)),
    s.RawImage: raw_images(),
    s.CameraCalibration: st.builds(
        s.CameraCalibration, frame_id=TEXT, width=st.integers(0, 2**32 - 1),
        height=st.integers(0, 2**32 - 1), distortion_model=TEXT,
        D=st.lists(FLOATS, max_size=5), K=st.lists(FLOATS, min_size=9, max_size=9),
        R=st.lists(FLOATS, min_size=9, max_size=9), P=st.lists(FLOATS, min_size=12, max_size=12)),
    s.SceneUpdate: SCENES,
    s.DBNStateEstimate: dbn_estimates(),
    s.StepReward: st.builds(
        s.StepReward, episode=NONNEG, rollout=NONNEG, step=NONNEG, reward=FLOATS,
        goal_belief=st.just([]) | probabilities(),
    ),
    s.Rollout: rollouts(),
    s.PolicyUpdate: policy_updates(),
    s.SubgoalFailure: st.builds(
        s.SubgoalFailure, episode=NONNEG, keyframe_index=NONNEG, subgoal=SUBGOALS,
        expected_goal_state=NONNEG, observed_goal_state=NONNEG,
    ),
    s.EpisodeSummary: st.builds(
        s.EpisodeSummary, episode=NONNEG, subgoal=SUBGOALS, updated_state=NONNEG,
        mean_return=FLOATS, best_rollout_return=FLOATS, subgoal_success=st.booleans(),
        skill_success=st.booleans(), euclidean_displacement=FLOATS, angular_displacement=FLOATS,
    ),
    s.ModelSnapshot: st.builds(
        s.ModelSnapshot, after_episode=st.integers(-1, 2**62), skill_json=st.text(max_size=200)
    ),
    s.RobotExecution: robot_executions(),
    s.RepairSetup: repair_setups(),
}


def assert_same(a: object, b: object, where: str = "") -> None:
    """Equal, with floats equal up to the last bits a quaternion renormalisation changes."""
    if isinstance(a, BaseModel):
        assert type(a) is type(b), where
        assert_same(a.__dict__, b.__dict__, where)
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and not isinstance(a, bool):
        assert type(b) is float and math.isclose(a, b, rel_tol=1e-14, abs_tol=1e-300), where
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


def test_every_registered_model_has_a_strategy():
    assert set(STRATEGIES) == set(s.REGISTRY.values())


def test_descriptor_is_derived_from_the_model():
    fds = file_descriptor_set(s.Rollout)
    (f,) = fds.file
    assert [m.name for m in f.message_type] == ["Rollout", "SubgoalPair", "Pose", "Matrix"]
    fields = {x.name: x for x in f.message_type[0].field}
    assert list(fields) == list(s.Rollout.model_fields)
    assert fields["gp_mean"].proto3_optional and not fields["sampler"].proto3_optional
    # version 2 appended the candidates: existing field numbers are unchanged
    assert [fields[n].number for n in ("end_time_ns", "candidate_positions",
                                       "candidate_scores")] == [14, 15, 16]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.fixed_dictionaries({m: st.lists(strat, min_size=1, max_size=2) for m, strat in
                              STRATEGIES.items()}),
       st.sampled_from([(True, 0), (True, 2), (False, 0)]))  # (threaded, compress_threads)
def test_round_trip_every_message_type(batches, mode):
    threaded, compress_threads = mode
    written = []
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "rt.mcap"
        with LogWriter(path, threaded=threaded, compress_threads=compress_threads) as w:
            t = 0
            for model, msgs in batches.items():
                for m in msgs:
                    t += 1
                    w.write(f"/t/{model.__name__}", m, t)
                    written.append((f"/t/{model.__name__}", t, m))
        got = list(LogReader(path).messages())
    assert len(got) == len(written)
    for (topic, t, m), g in zip(written, got, strict=True):
        assert (g.topic, g.log_time_ns, type(g.message)) == (topic, t, type(m))
        assert_same(m, g.message, topic)
