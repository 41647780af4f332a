"""``kflog experiment --backend ray --ray-address``: a sweep on a cluster with no shared disk.

The head is started on 127.0.0.1 (``ray start --head --block``, the ``ray_head`` fixture of
conftest.py, shared with the other tests that use a cluster, stopped by SIGTERM, which
stops only this head, where ``ray stop`` would stop every Ray on the machine). The tasks
send their files back to the driver, which writes them.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import psutil
import pytest

from kflog.app.experiment.config import Case
from kflog.app.experiment.remote import pack_case, run_case_remote, unpack_case

CASE = Case("expert", "close-box-1", 0)
#: One case, two demonstrations, one episode per sub-goal of two rollouts (the files and
#: the resume are checked here, not the repair).
TINY_ARGS = ["--tasks", "close-box-1", "--seeds", "1", "--demos", "2", "--max-episodes", "1",
             "--no-rrd", "--set", "bo-pi2.rollouts_per_episode=2",
             "--set", "pi2-es-cov.rollouts_per_episode=2"]


def _listening_ips(pid: int) -> list[str]:
    """The addresses of the listening TCP sockets of ``pid``'s descendants. A process that
    exits while they are listed (a worker of an earlier job on the shared head, still
    shutting down) listens on nothing and is passed over."""
    ips = []
    for p in psutil.Process(pid).children(recursive=True):
        try:
            conns = p.net_connections(kind="tcp")
        except (psutil.NoSuchProcess, psutil.ZombieProcess):
            continue
        ips += [c.laddr.ip for c in conns if c.status == psutil.CONN_LISTEN]
    return ips


@pytest.mark.slow
def test_a_sweep_on_an_existing_cluster_writes_its_files_on_the_driver(ray_head, tmp_path):
    head, address = ray_head
    listening = _listening_ips(head.pid)
    assert listening and set(listening) <= {"127.0.0.1", "::ffff:127.0.0.1"}, listening

    cmd = [sys.executable, "-m", "kflog", "experiment", "--backend", "ray", "--ray-address",
           address, *TINY_ARGS, "--out", "res"]  # relative: the Ray workers run elsewhere
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=240)
    first = time.perf_counter() - t0
    assert r.returncode == 0, r.stderr[-3000:]
    d = CASE.directory(tmp_path / "res")
    for method in ("bo-pi2", "pi2-es-cov"):
        assert json.loads((d / f"{method}.json").read_text())["method"] == method
        assert (d / f"{method}.mcap").stat().st_size > 0
    assert (d / "worker.log").exists() and len(list((d / "demos").glob("*.mcap"))) == 2
    assert len(json.loads((tmp_path / "res" / "results.json").read_text())["runs"]) == 2

    # resume one method: the task gets the case's files from the driver, redoes nothing else
    kept = {p.name: p.read_bytes() for p in [d / "bo-pi2.json", d / "skill.json", d / "case.json"]}
    (d / "pi2-es-cov.json").unlink()
    (d / "pi2-es-cov.mcap").unlink()
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((d / "pi2-es-cov.json").read_text())["method"] == "pi2-es-cov"
    assert {n: (d / n).read_bytes() for n in kept} == kept
    print(f"first sweep on the cluster: {first:.0f} s")


def test_a_remote_case_returns_its_files_and_writes_nothing_on_the_driver(tmp_path):
    from kflog.app.experiment import ExperimentConfig

    config = ExperimentConfig(tasks=("no-such-task",), seeds=(0,), n_demos=2, max_episodes=1)
    bad = Case("expert", "no-such-task", 0)
    out = tmp_path / "driver"
    result = run_case_remote(config.to_json(), bad.suite, bad.task, bad.seed, pack_case(bad, out))
    assert not out.exists()  # the task ran in its own temporary directory
    assert result["error"] and "no-such-task" in result["error"]
    assert "no-such-task" in result["files"]["worker.log"].decode()  # its output came back
    written = unpack_case(bad, out, result["files"])
    assert bad.directory(out) / "worker.log" in written
    assert pack_case(bad, out) == result["files"]
    with pytest.raises(ValueError, match="outside the case directory"):
        unpack_case(bad, out, {"../../evil.json": b"{}"})
