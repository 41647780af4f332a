"""Synthetic kflog sessions for tests and screenshots (deterministic for a seed).

They exercise every message type the viewer shows; real sessions come from
``kflog record`` / ``kflog improve``. The "object" is a box whose lid closes as progress
goes from 0 to 1. A test fixture, not product code: tests import it as
``synthetic_logs`` (pytest puts tests/ on ``sys.path``); ``benchmarks/bench_view.py`` and
``scripts/screenshot_logs.py`` add the tests folder to ``sys.path`` themselves.
"""

from __future__ import annotations

import json
from collections.abc import Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from kflog.constants import STREAM_PERIOD_NS, Topic
from schemas import (
    DBNStateEstimate,
    EndEffectorPose,
    EpisodeSummary,
    FrameTransform,
    GoalFeatures,
    Keyframe,
    Matrix,
    ModelSnapshot,
    ObjectGroundTruth,
    PointCloud,
    PolicyUpdate,
    Pose,
    Rollout,
    SessionInfo,
    StepReward,
    SubgoalFailure,
    SubgoalPair,
)

Triple = tuple[str, int, object]
KEYFRAMES = np.array(
    [[0.00, -0.20, 0.25], [0.00, -0.12, 0.16], [0.00, -0.05, 0.12], [0.00, 0.02, 0.13],
     [0.00, 0.08, 0.10]]
)  # fmt: skip
DOWN = Rotation.from_euler("x", 180, degrees=True)


def box_cloud(progress: float, rng: np.random.Generator, n: int = 600) -> np.ndarray:
    """Points (n, 3) of a 0.2 m box (object frame) with its lid at ``progress`` closed."""
    body = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.1], (n // 2, 3))
    body[np.arange(body.shape[0]) % 2 == 0, 0] = rng.choice([-0.1, 0.1], (body.shape[0] + 1) // 2)
    angle = (1.0 - progress) * np.pi / 2  # open lid stands up
    u = rng.uniform(0, 0.2, n - n // 2)
    v = rng.uniform(-0.1, 0.1, n - n // 2)
    lid = np.stack([v, -0.1 + u * np.cos(angle), 0.1 + u * np.sin(angle)], axis=1)
    return np.concatenate([body, lid]).astype(np.float32)


def _pose(xyz: np.ndarray, rot: Rotation = DOWN) -> Pose:
    return Pose(position=[float(v) for v in xyz], orientation=[float(v) for v in rot.as_quat()])


def _segment(a: np.ndarray, b: np.ndarray, steps: int) -> np.ndarray:
    return a + (b - a) * np.linspace(0, 1, steps, endpoint=False)[:, None]


def _stream(
    t0: int, path: np.ndarray, progress: np.ndarray, rng: np.random.Generator
) -> Iterator[Triple]:
    """10 Hz ee poses, clouds, goal features and ground truth along ``path`` (n, 3)."""
    for i, (xyz, p) in enumerate(zip(path, progress, strict=True)):
        t = t0 + i * STREAM_PERIOD_NS
        yield Topic.EE_POSE, t, EndEffectorPose(pose=_pose(xyz))
        if i % 2 == 0:
            yield Topic.OBJECT_CLOUD, t, PointCloud(frame_id="object", points=box_cloud(p, rng))
        feats = [float(p), float(1 - p), *rng.normal(0, 0.02, 6).tolist()]
        yield Topic.GOAL_FEATURES, t, GoalFeatures(values=feats, encoder="synthetic")
        yield (
            Topic.GROUND_TRUTH,
            t,
            ObjectGroundTruth(
                joint_names=["lid"],
                joint_positions=[float((1 - p) * np.pi / 2)],
                progress=float(p),
                success=bool(p > 0.95),
            ),
        )


def _session(kind: str, seed: int) -> SessionInfo:
    return SessionInfo(
        kind=kind,
        task="close-box-1",
        object_name="box1",
        seed=seed,
        software_version="synthetic",
        teacher="synthetic",
    )


def demonstration(seed: int = 0, steps_per_segment: int = 10) -> list[Triple]:
    """A demonstration: 5 keyframes, 10 Hz stream between them, the lid closing."""
    rng = np.random.default_rng(seed)
    out: list[Triple] = [(Topic.SESSION, 0, _session("demonstration", seed))]
    out.append(
        (
            Topic.TF,
            0,
            FrameTransform(
                parent_frame_id="world",
                child_frame_id="object",
                translation=[0.5, 0.0, 0.0],
                rotation=[0.0, 0.0, 0.0, 1.0],
            ),
        )
    )
    kf = KEYFRAMES + rng.normal(0, 0.003, KEYFRAMES.shape)
    path = np.concatenate(
        [_segment(kf[i], kf[i + 1], steps_per_segment) for i in range(len(kf) - 1)] + [kf[-1:]]
    )
    progress = np.clip((np.arange(len(path)) / (len(path) - 1) - 0.3) / 0.6, 0, 1)
    out.extend(_stream(STREAM_PERIOD_NS, path, progress, rng))
    for i, xyz in enumerate(kf):
        t = STREAM_PERIOD_NS * (1 + i * steps_per_segment)
        out.append((Topic.KEYFRAME, t, Keyframe(index=i, pose=_pose(xyz), label=f"k{i}")))
    return out


def skill_json(means: np.ndarray, stds: float = 0.01) -> str:
    """A minimal skill JSON with the DBN's action emissions (means (l_A, 7))."""
    covs = np.tile(np.diag([stds**2] * 3 + [1e-3] * 4), (len(means), 1, 1))
    return json.dumps({"dbn": {"means_action_": means.tolist(), "covars_action_": covs.tolist()}})


SUBGOAL = SubgoalPair(start_state=2, end_state=3)
#: The repaired state's true (unperturbed) position.
TARGET = KEYFRAMES[3]


def _return(theta: np.ndarray, gain: float) -> float:
    """Normalised return [0, 250] of a candidate position: falls off with its error."""
    return float(250 * np.exp(-np.linalg.norm(theta - TARGET) / (0.03 * gain)))


def _failure(t: int, episode: int) -> Triple:
    return (
        Topic.SUBGOAL_FAILURE,
        t,
        SubgoalFailure(
            episode=episode,
            keyframe_index=3,
            subgoal=SUBGOAL,
            expected_goal_state=2,
            observed_goal_state=1,
        ),
    )


def _rollout(
    t: int,
    ep: int,
    k: int,
    theta: np.ndarray,
    start_xyz: np.ndarray,
    sampler: str,
    gain: float,
    rng: np.random.Generator,
) -> tuple[list[Triple], int, float]:
    """One rollout's stream, step rewards and Rollout message; returns (triples, t, R)."""
    ret = _return(theta, gain)
    err = float(np.linalg.norm(theta - TARGET))
    seg = np.concatenate([_segment(start_xyz, theta, 8), theta[None]])
    progress = np.linspace(0.3, 1 - min(err / 0.1, 0.7), len(seg))
    out = list(_stream(t, seg, progress, rng))
    for j, p in enumerate(progress):
        b = np.array([1 - p, p, 0.0, 0.0]) * 0.9 + 0.025
        step = StepReward(
            episode=ep, rollout=k, step=j, reward=float(p), goal_belief=(b / b.sum()).tolist()
        )
        out.append((Topic.STEP_REWARD, t + j * STREAM_PERIOD_NS, step))
    end = t + len(seg) * STREAM_PERIOD_NS
    out.append(
        (
            Topic.ROLLOUT,
            end,
            Rollout(
                episode=ep,
                rollout_index=k,
                subgoal=SUBGOAL,
                updated_state=3,
                parameters=[*theta.tolist(), *DOWN.as_quat().tolist()],
                commanded_poses=[_pose(theta)],
                return_value=ret / 25,
                normalised_return=ret,
                sampler=sampler,
                start_time_ns=t,
                end_time_ns=end,
            ),
        )
    )
    return out, end, ret


def _update(
    t: int, ep: int, mean: np.ndarray, cov: np.ndarray, thetas: np.ndarray, rets: list[float]
) -> tuple[Triple, np.ndarray, np.ndarray]:
    """The PI2-ES-Cov update of docs/algorithms.md §7 on the episode's rollouts."""
    r = np.asarray(rets)
    w = np.exp(10 * (r - r.min()) / (np.ptp(r) or 1.0))
    w /= w.sum()
    d = thetas - mean
    new_mean, new_cov = w @ thetas, (w[:, None] * d).T @ d + np.eye(3) * 1e-6
    msg = PolicyUpdate(
        episode=ep,
        subgoal=SUBGOAL,
        updated_state=3,
        old_mean=mean.tolist(),
        new_mean=new_mean.tolist(),
        old_covariance=Matrix.from_array(cov),
        new_covariance=Matrix.from_array(new_cov),
        weights=w.tolist(),
        returns=list(rets),
        rollout_indices=list(range(len(rets))),
    )
    return (Topic.POLICY_UPDATE, t, msg), new_mean, new_cov


def improve(
    seed: int = 0,
    sampler: str = "bo-pi2",
    episodes: int = 4,
    rollouts: int = 4,
    gain: float = 1.0,
) -> list[Triple]:
    """A repair run: state 3 perturbed by 9 cm, sub-goal 2 -> 3 repaired over ``episodes``."""
    rng = np.random.default_rng(seed)
    means = np.concatenate([KEYFRAMES, np.tile(DOWN.as_quat(), (5, 1))], axis=1)
    means[3, 1] -= 0.09
    t = STREAM_PERIOD_NS
    estimate = DBNStateEstimate(
        source="initial assessment",
        viterbi_action=[0, 1, 2, 3, 4],
        viterbi_goal=[0, 0, 1, 1, 1],
        expected_goal=[0, 0, 1, 2, 3],
        goal_belief=[0.1, 0.8, 0.05, 0.05],
    )
    out: list[Triple] = [
        (Topic.SESSION, 0, _session("improve", seed)),
        (Topic.MODEL_SNAPSHOT, 0, ModelSnapshot(after_episode=-1, skill_json=skill_json(means))),
        (Topic.DBN_ESTIMATE, t, estimate),
        _failure(t, 0),
    ]
    mean, cov = means[3, :3].copy(), np.eye(3) * 0.05**2
    for ep in range(episodes):
        thetas, rets = [], []
        for k in range(rollouts):
            theta = rng.multivariate_normal(mean, cov)
            trips, t, ret = _rollout(t, ep, k, theta, means[2, :3], sampler, gain, rng)
            out += trips
            thetas.append(theta)
            rets.append(ret)
        update, mean, cov = _update(t, ep, mean, cov, np.asarray(thetas), rets)
        means[3, :3] = mean
        mean_ret = _return(mean, gain)
        ok = mean_ret > 150
        summary = EpisodeSummary(
            episode=ep,
            subgoal=SUBGOAL,
            updated_state=3,
            mean_return=mean_ret,
            best_rollout_return=max(rets),
            subgoal_success=ok,
            skill_success=ok,
            euclidean_displacement=float(np.linalg.norm(mean - TARGET + [0, 0.09, 0])),
        )
        out += [
            update,
            (Topic.EPISODE_SUMMARY, t, summary),
            (
                Topic.MODEL_SNAPSHOT,
                t,
                ModelSnapshot(after_episode=ep, skill_json=skill_json(means)),
            ),
        ]
        if not ok:
            out.append(_failure(t, ep + 1))
        t += STREAM_PERIOD_NS
    return out


def write_log(path, triples: list[Triple]):
    """Write ``triples`` (topic, time, message) to the MCAP log ``path``, in time order, with
    their SessionInfo as the log's session; return ``path``."""
    from kflog.log import LogWriter

    session = next(m for _, _, m in triples if isinstance(m, SessionInfo))
    with LogWriter(path, session=session, threaded=False, fsync=False) as w:
        for topic, t, msg in sorted(triples, key=lambda x: x[1]):
            if not isinstance(msg, SessionInfo):
                w.write(topic, msg, t)
    return path
