"""Names and defaults shared across kflog: topics, frames, rates, the camera resolution
and number of demonstrations of the skill pipeline. Times are integer nanoseconds."""

from __future__ import annotations

from enum import StrEnum


class Topic(StrEnum):
    """Every topic kflog writes. The README's topic table lists schema, units and rate."""

    SESSION = "/kflog/session"
    KEYFRAME = "/demo/keyframe"
    KEYFRAME_CLOUD = "/demo/keyframe_cloud"
    KEYFRAME_MARKERS = "/demo/keyframe_markers"
    EE_POSE = "/robot/ee_pose"
    JOINT_STATES = "/robot/joint_states"
    OBJECT_CLOUD = "/camera/object_cloud"
    CAMERA_RGB = "/camera/rgb"
    CAMERA_DEPTH = "/camera/depth"
    CAMERA_CALIBRATION = "/camera/calibration"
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
    REPAIR_SETUP = "/repair/setup"
    ROBOT_EXECUTION = "/repair/execution"


class Frame(StrEnum):
    """Coordinate frame names."""

    WORLD = "world"
    OBJECT = "object"
    END_EFFECTOR = "panda_hand"
    CAMERA = "camera"


#: Rate of the end-effector, cloud, goal-feature and ground-truth streams while executing.
STREAM_HZ = 10.0
STREAM_PERIOD_NS = int(1e9 / STREAM_HZ)

#: Default rate (Hz of log time) of a demonstration log's camera images between keyframes
#: (``kflog record --image-hz``; every keyframe has its images too).
IMAGE_HZ = 2.0

#: MCAP metadata record holding the SessionInfo as JSON.
SESSION_METADATA = "kflog.session"

#: MCAP profile and library string written by kflog.
MCAP_PROFILE = ""

#: Depth-camera resolution (pixels) of learning, execution and repair: ``kflog execute``,
#: ``kflog improve``, the pipeline, ``kflog experiment`` and ``make demo``
#: (``kflog.sim.camera.learning_camera()``). The goal features need no more and a repair
#: runs thousands of captures.
CAMERA_WIDTH = 80
CAMERA_HEIGHT = 60

#: Default resolution (pixels) of the simulated camera itself (``CameraConfig()``, so of
#: ``PandaTaskEnv``) and of ``kflog record``, whose logs are also for people to look at.
RECORD_CAMERA_WIDTH = 160
RECORD_CAMERA_HEIGHT = 120

#: Demonstrations recorded per skill (the paper used 6): ``kflog record``, the pipeline,
#: ``kflog experiment`` and ``make demo``.
N_DEMOS = 6
