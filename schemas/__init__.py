"""kflog's log format: one pydantic model per message type.

``REGISTRY`` maps each MCAP schema name to its model. kflog's own messages get a
protobuf description derived from the model at run time (``kflog.log``); poses,
transforms and point clouds use the Foxglove well-known schemas.
"""

from schemas._types import (
    QUAT_TOL,
    WORKSPACE_BOUND_M,
    Finite,
    KflogMessage,
    Matrix,
    Pose,
    beyond_workspace,
)
from schemas.learning import (
    DBNStateEstimate,
    EpisodeSummary,
    ModelSnapshot,
    PolicyUpdate,
    Rollout,
    StepReward,
    SubgoalFailure,
    SubgoalPair,
)
from schemas.repair import KeyframeOffset, RepairSetup, RobotExecution, Setting
from schemas.session import (
    CameraCalibration,
    CompressedImage,
    EndEffectorPose,
    FrameNames,
    FrameTransform,
    GoalFeatures,
    JointState,
    Keyframe,
    ObjectGroundTruth,
    PointCloud,
    RawImage,
    SceneEntity,
    SceneUpdate,
    SessionInfo,
    SourceInfo,
    SphereMarker,
    TextMarker,
)

#: Every message type, by MCAP schema name.
REGISTRY: dict[str, type[KflogMessage]] = {
    m.schema_name: m
    for m in (
        SessionInfo,
        Keyframe,
        EndEffectorPose,
        FrameTransform,
        PointCloud,
        GoalFeatures,
        ObjectGroundTruth,
        DBNStateEstimate,
        StepReward,
        Rollout,
        PolicyUpdate,
        SubgoalFailure,
        EpisodeSummary,
        ModelSnapshot,
        RepairSetup,
        RobotExecution,
        JointState,
        CompressedImage,
        RawImage,
        CameraCalibration,
        SceneUpdate,
    )
}

__all__ = [
    "CameraCalibration",
    "CompressedImage",
    "RawImage",
    "SceneEntity",
    "SceneUpdate",
    "SphereMarker",
    "TextMarker",
    "QUAT_TOL",
    "REGISTRY",
    "KeyframeOffset",
    "RepairSetup",
    "RobotExecution",
    "Setting",
    "WORKSPACE_BOUND_M",
    "DBNStateEstimate",
    "EndEffectorPose",
    "EpisodeSummary",
    "Finite",
    "FrameNames",
    "FrameTransform",
    "GoalFeatures",
    "JointState",
    "KflogMessage",
    "Keyframe",
    "Matrix",
    "ModelSnapshot",
    "ObjectGroundTruth",
    "PointCloud",
    "PolicyUpdate",
    "Pose",
    "Rollout",
    "SessionInfo",
    "SourceInfo",
    "StepReward",
    "SubgoalFailure",
    "SubgoalPair",
    "beyond_workspace",
]
