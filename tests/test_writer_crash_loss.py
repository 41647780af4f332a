"""Every kflog writer loses at most 1 s of wall time on SIGKILL.

``kflog improve`` is run in a child process on a small skill, every ``LogWriter.write``
that returned and every flush of data to the OS is noted (wall time) in a side file,
and the child is SIGKILLed while it is writing. ``kflog recover`` must then give back
everything written more than 1 s before the kill, and the flushes noted over the
whole run must never have left a written message unflushed for more than 1 s.
"""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from collections import Counter
from pathlib import Path

import pytest

import schemas as s
from kflog.app.cli import main as cli_main
from kflog.constants import Topic
from kflog.log import LogReader, LogWriter, RecoveredLogWarning

#: The bound every writer meets (docs/log_format.md, "Crash safety").
_MAX_LOSS_S = 1.0

# The real CLI in a child process. "W wall topic log_time" after every write that
# returned; "F wall n" after every flush to the OS, n = messages handed over so far;
# "S wall n" when the robot has returned n new samples of a logged execution.
_CHILD = textwrap.dedent(
    """
    import sys, time
    from kflog.log import _mcap_out, writer
    side = open(sys.argv[1], "w", buffering=1)
    write = writer.LogWriter.write
    def noted(self, topic, message, log_time_ns):
        write(self, topic, message, log_time_ns)
        side.write(f"W {time.time():.4f} {topic} {log_time_ns}\\n")
    writer.LogWriter.write = noted
    flush = _mcap_out.ChunkedMcapWriter.flush
    def noted_flush(self):
        flush(self)
        side.write(f"F {time.time():.4f} {self._n_messages}\\n")
    _mcap_out.ChunkedMcapWriter.flush = noted_flush
    from kflog.execution import executor
    run_chunks = executor.run_chunks
    def noted_run_chunks(robot, chunks, *, on_chunk=None, **kw):
        def noted_chunk(ex, skip):  # the robot has made these samples: note, then log
            side.write(f"S {time.time():.4f} {len(ex.t_ns) - skip}\\n")
            on_chunk(ex, skip)
        return run_chunks(robot, chunks, on_chunk=noted_chunk if on_chunk else None, **kw)
    executor.run_chunks = noted_run_chunks
    from kflog.app.cli import main
    sys.exit(main(sys.argv[2:]))
    """
)


def _side(path: Path) -> tuple[list[tuple[float, str, int]], list[tuple[float, int]]]:
    writes, flushes = [], []
    for line in path.read_text().splitlines():
        parts = line.split()
        if parts[:1] == ["W"] and len(parts) == 4:  # a line cut by the kill is ignored
            writes.append((float(parts[1]), parts[2], int(parts[3])))
        elif parts[:1] == ["F"] and len(parts) == 3:
            flushes.append((float(parts[1]), int(parts[2])))
    return writes, flushes


def _samples(path: Path) -> list[tuple[float, int]]:
    """The "S wall n" lines: when the robot returned n new samples of a logged run."""
    out = []
    for line in path.read_text().splitlines():
        parts = line.split()
        if parts[:1] == ["S"] and len(parts) == 3:
            out.append((float(parts[1]), int(parts[2])))
    return out


def _worst_unflushed_age(writes: list[tuple[float, str, int]],
                         flushes: list[tuple[float, int]]) -> float:
    """Longest a written message waited for the flush that put it in the file (s)."""
    worst, done = 0.0, 0
    for t, n in flushes:
        if n > done and done < len(writes):
            worst = max(worst, t - writes[done][0])  # the oldest message not yet flushed
        done = max(done, n)
    return worst


@pytest.fixture(scope="module")
def small_skill(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from kflog.record import learn_sim_skill
    from kflog.sim.camera import CameraConfig
    from kflog.skill.model import save_skill

    path = tmp_path_factory.mktemp("skill") / "close_box_1.json"
    save_skill(path, learn_sim_skill("close-box-1", seed=0, n_demos=3,
                                     camera=CameraConfig(width=32, height=24)))
    return path


@pytest.mark.slow
def test_sigkill_mid_improve_loses_at_most_a_second(tmp_path, small_skill, capsys):
    out, side = tmp_path / "run.mcap", tmp_path / "side.txt"
    args = ["improve", str(small_skill), "--task", "close-box-1", "--perturb", "paper",
            "--out", str(out),
            "--rollouts", "4", "--max-episodes", "8", "--width", "32", "--height", "24",
            "--no-progress"]
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(side), *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # some rollouts in, then deep in an execution
            writes = _side(side)[0] if side.exists() else []
            rollouts = [w[0] for w in writes if w[1] == Topic.ROLLOUT]
            moving = [t for t, _ in (_samples(side) if rollouts else []) if t > rollouts[-1]]
            if (len(rollouts) >= 2 and moving and moving[-1] - moving[0] > 0.25
                    and time.time() - writes[-1][0] < 0.05):
                break  # the arm is mid-execution and it is writing: the worst moment
            assert proc.poll() is None, "kflog improve ended before the kill"
            time.sleep(0.01)
        assert proc.poll() is None, "kflog improve ended before the kill"
        killed_at = time.time()
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(30)
    writes, flushes = _side(side)
    writes = [w for w in writes if w[0] <= killed_at]
    partial = Path(f"{out}.partial")
    assert partial.exists() and not out.exists()

    assert cli_main(["recover", str(partial)]) == 0
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the recovered log is complete and indexed
        r = LogReader(out)
    on_disk = [(m.topic, m.log_time_ns) for m in r.messages()]
    # several messages share a topic and a log time (the arm's links on /tf): count them
    kept = Counter(on_disk)
    lost = []
    for w in writes:
        if kept[(w[1], w[2])] > 0:
            kept[(w[1], w[2])] -= 1
        else:
            lost.append(w)
    assert len(on_disk) >= len(writes) - len(lost) > 0
    if lost:  # what is lost is the tail, written in the last second
        first = writes.index(lost[0])
        assert lost == writes[first:]
        assert killed_at - lost[0][0] <= _MAX_LOSS_S, (
            f"{len(lost)} messages written {killed_at - lost[0][0]:.2f} s before the kill lost")
    # whenever the kill had come, no written message waited more than 1 s for its flush
    assert flushes and _worst_unflushed_age(writes, flushes) <= _MAX_LOSS_S
    # and every sample the arm made more than 1 s before the kill is in the file, the
    # execution in flight included (its samples are written as the arm moves)
    made = sum(n for t, n in _samples(side) if t < killed_at - _MAX_LOSS_S)
    assert 0 < made <= sum(1 for topic, _ in on_disk if topic == Topic.EE_POSE)


def _hold_gil_for(seconds: float) -> None:
    """Run one C call that keeps the GIL about ``seconds`` (as pybullet rendering does)."""
    n = 1_000_000
    t0 = time.perf_counter()
    sum(range(n))
    per_item = (time.perf_counter() - t0) / n
    sum(range(int(seconds / max(per_item, 1e-10))))


def test_write_flushes_on_time_even_when_the_caller_holds_the_gil(tmp_path):
    """Between writes the caller runs C code that keeps the GIL, which starves the
    background thread; whatever was written before a ``write`` that comes after the
    interval is in the file when that ``write`` returns."""
    path, snap = tmp_path / "log.mcap", tmp_path / "snapshot.mcap"
    pose = s.EndEffectorPose(pose=s.Pose(position=[0, 0, 0], orientation=[0, 0, 0, 1]))
    with LogWriter(path, flush_interval_s=0.2, fsync=False) as w:
        for i in range(5):
            w.write(Topic.EE_POSE, pose, 2 * i)
            _hold_gil_for(0.3)  # > the interval, in one C call
            w.write(Topic.EE_POSE, pose, 2 * i + 1)
            shutil.copyfile(w.partial_path, snap)  # what a crash now would leave
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RecoveredLogWarning)
                on_disk = LogReader(snap).recovered_messages
            assert on_disk >= 2 * i + 1, f"step {i}: {on_disk} messages on disk"


def test_default_flush_interval_is_half_a_second():
    from kflog.log.writer import FLUSH_INTERVAL_S

    assert FLUSH_INTERVAL_S <= 0.5
