"""`rerun mcap convert` decodes every kflog channel without kflog's help."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import schemas as s
from kflog.constants import Topic
from kflog.log import LogWriter

RERUN = Path(sys.executable).with_name("rerun")


def _kflog_log(path: Path, make_cloud) -> dict[str, str]:
    """Write one message of every type; return topic -> schema name."""
    pose = s.Pose(position=[0.1, 0.2, 0.3], orientation=[0, 0, 0, 1])
    sub = s.SubgoalPair(start_state=0, end_state=1)
    cov = s.Matrix.from_array(np.eye(2))
    msgs = {
        Topic.KEYFRAME: s.Keyframe(index=0, pose=pose, goal_features=[1.0]),
        Topic.EE_POSE: s.EndEffectorPose(pose=pose),
        Topic.TF: s.FrameTransform(
            parent_frame_id="world", child_frame_id="object", translation=[0, 0, 1],
            rotation=[0, 0, 0, 1],
        ),
        Topic.OBJECT_CLOUD: make_cloud(40, organised=True),
        Topic.GOAL_FEATURES: s.GoalFeatures(values=[0.5]),
        Topic.GROUND_TRUTH: s.ObjectGroundTruth(
            joint_names=["lid"], joint_positions=[0.2], progress=0.1, success=False
        ),
        Topic.DBN_ESTIMATE: s.DBNStateEstimate(action_belief=[0.5, 0.5]),
        Topic.STEP_REWARD: s.StepReward(episode=0, rollout=0, step=0, reward=1.0),
        Topic.ROLLOUT: s.Rollout(
            episode=0, rollout_index=0, subgoal=sub, updated_state=1, parameters=[0.0] * 7,
            return_value=1.0, sampler="bo", gp_mean=0.3,
        ),
        Topic.POLICY_UPDATE: s.PolicyUpdate(
            episode=0, subgoal=sub, updated_state=1, old_mean=[0, 0], new_mean=[1, 1],
            old_covariance=cov, new_covariance=cov, weights=[1.0], returns=[1.0],
            rollout_indices=[0],
        ),
        Topic.SUBGOAL_FAILURE: s.SubgoalFailure(
            episode=0, keyframe_index=1, subgoal=sub, expected_goal_state=1, observed_goal_state=0
        ),
        Topic.EPISODE_SUMMARY: s.EpisodeSummary(
            episode=0, subgoal=sub, updated_state=1, mean_return=1.0, best_rollout_return=2.0,
            subgoal_success=True, skill_success=False,
        ),
        Topic.MODEL_SNAPSHOT: s.ModelSnapshot(skill_json="{}"),
    }
    session = s.SessionInfo(task="t", object_name="o", software_version="x")
    with LogWriter(path, session=session, fsync=False) as w:
        for i, (topic, m) in enumerate(msgs.items()):
            w.write(topic, m, 1_000_000 * (i + 1))
    names = {str(t): type(m).schema_name for t, m in msgs.items()}
    names[str(Topic.SESSION)] = s.SessionInfo.schema_name
    return names


@pytest.mark.skipif(not RERUN.exists() and shutil.which("rerun") is None, reason="no rerun CLI")
def test_rerun_converts_every_kflog_topic(tmp_path, make_cloud):
    from rerun.chunk import RrdReader

    log, rrd = tmp_path / "log.mcap", tmp_path / "log.rrd"
    names = _kflog_log(log, make_cloud)
    exe = str(RERUN) if RERUN.exists() else "rerun"
    env = {**os.environ, "RERUN_ANALYTICS": "false"}
    subprocess.run(
        [exe, "mcap", "convert", str(log), "-o", str(rrd)], check=True, capture_output=True,
        env=env, timeout=120,
    )
    columns: dict[str, dict[str, object]] = {}
    for chunk in RrdReader(rrd).store().stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        cols = columns.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            cols[name] = batch.column(name)[0].as_py()
    assert len(columns[Topic.OBJECT_CLOUD]["Points3D:positions"]) == 40
    assert len(columns[Topic.OBJECT_CLOUD]["Points3D:colors"]) == 40
    assert "Transform3D:translation" in columns[Topic.TF]
    assert "InstancePoses3D:translations" in columns[Topic.EE_POSE]
    for topic, schema in names.items():
        if schema.startswith("kflog."):
            (decoded,) = columns[topic][f"{schema}:message"]
            assert set(decoded) == set(s.REGISTRY[schema].model_fields), topic
    assert columns[Topic.ROLLOUT][f"{s.Rollout.schema_name}:message"][0]["gp_mean"] == 0.3
