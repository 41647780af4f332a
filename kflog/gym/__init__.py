"""Register kflog's Gymnasium environments: ``import kflog.gym``, then ``gymnasium.make``.

One environment per simulated task (:data:`ENV_IDS`), all :class:`kflog.gym.env.PandaKeyframeEnv`::

    import gymnasium as gym
    import kflog.gym  # noqa: F401  (registers kflog/CloseBox1-v0, ...)

    env = gym.make("kflog/CloseBox1-v0")                       # reward: success 0/1
    env = gym.make("kflog/CloseBox1-v0", skill="skill.json")   # reward: the learned one

``gym.make("kflog.gym:kflog/OpenDrawer-v0")`` imports this module itself. Needs the
``gym`` extra (``pip install 'kflog[gym]'``).
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as e:  # pragma: no cover - depends on the installed extras
    raise ImportError("kflog's Gymnasium environments need gymnasium: "
                      "pip install 'kflog[gym]' (or pip install 'gymnasium>=1.4')") from e

from kflog.sim.tasks import TASK_NAMES

#: Where ``gymnasium.make`` finds the environment class.
ENTRY_POINT = "kflog.gym.env:PandaKeyframeEnv"


def env_id(task: str) -> str:
    """The Gymnasium id of a task: ``"close-box-1"`` -> ``"kflog/CloseBox1-v0"``."""
    return "kflog/" + "".join(part.capitalize() for part in task.split("-")) + "-v0"


#: Task name -> Gymnasium id, one per task of :mod:`kflog.sim.tasks`.
ENV_IDS: dict[str, str] = {task: env_id(task) for task in TASK_NAMES}


def register() -> None:
    """Register every id of :data:`ENV_IDS` (idempotent; done on import)."""
    for task, name in ENV_IDS.items():
        if name not in gymnasium.registry:
            gymnasium.register(id=name, entry_point=ENTRY_POINT, kwargs={"task": task})


register()

__all__ = ["ENTRY_POINT", "ENV_IDS", "env_id", "register"]
