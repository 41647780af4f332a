"""Recording demonstrations in simulation, one MCAP log each (``kflog record``).

- :mod:`kflog.record.demonstrations`: the teachers' demonstrations, streamed to disk;
- :mod:`kflog.record.frames`: how every session log places the scene's frames;
- :mod:`kflog.record.sim_skill`: demonstrations recorded in memory and learned from
  (tests, benchmarks).
"""

from kflog.record.demonstrations import (
    DemoResult,
    DemoStream,
    demo_filename,
    demo_seed,
    record_demonstration,
    record_demonstrations,
    write_demonstration,
)
from kflog.record.frames import hand_poses, scene_frames
from kflog.record.sim_skill import learn_sim_skill

__all__ = [
    "DemoResult",
    "DemoStream",
    "demo_filename",
    "demo_seed",
    "hand_poses",
    "learn_sim_skill",
    "record_demonstration",
    "record_demonstrations",
    "scene_frames",
    "write_demonstration",
]
