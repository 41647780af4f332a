"""kflog imports pybullet without its "pybullet build time" banner, and nothing else is lost."""

import subprocess
import sys


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=True)


def test_importing_the_simulation_prints_no_banner_and_keeps_other_output():
    r = _run("import sys; print('out-before'); sys.stderr.write('err-before\\n'); "
             "import kflog.sim.world, kflog.sim.camera; "
             "print('out-after'); sys.stderr.write('err-after\\n')")
    assert "pybullet build time" not in r.stderr + r.stdout
    assert r.stdout.split() == ["out-before", "out-after"]
    assert r.stderr.split() == ["err-before", "err-after"]


def test_plain_pybullet_does_print_it_so_the_test_above_can_fail():
    r = _run("import pybullet")
    assert "pybullet build time" in r.stderr
