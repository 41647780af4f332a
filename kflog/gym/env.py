"""A Gymnasium environment of kflog's simulated tasks: one step per keyframe.

``import kflog.gym`` registers one environment per task of :mod:`kflog.sim.tasks`
(``kflog/CloseBox1-v0``, ...); this module holds the class, :class:`PandaKeyframeEnv`.

- **action**: the next keyframe pose, shape (7,) float32: tool-centre-point position
  (m) and orientation quaternion (x, y, z, w), in the OBJECT frame, the frame of a
  skill's action poses. A ``Box`` whose position bounds are the simulated arm's
  workspace (``PandaTaskEnv.workspace``: for close-box-1, x in [-0.85, 0.45], y in
  [-0.8, 0.8], z in [-0.05, 1.2] m) and whose quaternion components lie in [-1, 1].
  The position is clipped to the box, the quaternion normalised (a near-zero one keeps
  the current orientation). The arm moves there as ``PandaTaskEnv.execute`` moves it
  (straight line, cosine speed profile, a dwell). Agents that want actions in [-1, 1]
  wrap the environment in ``gymnasium.wrappers.RescaleAction(env, -1.0, 1.0)``.
- **observation**: ``{"ee_pose": (7,), "goal_features": (k,)}`` float32: the measured
  tool pose (object frame; positions within 2 m) and the goal features of the object
  cloud seen at the reached keyframe. With a skill they are the skill's own features
  (its encoder, then its PCA: what ``SkillExecutor.observe`` computes, k <= 8); without
  one, the ``grid-occupancy-v1`` descriptor the learner's PCA starts from (k = 1049).
  Both are clipped to +-``GOAL_FEATURE_LIMIT``.
- **reward**: with a skill, the learned POMRP reward (docs/algorithms.md §4,
  :func:`kflog.execution.skill_reward`) at the reached keyframe, in [0, 1]; the 10 Hz
  rewards of the motion are in ``info["rewards"]``, and 250 times the last step's reward
  is kflog's normalised return. Without a skill, the task's physical success: 1.0 on the
  step that ends the episode with the object in its goal state, else 0.0.
- **episode end**: ``terminated`` when the task's physical success test holds;
  ``truncated`` after ``max_keyframes`` steps (the skill's number of keyframes, or
  the task's expert keyframe count without a skill).

Seeding: ``reset(seed=s)`` seeds ``np_random``, from which the simulator's own seed
(start jitter, depth noise) is drawn; ``info["sim_seed"]`` gives it, so the same episode
can be replayed on a bare :class:`kflog.sim.PandaTaskEnv`. Physics is deterministic.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover - depends on the installed extras
    raise ImportError("kflog's Gymnasium environment needs gymnasium: "
                      "pip install 'kflog[gym]' (or pip install 'gymnasium>=1.4')") from e

from kflog.errors import InputError
from kflog.execution import SkillExecutor, prepare, run_chunks
from kflog.robot import robot_timing, robot_workspace
from kflog.sim.camera import CameraConfig, learning_camera
from kflog.sim.env import PandaTaskEnv
from kflog.sim.tasks import get_task
from kflog.skill import Skill, load_skill
from learners.features import GridDescriptor

#: Half-width (m) of the observed tool positions' box.
OBS_POSITION_LIMIT = 2.0
#: Goal features are clipped to +- this (finite bounds for agents' normalisers).
GOAL_FEATURE_LIMIT = 1e3
#: Default size (pixels) of ``render()`` images.
RENDER_SIZE = (320, 240)


class PandaKeyframeEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """One simulated task as a Gymnasium environment whose steps are keyframes.

    See the module docstring for the spaces, the reward and the episode end.

    Parameters
    ----------
    task : str
        A task of ``kflog.sim.TASK_NAMES``.
    skill : str, Path or Skill, optional
        A skill file (or a loaded skill) learned for ``task``: its features, reward and
        number of keyframes are used.
    camera : CameraConfig, optional
        Default :func:`kflog.sim.learning_camera` (80 x 60), the camera skills learn with.
    max_keyframes : int, optional
        Steps before truncation (default: the skill's keyframes, else the task's expert
        keyframe count).
    render_mode : {None, "rgb_array"}
        ``"rgb_array"``: :meth:`render` returns the scene from the task camera,
        shape (240, 320, 3) uint8.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, task: str = "close-box-1", *, skill: str | Path | Skill | None = None,
                 camera: CameraConfig | None = None, max_keyframes: int | None = None,
                 render_mode: str | None = None) -> None:
        self.task = get_task(task)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise InputError(f"render_mode must be None or 'rgb_array' (got {render_mode!r})")
        self.render_mode = render_mode
        self.skill = self._load(skill)
        self.sim = PandaTaskEnv(self.task, camera=camera or learning_camera())
        # with a skill, what a step observes is what the executor observes (kflog.execution)
        self._executor: SkillExecutor | None = None
        if self.skill is not None:
            self._executor = prepare(self.skill, timing=robot_timing(self.sim)).executor
            n_features = int(self.skill.dbn.means_goal_.shape[1])
            n_keyframes = len(self.skill.trajectory().poses)
        else:
            self._encoder = GridDescriptor()
            n_features = self._encoder.dim
            n_keyframes = len(self.task.keyframes)
        if max_keyframes is not None:
            if int(max_keyframes) < 1:
                raise InputError(f"max_keyframes must be >= 1 (got {max_keyframes!r})")
            n_keyframes = int(max_keyframes)
        self.max_keyframes = n_keyframes
        self.workspace = ws = robot_workspace(self.sim)
        self.action_space = spaces.Box(np.r_[ws.lower, -np.ones(4)].astype(np.float32),
                                       np.r_[ws.upper, np.ones(4)].astype(np.float32),
                                       dtype=np.float32)
        ee_high = np.r_[np.full(3, OBS_POSITION_LIMIT), np.ones(4)].astype(np.float32)
        self.observation_space = spaces.Dict({
            "ee_pose": spaces.Box(-ee_high, ee_high, dtype=np.float32),
            "goal_features": spaces.Box(-GOAL_FEATURE_LIMIT, GOAL_FEATURE_LIMIT, (n_features,),
                                        dtype=np.float32),
        })
        self._steps: int | None = None
        self._over = False
        self._belief: np.ndarray | None = None

    def _load(self, skill: str | Path | Skill | None) -> Skill | None:
        if skill is None:
            return None
        source = "the skill"
        if isinstance(skill, str | Path):
            source = str(skill)
            skill = load_skill(skill)
        if not isinstance(skill, Skill):
            raise InputError(f"skill must be a skill file path or a Skill (got "
                             f"{type(skill).__name__})")
        if skill.task != self.task.name:
            raise InputError(f"{source}: field task: the skill was learned for {skill.task!r}, "
                             f"not {self.task.name!r}")
        return skill

    # ------------------------------------------------------------------ features
    def _features(self, clouds: list[np.ndarray]) -> np.ndarray:
        """Goal features of clouds without a skill, shape (n, k): the raw descriptor."""
        return np.stack([self._encoder.encode(c) for c in clouds])

    def _obs(self, features: np.ndarray) -> dict[str, np.ndarray]:
        ee = np.asarray(self.sim.ee_pose(), dtype=float)
        ee[3:] = np.clip(ee[3:], -1.0, 1.0)
        ee[:3] = np.clip(ee[:3], -OBS_POSITION_LIMIT, OBS_POSITION_LIMIT)
        return {"ee_pose": ee.astype(np.float32),
                "goal_features": np.clip(features, -GOAL_FEATURE_LIMIT,
                                         GOAL_FEATURE_LIMIT).astype(np.float32)}

    def _truth(self) -> dict[str, Any]:
        gt = self.sim.ground_truth()
        return {"progress": float(gt.progress), "success": bool(gt.success),
                "joint_position": float(gt.joint_positions[0])}

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        """Put robot and object in the task's start state (``PandaTaskEnv.reset``).

        Parameters
        ----------
        seed : int, optional
            Seeds ``np_random``; the simulator's seed is drawn from it.
        options : dict, optional
            ``{"start_q": float}`` sets the object's start joint position.

        Returns
        -------
        obs : dict
            ``"ee_pose"`` (7,), ``"goal_features"`` (k,), float32.
        info : dict
            ``"sim_seed"``, ``"progress"``, ``"success"``, ``"joint_position"``
            (simulator ground truth), ``"keyframe"`` (0); with a skill ``"goal_belief"``
            (l_G,) and ``"reward"`` of the start state.
        """
        super().reset(seed=seed)
        sim_seed = int(self.np_random.integers(2**31))
        raw, _ = self.sim.reset(seed=sim_seed, options=options)
        self._steps, self._over = 0, False
        info: dict[str, Any] = {"sim_seed": sim_seed, "keyframe": 0, **self._truth()}
        if self._executor is not None:
            feats, beliefs, rewards = self._executor.observe([raw["cloud"]])
            self._belief = beliefs[-1]
            info.update(goal_belief=beliefs[-1].copy(), reward=float(rewards[-1]))
        else:
            feats = self._features([raw["cloud"]])
        return self._obs(feats[-1]), info

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        """Move the tool to the keyframe pose ``action`` (7,) and observe.

        Returns
        -------
        obs : dict
            As :meth:`reset`.
        reward : float
            Learned reward at the keyframe (with a skill), else 1.0 on success.
        terminated : bool
            The task's physical success test holds.
        truncated : bool
            ``max_keyframes`` steps were taken without success.
        info : dict
            ``"keyframe"`` (steps taken), ``"commanded_pose"`` (7,), ``"samples"`` (10 Hz
            samples of the motion), ground truth as in :meth:`reset`; with a skill
            ``"goal_belief"`` (l_G,) and ``"rewards"`` (samples,).
        """
        if self._steps is None or self._over:
            raise RuntimeError("call reset() before step() (the episode is over or not "
                               "started)")
        pose = self._pose(action)
        with_skill = self._executor is not None
        ex = run_chunks(self.sim, [pose[None]], capture_clouds=with_skill,
                        capture_keyframe_clouds=not with_skill)
        self._steps += 1
        truth = self._truth()
        terminated = truth["success"]
        truncated = not terminated and self._steps >= self.max_keyframes
        self._over = terminated or truncated
        info: dict[str, Any] = {"keyframe": self._steps, "commanded_pose": pose,
                                "samples": len(ex.t_ns) - 1, **truth}
        if self._executor is not None:
            # the motion's first sample is the state the previous step observed
            feats, beliefs, rewards = self._executor.observe(ex.clouds[1:], self._belief)
            self._belief = beliefs[-1]
            reward = float(rewards[-1])
            info.update(goal_belief=beliefs[-1].copy(), rewards=rewards)
        else:
            feats = self._features(ex.keyframe_clouds)
            reward = 1.0 if terminated else 0.0
        return self._obs(feats[-1]), reward, terminated, truncated, info

    def _pose(self, action: np.ndarray) -> np.ndarray:
        """The commanded pose (7,) float64 of an action: clipped position, unit quaternion."""
        a = np.asarray(action, dtype=float)
        if a.shape != (7,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be 7 finite numbers (x, y, z, qx, qy, qz, qw; m, "
                             f"object frame), got shape {a.shape}: {a!r}")
        # the float64 workspace: its float32 bounds may lie a hair outside it
        pose = np.r_[np.clip(a[:3], self.workspace.lower, self.workspace.upper),
                     np.clip(a[3:], -1.0, 1.0)]
        norm = float(np.linalg.norm(pose[3:]))
        pose[3:] = pose[3:] / norm if norm > 1e-6 else self.sim.ee_pose()[3:]
        return pose

    def render(self) -> np.ndarray | None:
        """The scene from the task camera, shape (240, 320, 3) uint8 (``"rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        from kflog.sim._pybullet import pybullet

        w, h = RENDER_SIZE
        client = self.sim.world.client
        t = self.sim.world_T_object
        eye = t[:3, :3] @ np.asarray(self.task.camera_eye) + t[:3, 3]
        target = t[:3, :3] @ np.asarray(self.task.camera_target) + t[:3, 3]
        view = client.computeViewMatrix(eye.tolist(), target.tolist(), [0.0, 0.0, 1.0])
        proj = client.computeProjectionMatrixFOV(self.sim.camera_config.fov_v_deg, w / h,
                                                 0.1, 5.0)
        _, _, rgba, _, _ = client.getCameraImage(w, h, view, proj,
                                                 renderer=pybullet.ER_TINY_RENDERER,
                                                 flags=pybullet.ER_NO_SEGMENTATION_MASK)
        return np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()

    def close(self) -> None:
        """Release the simulator (idempotent)."""
        self.sim.close()


__all__ = ["GOAL_FEATURE_LIMIT", "OBS_POSITION_LIMIT",
           "PandaKeyframeEnv"]
