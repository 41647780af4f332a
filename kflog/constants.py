"""Names shared across kflog: topics, frames, rates. Times are integer nanoseconds."""

from __future__ import annotations

from enum import StrEnum


class Topic(StrEnum):
    """Every topic kflog writes. The README's topic table lists schema, units and rate."""

    SESSION = "/kflog/session"
    KEYFRAME = "/demo/keyframe"
    KEYFRAME_CLOUD = "/demo/keyframe_cloud"
    EE_POSE = "/robot/ee_pose"
    OBJECT_CLOUD = "/camera/object_cloud"
    GOAL_FEATURES = "/perception/goal_features"
    GROUND_TRUTH = "/sim/ground_truth"
    TF = "/tf"
    DBN_ESTIMATE = "/dbn/estimate"
    STEP_REWARD = "/reward/step"
    ROLLOUT = "/policy/rollout"
    POLICY_UPDATE = "/policy/update"
    SUBGOAL_FAILURE = "/policy/subgoal_failure"
    EPISODE_SUMMARY = "/policy/episode"
    MODEL_SNAPSHOT = "/model/snapshot"


class Frame(StrEnum):
    """Coordinate frame names."""

    WORLD = "world"
    OBJECT = "object"
    END_EFFECTOR = "panda_hand"
    CAMERA = "camera"


#: Rate of the end-effector, cloud, goal-feature and ground-truth streams while executing.
STREAM_HZ = 10.0
STREAM_PERIOD_NS = int(1e9 / STREAM_HZ)

#: MCAP metadata record holding the SessionInfo as JSON.
SESSION_METADATA = "kflog.session"

#: MCAP profile and library string written by kflog.
MCAP_PROFILE = ""
