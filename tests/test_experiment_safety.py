"""Safe sweeps: one run per results directory, no orphaned workers, wall time over resumes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import psutil
import pytest

from kflog.app.cli import main
from kflog.app.experiment import ExperimentConfig, run_sweep
from kflog.app.experiment.safety import (
    LOCK_NAME,
    ORPHAN_EXIT,
    WALL_TIMES_NAME,
    WallClock,
    sweep_lock,
    wall_times,
)
from kflog.errors import InputError

#: The smallest real sweep: one case, two demonstrations, one episode per sub-goal of two
#: rollouts.
TINY_ARGS = ["--tasks", "close-box-1", "--seeds", "1", "--demos", "2", "--max-episodes", "1",
             "--jobs", "1", "--no-rrd", "--set", "bo-pi2.rollouts_per_episode=2",
             "--set", "pi2-es-cov.rollouts_per_episode=2"]


def _hold_lock(out) -> subprocess.Popen:
    """Another process that holds the lock of ``out`` until it is killed."""
    code = textwrap.dedent(f"""
        import time
        from pathlib import Path
        from kflog.app.experiment.safety import sweep_lock
        with sweep_lock(Path({str(out)!r}), command="holder"):
            print("held", flush=True)
            time.sleep(120)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_run_is_refused_and_a_dead_runs_lock_is_taken_over(tmp_path, capsys):
    holder = _hold_lock(tmp_path)
    try:
        rc = main(["experiment", *TINY_ARGS, "--out", str(tmp_path)])
        err = capsys.readouterr().err
        assert rc == 1
        assert str(tmp_path / LOCK_NAME) in err and f"pid {holder.pid}" in err
        assert "another kflog experiment" in err and "Traceback" not in err
        with pytest.raises(InputError, match=f"pid {holder.pid}"):  # the library refuses too
            run_sweep(ExperimentConfig(tasks=()), tmp_path, show_progress=False)
        assert not (tmp_path / "config.json").exists()  # nothing was touched
    finally:
        holder.kill()  # dies holding the lock: the kernel releases it, the file stays
        holder.wait()
        holder.stdout.close()
    assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == holder.pid
    with sweep_lock(tmp_path):
        err = capsys.readouterr().err
        assert f"taking over the lock of pid {holder.pid}" in err
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
        with sweep_lock(tmp_path):  # re-entrant within one process
            pass
    assert (tmp_path / LOCK_NAME).read_text() == ""  # released cleanly
    with sweep_lock(tmp_path):
        assert "taking over" not in capsys.readouterr().err


def test_a_worker_whose_parent_is_gone_exits():
    code = ("import time\nfrom kflog.app.experiment.safety import die_with_parent\n"
            "die_with_parent(1)\ntime.sleep(60)\n")  # pid 1 is not our parent: gone
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code], timeout=60)
    assert r.returncode == ORPHAN_EXIT and time.perf_counter() - t0 < 30


def test_wall_time_segments_add_up_and_bad_files_are_named(tmp_path):
    for _ in range(2):
        with WallClock(tmp_path):
            time.sleep(0.2)
    segments = wall_times(tmp_path)
    assert len(segments) == 2 and all(0.2 <= s["seconds"] < 5 for s in segments)
    (tmp_path / WALL_TIMES_NAME).write_text('{"segments": 3}')
    with pytest.raises(InputError, match=f"{WALL_TIMES_NAME}: field segments"):
        wall_times(tmp_path)


def _workers(pid: int) -> list[psutil.Process]:
    out = []
    for c in psutil.Process(pid).children(recursive=True):
        try:
            if "kflog.app.experiment.worker" in " ".join(c.cmdline()):
                out.append(c)
        except psutil.Error:
            continue
    return out


def _alive(p: psutil.Process) -> bool:
    try:
        return p.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def test_descendants_that_ignore_their_parent_are_killed_with_it():
    code = textwrap.dedent("""
        import os, signal, subprocess, sys, time
        from kflog.app.experiment.safety import reap_descendants_with_us
        # a detached grandchild that ignores SIGTERM, as a Ray agent does
        stubborn = subprocess.Popen([sys.executable, "-c",
            "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"],
            start_new_session=True)
        reaper = reap_descendants_with_us()
        print(stubborn.pid, reaper.pid, flush=True)
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    stubborn, reaper = (psutil.Process(int(x)) for x in proc.stdout.readline().split())
    proc.kill()
    proc.wait()
    proc.stdout.close()
    _, alive = psutil.wait_procs([stubborn, reaper], timeout=10)
    assert not [p for p in alive if p.status() != psutil.STATUS_ZOMBIE]


@pytest.mark.slow
def test_killing_the_sweep_kills_its_worker_and_the_resume_counts_all_wall_time(tmp_path):
    out = tmp_path / "results"
    cmd = [sys.executable, "-m", "kflog", "experiment", *TINY_ARGS, "--out", str(out)]
    sweep = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 90
    workers: list[psutil.Process] = []
    while not workers and time.monotonic() < deadline and sweep.poll() is None:
        workers = _workers(sweep.pid)
        time.sleep(0.05)
    assert workers, "the sweep started no worker process"
    time.sleep(3.0)  # the worker is busy recording (and the wall clock has ticked)
    os.kill(sweep.pid, signal.SIGKILL)
    sweep.wait()
    t0 = time.monotonic()
    while any(_alive(w) for w in workers) and time.monotonic() - t0 < 10:
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers), "a worker outlived the killed sweep"
    killed = wall_times(out)
    assert len(killed) == 1 and killed[0]["seconds"] >= 2.0  # the killed run's time is kept

    resumed = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"{out / LOCK_NAME}: taking over the lock of pid {sweep.pid}" in resumed.stderr
    segments = [s["seconds"] for s in wall_times(out)]
    assert len(segments) == 2 and segments[0] == killed[0]["seconds"]
    summary = json.loads((out / "results.json").read_text())
    assert summary["wall_seconds"] == pytest.approx(sum(segments))
    assert summary["wall_segments"] == segments
    md = (out / "results.md").read_text()
    assert f"Wall time: {sum(segments):.0f} s (2 invocations:" in md
    assert len(summary["runs"]) == 2  # both methods finished after the resume
    log = next(out.glob("runs/expert/close-box-1/s000/worker.log")).read_text()
    assert "Error" not in log
