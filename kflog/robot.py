"""The robot side of kflog: a small protocol any arm can implement.

kflog needs three things from a robot: move the tool through a sequence of poses
(straight segments, position linear and orientation slerp), report the tool pose, and
give the segmented point cloud of the object of interest. Every pose is an array
``(x, y, z, qx, qy, qz, qw)`` in the OBJECT frame (metres, unit quaternion); clouds are
float32 arrays of shape (n, 3) in the object frame; times are integer nanoseconds since
the session started. The simulation (:class:`kflog.sim.PandaTaskEnv`) is the built-in
implementation; a real arm plugs in by implementing :class:`Robot`. Every skill
execution goes through :mod:`kflog.execution`, which needs nothing else from a robot.

A robot that can report its joints also gets them logged (``/robot/joint_states`` at the
stream rate, and its links on ``/tf`` when it names its URDF): see :class:`Robot` for the
optional ``joint_names``, ``joint_state()`` and ``urdf_path``, and
:data:`JOINT_POSITIONS` for the per-sample arrays of ``Execution.extra``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from schemas import JointState, ObjectGroundTruth

#: Keys of ``Execution.extra`` holding the joints at each sample, arrays of shape
#: (n, J) in the order of the robot's ``joint_names``: positions (rad or m), velocities
#: (rad/s or m/s) and efforts (N m or N). Positions are required for a joint stream;
#: velocities and efforts may be absent.
JOINT_POSITIONS = "joint_positions"
JOINT_VELOCITIES = "joint_velocities"
JOINT_EFFORTS = "joint_efforts"


@dataclass
class Execution:
    """What the robot observed while moving through keyframe poses (sampled at 10 Hz).

    Attributes
    ----------
    t_ns : array of shape (n,), int64
        Time of each sample (ns since the session started; monotonic).
    ee_pose : array of shape (n, 7)
        Measured tool pose in the object frame.
    clouds : list of arrays of shape (n_i, 3), float32
        Object cloud at each sample (empty list when clouds were not captured).
    ground_truth : list of ObjectGroundTruth
        Simulator ground truth at each sample (empty on a real robot).
    keyframe_sample : array of shape (K,), int64
        Index of the sample at which each commanded pose was reached.
    keyframe_clouds : list of arrays of shape (n_k, 3), float32
        Object cloud at each keyframe instant (K entries, or empty when not captured).
    keyframe_ee_pose : array of shape (K, 7)
        Measured tool pose at each keyframe instant.
    commanded : array of shape (K, 7)
        The commanded keyframe poses.
    extra : dict of str to array of shape (n, ...)
        Further per-sample arrays, e.g. the joints (:data:`JOINT_POSITIONS`,
        :data:`JOINT_VELOCITIES`, :data:`JOINT_EFFORTS`, each (n, J)).
    """

    t_ns: np.ndarray
    ee_pose: np.ndarray
    clouds: list[np.ndarray]
    ground_truth: list[ObjectGroundTruth]
    keyframe_sample: np.ndarray
    keyframe_clouds: list[np.ndarray]
    keyframe_ee_pose: np.ndarray
    commanded: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def keyframe_ground_truth(self) -> list[ObjectGroundTruth]:
        """Ground truth at each keyframe instant (empty without ground truth)."""
        if not self.ground_truth:
            return []
        return [self.ground_truth[int(i)] for i in self.keyframe_sample]

    @property
    def final_ground_truth(self) -> ObjectGroundTruth | None:
        """Ground truth at the last sample, or None."""
        return self.ground_truth[-1] if self.ground_truth else None


@dataclass(frozen=True)
class Workspace:
    """Where a robot may be commanded: an axis-aligned box and a bound on one motion.

    A robot declares its own as a ``workspace`` attribute (see :class:`Robot`);
    :func:`robot_workspace` falls back to :data:`DEFAULT_WORKSPACE`. Every commanded tool
    position must lie in the box, and the executor checks a whole call before the robot
    moves (:func:`kflog.execution.check_commanded`).

    Attributes
    ----------
    lower, upper : tuple of 3 floats
        Corners of the box (OBJECT frame, m), ``lower < upper`` on every axis.
    max_poses : int
        Most poses one :meth:`Robot.execute` call may be given.
    max_call_s : float
        Longest motion one call may take (s); a robot that plans its own timing (the
        simulation) refuses a longer call before it moves.
    """

    lower: tuple[float, float, float]
    upper: tuple[float, float, float]
    max_poses: int = 1000
    max_call_s: float = 120.0

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.lower, dtype=float), np.asarray(self.upper, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo))
                                                        and np.all(np.isfinite(hi))):
            raise ValueError(f"a workspace needs 3 finite lower and upper values (got "
                             f"{self.lower!r}, {self.upper!r})")
        if np.any(hi <= lo) or self.max_poses < 1 or not self.max_call_s > 0:
            raise ValueError(f"a workspace needs upper > lower, max_poses >= 1 and "
                             f"max_call_s > 0 (got {self})")

    def contains(self, positions: np.ndarray) -> np.ndarray:
        """Whether each position (n, 3) lies in the box (boundary included): bool (n,)."""
        p = np.asarray(positions, dtype=float).reshape(-1, 3)
        return np.all((p >= self.lower) & (p <= self.upper), axis=1)

    def clip(self, poses: np.ndarray) -> np.ndarray:
        """Poses (n, 7) with their positions moved to the nearest point of the box."""
        out = np.array(poses, dtype=float).reshape(-1, 7)
        out[:, :3] = np.clip(out[:, :3], self.lower, self.upper)
        return out

    def describe(self) -> str:
        """The box as text, e.g. ``x in [-0.85, 0.45], y in [...], z in [...] m``."""
        return ", ".join(f"{a} in [{lo:g}, {hi:g}]" for a, lo, hi
                         in zip("xyz", self.lower, self.upper, strict=True)) + " m (object frame)"


#: The workspace of a robot that declares none: 1.5 m around the object's origin on the
#: table plane, from 0.5 m below it to 1.5 m above (object frame).
DEFAULT_WORKSPACE = Workspace((-1.5, -1.5, -0.5), (1.5, 1.5, 1.5))


def robot_workspace(robot: object) -> Workspace:
    """The robot's declared ``workspace`` (a :class:`Workspace`), else the default."""
    ws = getattr(robot, "workspace", None)
    return ws if isinstance(ws, Workspace) else DEFAULT_WORKSPACE


@dataclass(frozen=True)
class Timing:
    """How a robot moves between keyframes and samples its streams.

    The learned reward needs it: its timing law expects so many stream samples per
    keyframe (docs/algorithms.md §4), and that count follows from these numbers.

    Attributes
    ----------
    linear_speed : float
        Mean tool speed along a segment (m/s).
    min_segment_s : float
        Shortest time a segment takes (s), however short it is.
    dwell_s : float
        Hold time at each keyframe before it counts as reached (s).
    sample_hz : float
        Rate of the end-effector and cloud streams while executing (Hz).
    """

    linear_speed: float = 0.15
    min_segment_s: float = 0.2
    dwell_s: float = 0.1
    sample_hz: float = 10.0

    def __post_init__(self) -> None:
        for name in ("linear_speed", "min_segment_s", "sample_hz"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"Timing.{name} must be finite and > 0 (got {value!r})")
        if not (np.isfinite(self.dwell_s) and self.dwell_s >= 0):
            raise ValueError(f"Timing.dwell_s must be finite and >= 0 (got {self.dwell_s!r})")

    def samples_per_keyframe(self, poses: np.ndarray) -> float:
        """Expected stream samples per keyframe of a trajectory.

        Each segment takes max(distance / linear_speed, min_segment_s) plus the dwell,
        in whole samples; the average over the segments is returned (>= 1).

        Parameters
        ----------
        poses : array of shape (m, 7)
        """
        d = np.linalg.norm(np.diff(np.asarray(poses)[:, :3], axis=0), axis=1)
        n = (np.ceil(np.maximum(d / self.linear_speed, self.min_segment_s) * self.sample_hz)
             + round(self.dwell_s * self.sample_hz))
        return float(max(1.0, n.mean())) if n.size else 1.0


#: The timing of a robot that declares none: the built-in simulation's.
DEFAULT_TIMING = Timing()


def robot_timing(robot: object) -> Timing:
    """The robot's declared ``timing`` (a :class:`Timing`), else :data:`DEFAULT_TIMING`."""
    timing = getattr(robot, "timing", None)
    return timing if isinstance(timing, Timing) else DEFAULT_TIMING


@runtime_checkable
class Robot(Protocol):
    """What kflog needs from a robot (simulated or real).

    A robot may also declare ``workspace``, a :class:`Workspace` (object frame): kflog
    never commands a pose outside it, and refuses a call longer than its bounds before
    the robot moves. Without one, :data:`DEFAULT_WORKSPACE` applies. It may declare
    ``timing``, a :class:`Timing` (its speed, dwell and stream rate, which the learned
    reward's timing law needs); without one, :data:`DEFAULT_TIMING` applies.

    A robot that knows its joints may also declare (all optional, each used when present):

    - ``joint_names``: a sequence of J URDF joint names, the columns of the joint arrays
      that :meth:`execute` puts in ``Execution.extra`` at every sample
      (:data:`JOINT_POSITIONS`, and :data:`JOINT_VELOCITIES` / :data:`JOINT_EFFORTS` when
      it has them); the logs then hold ``/robot/joint_states`` at the stream rate;
    - ``joint_state()``: the joints now, a :class:`schemas.JointState` (the simulation
      fills ``Execution.extra`` from it at each sample; reading it moves nothing);
    - ``urdf_path``: its URDF file, and ``base_pose_world`` (7,), where its root link
      sits in the world (default: the world origin); the logs then carry every link's
      pose on ``/tf`` (parent link -> child link), so Foxglove's URDF layer places it.
    """

    def execute(self, poses: np.ndarray, *, capture_clouds: bool = True,
                capture_keyframe_clouds: bool = True) -> Execution:
        """Move through ``poses`` (K, 7) (object frame) from the current pose; block until done.

        Each segment starts from the pose the tool is at (not the previous commanded
        pose). ``capture_clouds``: the object cloud at every sample;
        ``capture_keyframe_clouds``: at each keyframe instant.
        """
        ...

    def ee_pose(self) -> np.ndarray:
        """Current tool pose (7,) in the object frame."""
        ...

    def object_cloud(self) -> np.ndarray:
        """Segmented object cloud (n, 3) float32 in the object frame, now."""
        ...


@runtime_checkable
class ResettableRobot(Robot, Protocol):
    """A :class:`Robot` whose scene can be put back in the task's start state.

    That is all the repair needs with ``--reset replay``: before each rollout the
    scene is reset and the mean skill re-executed up to the rollout's window
    (:class:`kflog.repair.RobotRunner`). On a real arm ``reset`` asks the person to
    reset the scene (object in its start state, arm at home) and waits; the simulator
    (:class:`kflog.sim.PandaTaskEnv`) puts the arm at home and the object at its start
    joint position, drawn from ``seed``.
    """

    def reset(self, *, seed: int | None = None) -> object:
        """Put the scene in the task's start state; block until it is.

        ``seed`` comes with the first reset of a run only (a simulator seeds the
        variation of its start state from it); later resets get None and, like a
        person's, need not reproduce the same start state exactly.
        """
        ...


@runtime_checkable
class SnapshotRobot(ResettableRobot, Protocol):
    """A robot that can also save and restore its whole state (a simulator).

    With ``--reset snapshot`` (the default in simulation) a rollout restores the state
    saved at a keyframe of the latest mean execution instead of re-executing it.
    """

    def snapshot(self) -> object:
        """Save the whole state (robot, object, controller)."""
        ...

    def restore(self, state: object) -> None:
        """Restore a state saved by :meth:`snapshot`."""
        ...


def robot_joint_names(robot: object) -> list[str] | None:
    """The robot's declared ``joint_names`` (a list of str), or None."""
    names = getattr(robot, "joint_names", None)
    if names is None or isinstance(names, str):
        return None
    names = [str(n) for n in names]
    return names or None


def joint_states(ex: Execution, names: list[str] | None) -> list[JointState] | None:
    """The joints of each sample of ``ex`` as messages, or None when it has none.

    Parameters
    ----------
    ex : Execution
        Its ``extra`` must hold :data:`JOINT_POSITIONS` (n, len(names)); velocities and
        efforts are added when present with the same shape.
    names : list of str or None
        The robot's joint names (:func:`robot_joint_names`).
    """
    q = ex.extra.get(JOINT_POSITIONS)
    if not names or q is None:
        return None
    q = np.asarray(q, dtype=float).reshape(len(ex.t_ns), -1)
    if q.shape[1] != len(names):
        raise ValueError(f"Execution.extra[{JOINT_POSITIONS!r}] has {q.shape[1]} columns but "
                         f"the robot names {len(names)} joints")
    cols = {}
    for key in (JOINT_VELOCITIES, JOINT_EFFORTS):
        a = ex.extra.get(key)
        cols[key] = None if a is None else np.asarray(a, dtype=float).reshape(q.shape)
    v, e = cols[JOINT_VELOCITIES], cols[JOINT_EFFORTS]
    return [JointState(names=names, positions=q[i].tolist(),
                       velocities=[] if v is None else v[i].tolist(),
                       efforts=[] if e is None else e[i].tolist()) for i in range(len(q))]


#: ``SessionInfo.robot`` of the built-in simulation.
SIM_ROBOT = "franka_panda_sim"


def robot_name(robot: object) -> str:
    """The name a log records for ``robot``: its ``name`` attribute, else MODULE:CLASS."""
    name = getattr(robot, "name", None)
    if isinstance(name, str) and name:
        return name
    cls = type(robot)
    return f"{cls.__module__}:{cls.__qualname__}"


#: How a rollout gets to the start of its window: "snapshot" restores the simulator
#: state saved during the mean execution; "replay" resets the scene and re-executes the
#: mean skill up to the window, as on a real robot.


def load_robot(spec: str, task: str) -> ResettableRobot:
    """Build the robot named ``MODULE:CLASS`` for ``task`` (``--robot``).

    ``CLASS`` is called as ``CLASS(task=task)`` and must implement
    :class:`ResettableRobot`; an optional ``close()`` is called when the run ends and
    an optional ``name`` attribute is recorded in the log (default ``MODULE:CLASS``).

    Parameters
    ----------
    spec : str
        e.g. ``"mylab.panda:RealPanda"``; the module must be importable.
    task : str
        The task name, e.g. ``"close-box-1"``.
    """
    import importlib

    from kflog.errors import InputError

    module_name, sep, class_name = spec.partition(":")
    if not sep or not module_name or not class_name:
        raise InputError(f"--robot {spec!r} must look like MODULE:CLASS, e.g. "
                         "'mylab.panda:RealPanda'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise InputError(f"--robot {spec!r}: cannot import module {module_name!r} "
                         f"({exc})") from None
    cls = getattr(module, class_name, None)
    if cls is None:
        raise InputError(f"--robot {spec!r}: module {module_name!r} has no {class_name!r}")
    robot = cls(task=task)
    reset = getattr(robot, "reset", None)
    if callable(reset):
        import inspect

        try:
            inspect.signature(reset).bind(seed=None)
        except TypeError:
            raise InputError(f"--robot {spec!r}: {class_name}.reset must accept the keyword "
                             "seed (def reset(self, *, seed=None)); a real robot may ignore "
                             "it") from None
        except ValueError:  # no signature to inspect (a builtin): trust it
            pass
    if not isinstance(robot, ResettableRobot):
        missing = [m for m in ("execute", "ee_pose", "object_cloud", "reset")
                   if not callable(getattr(robot, m, None))]
        raise InputError(f"--robot {spec!r}: {class_name} does not implement "
                         f"kflog.robot.ResettableRobot (missing {', '.join(missing)})")
    return robot
