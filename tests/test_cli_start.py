"""``kflog --help`` starts fast because building the parser imports nothing heavy.

The timing itself is measured by ``benchmarks/bench_cli_start.py``; this test pins the
cause, which is deterministic: no numerical, log or simulation library is imported
until a command runs. The light copies of names the parser needs agree with their
owners.
"""

import subprocess
import sys

HEAVY = ("numpy", "scipy", "sklearn", "pydantic", "mcap", "google.protobuf", "pybullet",
         "open3d", "rerun", "rosbags", "matplotlib", "ray", "kflog.log", "kflog.sim")


def test_building_the_parser_imports_no_heavy_library():
    code = ("import sys\nfrom kflog.app.cli import build_parser\nbuild_parser()\n"
            f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "", f"building the parser imported {out}"


def test_the_parsers_light_names_agree_with_their_owners():
    from kflog import constants as c
    from kflog.execution.perturbation import MAX_DRAWS, PROTOCOLS
    from kflog.ros2.pointcloud2 import CLOUD_LAYOUTS
    from kflog.sim.tasks import TASKS
    from kflog.sim.teachers import TEACHERS
    from learners.policy_search import RULES, SearchConfig
    from learners.policy_search import defaults as d

    assert c.TASK_NAMES == tuple(TASKS)
    assert set(c.TEACHER_NAMES) == set(TEACHERS)
    assert c.PERTURBATION_PROTOCOLS == PROTOCOLS and c.MAX_PERTURBATION_DRAWS == MAX_DRAWS
    assert c.CLOUD_LAYOUT_NAMES == tuple(CLOUD_LAYOUTS)
    assert d.RULE_NAMES == tuple(RULES) and d.DEFAULT_RULES == d.RULE_NAMES[0]
    assert (SearchConfig().max_episodes, SearchConfig().rollouts_per_episode) == (
        d.MAX_EPISODES, d.ROLLOUTS_PER_EPISODE)
