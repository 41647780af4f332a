"""Re-execute the executions of a repair log in the simulation, exactly as the repair ran them.

A repair log holds one :class:`schemas.RepairSetup` (the skill as given, the
perturbation, the method, the reset mode, the seed, the robot's timing and camera) and
one :class:`schemas.RobotExecution` per execution (its reset seed, the mean execution a
rollout starts from, its window, the poses it commanded and their chunks). From these
alone the replay rebuilds the repair's executor (:func:`kflog.execution.prepare`) and
runs every execution through the functions the repair runner used
(:func:`kflog.execution.execute_mean`, :func:`kflog.execution.execute_rollout`): nothing
is guessed. A rollout is replayed after the mean execution it started from, which is
re-executed first (its snapshots or its keyframes are the rollout's start).

The simulator remembers a little of what ran before (pybullet warm-starts its joint
motors' solver from the last step, which neither a reset nor a snapshot restore clears;
the difference is of the order of 1e-6 m and can tip a contact). The replay therefore runs
the repair's executions in the order the repair ran them, in a fresh simulation, up to
the last one asked for: then each starts from the same state and history as it did, and
in snapshot mode the replay equals the log, the same end-effector path and the same
return. :class:`ExecutionCheck` says how close each replayed execution came.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

import schemas as s
from kflog.constants import Topic
from kflog.errors import InputError
from kflog.log import LogReader

#: Tolerances of ``kflog replay --check`` (docs/views.md "Replay"): task progress, and the
#: normalised [0, 250] return.
PROGRESS_TOL = 0.005
RETURN_TOL = 1e-6


@dataclass(frozen=True)
class ExecutionCheck:
    """One execution of a repair log, replayed, against what the log says.

    Attributes
    ----------
    episode, rollout : int
        As the log numbers them (the mean execution of episode E has rollout K).
    is_mean : bool
    max_deviation_mm : float
        Largest distance between the logged and the replayed end-effector position at the
        same sample (mm); NaN when the log has no stream for it.
    logged_return, replayed_return : float
        Normalised [0, 250] returns.
    logged_progress, replayed_progress : float or None
        True task progress at the end (None where the log has no ground truth).
    logged_success, replayed_success : bool or None
        The task's physical success test at the end.
    samples : (int, int)
        Logged and replayed stream samples.
    replayed_ee : array of shape (n, 7)
        The replayed end-effector poses (object frame).
    """

    episode: int
    rollout: int
    is_mean: bool
    max_deviation_mm: float
    logged_return: float
    replayed_return: float
    logged_progress: float | None
    replayed_progress: float | None
    logged_success: bool | None
    replayed_success: bool | None
    samples: tuple[int, int]
    replayed_ee: np.ndarray

    @property
    def matches(self) -> bool:
        """Same success, progress within ``PROGRESS_TOL`` and return within ``RETURN_TOL``."""
        if self.logged_success is not None and self.logged_success != self.replayed_success:
            return False
        if self.logged_progress is not None and (
                self.replayed_progress is None
                or abs(self.logged_progress - self.replayed_progress) > PROGRESS_TOL):
            return False
        return abs(self.logged_return - self.replayed_return) <= RETURN_TOL

    def to_json(self) -> dict:
        """The fields of ``kflog replay --json``'s ``rollouts`` entries."""
        dev = self.max_deviation_mm
        return {"episode": self.episode, "rollout": self.rollout, "is_mean": self.is_mean,
                "max_deviation_mm": None if np.isnan(dev) else float(dev),
                "logged_return": self.logged_return, "replayed_return": self.replayed_return,
                "logged_progress": self.logged_progress,
                "replayed_progress": self.replayed_progress,
                "logged_success": self.logged_success, "replayed_success": self.replayed_success,
                "samples": list(self.samples), "matches": self.matches}

    def format(self) -> str:
        """One line for people."""
        what = "mean skill" if self.is_mean else f"rollout {self.rollout}"
        dev = ("no logged stream" if np.isnan(self.max_deviation_mm)
               else f"path within {self.max_deviation_mm:.4f} mm")
        prog = ("" if self.logged_progress is None else
                f", progress {self.logged_progress:.3f} -> {self.replayed_progress:.3f}")
        verdict = "matches" if self.matches else "DIFFERS"
        return (f"episode {self.episode} {what}: {dev}, return {self.logged_return:.6f} -> "
                f"{self.replayed_return:.6f}{prog}: {verdict}")


@dataclass(frozen=True)
class RepairLogContent:
    """What a replay reads of a repair log."""

    path: str
    task: str
    setup: s.RepairSetup
    executions: list[tuple[int, s.RobotExecution]]  # (log time, record), in log order

    def find(self, episode: int, rollout: int) -> s.RobotExecution:
        """The execution ``rollout`` of ``episode``; InputError naming what the log has."""
        for _, r in self.executions:
            if (r.episode, r.rollout_index) == (episode, rollout):
                return r
        have = [(r.episode, r.rollout_index) for _, r in self.executions]
        raise InputError(f"{self.path}: no execution with episode {episode} and rollout "
                         f"{rollout} (the log has {len(have)}, e.g. {have[:6]}; the mean "
                         f"execution of an episode has rollout {self.setup.rollouts_per_episode})")

    def mean_of(self, episode: int) -> s.RobotExecution:
        """The mean execution of ``episode``."""
        for _, r in self.executions:
            if r.is_mean and r.episode == episode:
                return r
        raise InputError(f"{self.path}: no mean execution of episode {episode}, which a "
                         "rollout starts from (was the log cut short? kflog recover)")


def read_repair_log(reader: LogReader) -> RepairLogContent:
    """The RepairSetup and the RobotExecution records of an improve log.

    Raises
    ------
    InputError
        Not an improve log, or one written before kflog recorded what a replay needs.
    """
    path = str(reader.path)
    session = reader.session
    if session is None or session.kind != "improve":
        kind = "a log without session info" if session is None else f"a {session.kind} log"
        raise InputError(f"{path}: {kind}, not a repair log (kflog improve --out); "
                         "kflog replay LOG --in-sim re-executes a demonstration log's keyframes")
    setups = [m.message for m in reader.messages(Topic.REPAIR_SETUP)]
    if not setups:
        raise InputError(f"{path}: the repair log has no {Topic.REPAIR_SETUP} (written by a "
                         "kflog older than the exact replay); re-run kflog improve to get a "
                         "replayable log")
    executions = [(m.log_time_ns, m.message) for m in reader.messages(Topic.ROBOT_EXECUTION)]
    return RepairLogContent(path, session.task, setups[0], executions)


def _logged_ee(reader: LogReader, record: s.RobotExecution) -> np.ndarray:
    ee = [m.message.pose.to_array()
          for m in reader.messages(Topic.EE_POSE, start_ns=record.start_time_ns,
                                   end_ns=record.end_time_ns + 1)
          if isinstance(m.message, s.EndEffectorPose) and m.message.frame_id == "object"]
    return np.asarray(ee, dtype=float).reshape(-1, 7)


def _perturbations(setup: s.RepairSetup) -> dict[int, np.ndarray]:
    return {p.keyframe_index: np.asarray(p.offset, dtype=float) for p in setup.perturbations}


def _env(content: RepairLogContent):
    """A fresh simulation of the log's task with the repair's camera."""
    from kflog.sim.camera import CameraConfig
    from kflog.sim.env import PandaTaskEnv

    if not content.setup.camera:
        raise InputError(f"{content.path}: the repair ran on a robot other than the built-in "
                         "simulation (no camera settings in its setup); --in-sim cannot "
                         "re-execute it")
    try:
        camera = CameraConfig(**json.loads(content.setup.camera))
    except (TypeError, ValueError) as e:
        raise InputError(f"{content.path}: {Topic.REPAIR_SETUP}.camera is not a camera's "
                         f"settings ({e})") from None
    return PandaTaskEnv(content.task, camera=camera)


def replay_repair(reader: LogReader, *, select: Iterable[tuple[int, int]] | None = None,
                  progress: Callable[[str], None] | None = None) -> list[ExecutionCheck]:
    """Re-execute executions of a repair log in the simulation and compare with the log.

    Parameters
    ----------
    reader : LogReader
        An improve log written with its RepairSetup.
    select : iterable of (episode, rollout), optional
        Which executions (default: every one, in log order).
    progress : callable, optional
        Called with one line per replayed execution.

    Returns
    -------
    list of ExecutionCheck
        In log order.
    """
    from kflog.execution import RolloutWindow, execute_mean, execute_rollout, prepare
    from kflog.robot import Timing
    from kflog.skill import skill_from_json

    content = read_repair_log(reader)
    setup = content.setup
    records = [r for _, r in content.executions]
    if select is None:
        wanted = {(r.episode, r.rollout_index) for r in records}
    else:
        wanted = {(content.find(e, k).episode, k) for e, k in select}
    # the history up to the last execution asked for, in the order the repair ran it
    last = max(i for i, r in enumerate(records) if (r.episode, r.rollout_index) in wanted)
    chosen = records[: last + 1]
    skill = skill_from_json(setup.skill_json, source=f"{content.path} {Topic.REPAIR_SETUP}")
    timing = Timing(linear_speed=setup.linear_speed, min_segment_s=setup.min_segment_s,
                    dwell_s=setup.dwell_s, sample_hz=setup.sample_hz)
    ready = prepare(skill, _perturbations(setup), task=content.task, timing=timing)
    snapshots = setup.reset == "snapshot"
    checks: list[ExecutionCheck] = []
    means: dict[int, object] = {}  # episode -> MeanRun, re-executed once
    with _env(content) as env:

        def mean_run(episode: int):
            if episode not in means:
                rec = content.mean_of(episode)
                means[episode] = execute_mean(ready.executor, env, rec.means.to_array(),
                                              reset_seed=rec.reset_seed, snapshots=snapshots)
            return means[episode]

        for rec in chosen:
            if rec.is_mean:
                run = mean_run(rec.episode).run
            else:
                start = mean_run(int(rec.start_episode or 0))
                window = RolloutWindow(start=rec.window_start, end=rec.window_end, states=())
                run = execute_rollout(ready.executor, env, start, window,
                                      rec.commanded.to_array(), reset=setup.reset,
                                      reset_seed=rec.reset_seed)
            if (rec.episode, rec.rollout_index) not in wanted:
                continue
            check = _compare(reader, rec, run)
            checks.append(check)
            if progress is not None:
                progress(check.format())
    return checks


def _compare(reader: LogReader, rec: s.RobotExecution, run) -> ExecutionCheck:
    logged = _logged_ee(reader, rec)
    ee = run.ee
    n = min(len(logged), len(ee))
    dev = (float(np.max(np.linalg.norm(logged[:n, :3] - ee[:n, :3], axis=1))) * 1e3
           if n else float("nan"))
    if len(logged) != len(ee) and n:
        dev = max(dev, float("inf"))  # a different number of samples is not the same path
    gt = run.execution.final_ground_truth
    return ExecutionCheck(
        episode=rec.episode, rollout=rec.rollout_index, is_mean=rec.is_mean,
        max_deviation_mm=dev, logged_return=float(rec.normalised_return),
        replayed_return=float(run.normalised_return),
        logged_progress=None if rec.progress is None else float(rec.progress),
        replayed_progress=None if gt is None else float(gt.progress),
        logged_success=rec.task_success,
        replayed_success=None if gt is None else bool(gt.success),
        samples=(len(logged), len(ee)), replayed_ee=np.asarray(ee))


__all__ = [
    "PROGRESS_TOL",
    "RETURN_TOL",
    "ExecutionCheck",
    "RepairLogContent",
    "read_repair_log",
    "replay_repair",
]
