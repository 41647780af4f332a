"""Perturbation protocols: the paper's fixed offsets, or their magnitudes in random directions.

The paper calls its perturbations random but gives only their magnitudes; kflog's
``paper`` protocol fixes the directions (docs/algorithms.md §10.4). The ``random``
protocol (docs/algorithms.md §10.4.1) keeps the keyframes and the magnitude of each of
the paper's offsets and draws each direction uniformly on the unit sphere from the case
seed. A draw counts only if the perturbed skill fails the simulator's physical test on
that seed, so every repair starts from a real failure; up to :data:`MAX_DRAWS` draws are
tried, in a fixed order, and a case with no failing draw is excluded (and counted).

Draw ``i`` of seed ``s`` uses ``numpy.random.SeedSequence([s, STREAM, i])``, a stream of
its own: the same seed and draw give the same offsets on every machine, and no other
random choice of the case (demonstrations, start jitter, sampler) is shifted by it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from kflog.constants import MAX_PERTURBATION_DRAWS, PERTURBATION_PROTOCOLS
from kflog.errors import InputError

#: The perturbation protocols of ``kflog experiment --perturbation`` (the default first).
PROTOCOLS: tuple[str, ...] = PERTURBATION_PROTOCOLS
#: Draws tried before a case counts as one whose skill no random perturbation breaks.
MAX_DRAWS = MAX_PERTURBATION_DRAWS
#: Tag of the random-perturbation stream in the seed sequence ("prtb").
STREAM = 0x70727462


def random_offsets(paper: dict[int, np.ndarray], seed: int, draw: int) -> dict[int, np.ndarray]:
    """The paper's magnitudes in uniformly random directions (draw ``draw`` of ``seed``).

    Parameters
    ----------
    paper : dict of int to array of shape (3,)
        0-based keyframe index -> the paper's offset (m); only its norm is used.
    seed : int
        The case seed.
    draw : int
        Draw number, from 0.

    Returns
    -------
    dict of int to array of shape (3,)
        The same keyframes, each offset of the paper's length in a direction drawn
        uniformly on the sphere (a normalised standard normal vector).
    """
    if seed < 0 or draw < 0:
        raise InputError(f"random perturbation: seed and draw must be >= 0 "
                         f"(got seed {seed}, draw {draw})")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), STREAM, int(draw)]))
    out: dict[int, np.ndarray] = {}
    for k in sorted(paper):
        v = rng.standard_normal(3)
        out[k] = float(np.linalg.norm(paper[k])) * v / np.linalg.norm(v)
    return out


def format_offsets(offsets: dict[int, np.ndarray]) -> str:
    """``--perturb`` text of 0-based offsets: "K:dx,dy,dz;..." with K from 1, exact floats.

    ``repr`` of a float round-trips, so parsing the text gives the same offsets bit for
    bit (a run resumed or repeated from results.json perturbs identically).
    """
    return ";".join(f"{k + 1}:" + ",".join(repr(float(v)) for v in np.asarray(off))
                    for k, off in sorted(offsets.items()))


@dataclass(frozen=True)
class Draw:
    """Outcome of :func:`draw_failing`.

    Attributes
    ----------
    offsets : dict of int to array of shape (3,), or None
        The first draw whose perturbed skill fails the physical test; None when none of
        the ``draws`` did.
    draws : int
        Draws executed (the failing one included).
    """

    offsets: dict[int, np.ndarray] | None
    draws: int

    @property
    def text(self) -> str | None:
        """The offsets as ``--perturb`` text, or None."""
        return None if self.offsets is None else format_offsets(self.offsets)

    def to_json(self) -> dict:
        """The draw as the ``perturbation`` field of ``--json`` outputs."""
        return {"protocol": "random", "draws": self.draws, "perturb": self.text}

    def describe(self) -> str:
        """One line for people: which draw, and the ``--perturb`` text that repeats it."""
        return (f"random perturbation (draw {self.draws}, the first that fails the physical "
                f"test): --perturb '{self.text}'")


def draw_failing(paper: dict[int, np.ndarray], seed: int,
                 fails: Callable[[dict[int, np.ndarray]], bool], *,
                 max_draws: int = MAX_DRAWS) -> Draw:
    """Draw random offsets until the perturbed skill fails (docs/algorithms.md §10.4.1).

    Parameters
    ----------
    paper : dict of int to array of shape (3,)
        The task's paper offsets (keyframes and magnitudes).
    seed : int
        The case seed.
    fails : callable
        ``fails(offsets)`` executes the skill perturbed by ``offsets`` and returns True
        when the physical test fails (:func:`sim_fails`).
    max_draws : int
        Draws to try (default :data:`MAX_DRAWS`).
    """
    if not paper:
        raise InputError("--perturb random needs the paper's offsets of a simulation task "
                         "(their magnitudes); this task has none")
    if max_draws < 1:
        raise InputError(f"random perturbation: max_draws must be >= 1 (got {max_draws})")
    for i in range(max_draws):
        offsets = random_offsets(paper, seed, i)
        if fails(offsets):
            return Draw(offsets, i + 1)
    return Draw(None, max_draws)


def sim_fails(skill, task: str, seed: int, *, width: int, height: int,
              noise_std: float | None = None) -> Callable[[dict[int, np.ndarray]], bool]:
    """``fails`` for :func:`draw_failing`: one execution in simulation on ``seed``.

    The execution is the repair's first one (:func:`kflog.execution.execute.execute_skill`, the
    same reset seed and camera), so a kept draw is one whose repair starts from a
    physical failure. ``noise_std`` is the camera's depth noise (None: execute_skill's
    default, ``kflog.constants.CAMERA_NOISE_STD``).
    """
    from kflog.execution.execute import execute_skill

    noise = {} if noise_std is None else {"noise_std": float(noise_std)}

    def fails(offsets: dict[int, np.ndarray]) -> bool:
        r = execute_skill(skill, task=task, seed=seed, width=width, height=height,
                          perturbations=offsets, **noise)
        return not r.task_success

    return fails


def paper_offsets(task: str) -> dict[int, np.ndarray]:
    """The paper's offsets of a simulation task (0-based keyframe -> (3,) m)."""
    from kflog.sim.tasks import TASKS

    if task not in TASKS:
        raise InputError(f"--perturb random needs a simulation task ({', '.join(TASKS)}), "
                         f"whose paper offsets give the magnitudes; got {task!r}")
    return {int(k): np.asarray(v, dtype=float) for k, v in TASKS[task].perturbations}


def resolve(text: str, task: str, skill, seed: int, *, width: int, height: int,
            robot: bool = False, noise_std: float | None = None,
            ) -> tuple[dict[int, np.ndarray], Draw | None]:
    """``--perturb`` text -> offsets, drawing them for ``random``; shared by the commands.

    Parameters
    ----------
    text : str
        "none", "paper", "random" or "K:dx,dy,dz;..." (:func:`kflog.execution.parse_perturbations`).
    task : str
    skill : kflog.skill.Skill
        The skill the random draws are tested on.
    seed : int
        Reset seed of the physical test, and the draws' seed.
    width, height : int
        Camera of the physical test.
    noise_std : float, optional
        Its depth noise (m at 1 m; None: ``kflog.constants.CAMERA_NOISE_STD``).
    robot : bool
        True when the skill runs on a user's robot: ``random`` needs the simulator's
        physical test and is refused.

    Returns
    -------
    offsets : dict of int to array of shape (3,)
        0-based keyframe index -> offset (m, object frame).
    draw : Draw or None
        For ``random``, which draw was taken.
    """
    from kflog.execution import parse_perturbations

    if text.strip() != "random":
        from kflog.sim.tasks import TASKS

        paper = paper_offsets(task) if task in TASKS else None  # for "paper"
        return parse_perturbations(text, paper), None
    if robot:
        raise InputError("--perturb random redraws until the simulator's physical test "
                         "fails, which a robot does not have; give the offsets as "
                         "'K:dx,dy,dz;...' (kflog execute --perturb random --json prints them)")
    drawn = draw_failing(paper_offsets(task), seed,
                         sim_fails(skill, task, seed, width=width, height=height,
                                   noise_std=noise_std))
    if drawn.offsets is None:
        raise InputError(f"--perturb random: none of {drawn.draws} random directions of the "
                         f"paper's magnitudes makes the {task} skill fail the physical test on "
                         f"seed {seed}; there is nothing to repair")
    return drawn.offsets, drawn
