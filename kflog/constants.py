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

#: Depth noise (m, std of the axial noise at 1 m depth, growing with depth squared) of the
#: camera of learning, execution and repair (``learning_camera()``; ``--camera-noise``):
#: Kinect v1-like (about 1.5 mm at 1 m; Nguyen, Izadi and Lovell 2012), the paper's
#: sensor. 0 is the noise-free camera that runs before the flag existed used.
CAMERA_NOISE_STD = 0.0015

#: Default resolution (pixels) of the simulated camera itself (``CameraConfig()``, so of
#: ``PandaTaskEnv``) and of ``kflog record``, whose logs are also for people to look at.
RECORD_CAMERA_WIDTH = 160
RECORD_CAMERA_HEIGHT = 120

#: Demonstrations recorded per skill (the paper used 6): ``kflog record``, the pipeline,
#: ``kflog experiment`` and ``make demo``.
N_DEMOS = 6

#: The built-in simulation's tasks (``kflog.sim.tasks.TASKS`` holds their specs, in this
#: order; written out here, with the other names below, so that ``kflog --help`` builds
#: its parser without importing numpy).
TASK_NAMES: tuple[str, ...] = ("close-box-1", "close-box-2", "open-box-2", "open-drawer")
#: The simulated teachers (``kflog.sim.teachers.TEACHERS``).
TEACHER_NAMES: tuple[str, ...] = ("expert", "naive")
#: How a repair's rollouts reach their window (``kflog.robot``): restore a simulator
#: snapshot, or reset the scene and re-execute the mean skill up to it.
RESET_MODES: tuple[str, ...] = ("snapshot", "replay")
#: How the expert suite perturbs a skill (``kflog.execution.perturbation``), and the
#: random draws tried before a case counts as one no random perturbation breaks.
PERTURBATION_PROTOCOLS: tuple[str, ...] = ("paper", "random")
MAX_PERTURBATION_DRAWS = 20
#: ``--perturb`` help, shared by every command that takes it.
PERTURB_HELP = ("'none', 'paper' (the task's failure-inducing offsets), 'random' (the paper's "
                "magnitudes in random directions drawn from --seed until the skill fails; "
                "simulation only), or 'K:dx,dy,dz;...' "
                "with K the 1-based keyframe number and offsets in m (object frame), added to "
                "the mean of the action state keyframe K executes; e.g. '3:0,0,0.09;4:0,0,0.06'")
#: PointCloud2 layouts ``kflog export ros2`` writes (``kflog.ros2.pointcloud2.CLOUD_LAYOUTS``).
CLOUD_LAYOUT_NAMES: tuple[str, ...] = ("xyz", "xyzrgb", "xyzrgb-padded", "xyzrgba", "xyzi")
#: A sweep's seeds (0 .. SWEEP_SEEDS - 1) and worker processes by default
#: (``kflog experiment``).
SWEEP_SEEDS = 10
SWEEP_JOBS = 2
#: ``--perturb``'s default in every command (``kflog execute``, ``kflog improve``).
DEFAULT_PERTURB = "none"
