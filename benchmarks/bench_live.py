"""What ``--live`` costs a recording: wall time with and without live streaming (a table).

Workloads, each run in this process, the modes interleaved within a round so a change
of machine load hits them alike; the table has medians over the rounds:

- record: ``kflog record``'s own loop (``record_demonstrations``: the pybullet Panda, the
  camera at its recording default, the log streamed through LogWriter) for N demos;
- stream: a synthetic improve session (tests/synthetic_logs.py, 5 000-6 000 messages
  with 3000-point clouds) written with LogWriter as fast as it goes: the worst case, a
  writer that does nothing but write.

Modes: no live; ``--live FILE.rrd`` (a local file sink); ``--live rerun+http://...``
to a headless ``rerun --save FILE.rrd --port PORT`` started by this script on
127.0.0.1. Wall time is from the first write to the writer's close (stream) or of the
whole recording (record); the live sink's own close (mapping what is still queued) is
reported apart, since the log is complete on disk before it.

Usage::

    .venv/bin/python benchmarks/bench_live.py            # 3 rounds, 2 demos each
    .venv/bin/python benchmarks/bench_live.py --quick    # 2 rounds, 1 demo
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from kflog.log import LogWriter, observe_writers
from kflog.record import record_demonstrations
from replay.live import LiveSink, open_target
from replay.view import rerun_executable
from schemas import SessionInfo

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import synthetic_logs  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _headless(d: Path) -> tuple[subprocess.Popen, str]:
    port = _free_port()
    rerun = Path(rerun_executable())  # the binary itself: the .venv/bin wrapper leaves it orphaned
    proc = subprocess.Popen(
        [str(rerun), "--save", str(d / "headless.rrd"), "--port", str(port), "--bind",
         "127.0.0.1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(200):
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                break
        time.sleep(0.1)
    return proc, f"rerun+http://127.0.0.1:{port}/proxy"


Row = tuple[float, float, float, int, int]


def _timed(work: Callable[[], None], target: str | None) -> Row:
    """(wall s of ``work``, process CPU s of it and the sink's close, wall s of the
    sink's close, messages sent, dropped)."""
    if target is None:
        t0, c0 = time.perf_counter(), time.process_time()
        work()
        return time.perf_counter() - t0, time.process_time() - c0, 0.0, 0, 0
    opened = open_target(target)
    sink = LiveSink(opened.rec)
    t0, c0 = time.perf_counter(), time.process_time()
    with observe_writers(sink.observer_for):
        work()
    t1 = time.perf_counter()
    stats = sink.close()
    t2, c2 = time.perf_counter(), time.process_time()
    opened.close()
    return t1 - t0, c2 - c0, t2 - t1, sum(stats.sent.values()), sum(stats.dropped.values())


def _stream_work(path: Path, triples: list) -> Callable[[], None]:
    session = next(m for _, _, m in triples if isinstance(m, SessionInfo))
    ordered = [x for x in sorted(triples, key=lambda x: x[1]) if not isinstance(x[2], SessionInfo)]

    def work() -> None:
        with LogWriter(path, session=session, fsync=False, overwrite=True) as w:
            for topic, t, msg in ordered:
                w.write(topic, msg, t)

    return work


def _record_work(out: Path, demos: int) -> Callable[[], None]:
    def work() -> None:
        record_demonstrations("close-box-1", "expert", demos, 0, out, overwrite=True)

    return work


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 rounds of 1 demonstration")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    ap.add_argument("--demos", type=int, default=2,
                    help="demonstrations per record workload (default 2)")
    args = ap.parse_args(argv)
    rounds, demos = (2, 1) if args.quick else (args.rounds, args.demos)
    results: dict[tuple[str, str], list[Row]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        proc, url = _headless(d)
        try:
            triples = synthetic_logs.improve(seed=0, episodes=20, rollouts=8)
            works = {
                "stream": _stream_work(d / "stream.mcap", triples),
                f"record ({demos} demos)": _record_work(d / "demos", demos),
            }
            for work in works.values():  # warm up imports, caches and the simulator
                work()
            for r in range(rounds):
                for name, work in works.items():
                    for mode, target in (("no live", None), ("file", str(d / f"f{r}.rrd")),
                                         ("headless", url)):
                        if mode == "file":
                            target = str(d / f"{name[:6]}_{r}.rrd")
                        results.setdefault((name, mode), []).append(_timed(work, target))
        finally:
            proc.kill()
            proc.wait(10)
    print(f"{'workload':<18} {'live sink':<10} {'wall s':>7} {'ratio':>6} {'CPU s':>6} "
          f"{'ratio':>6} {'sink close s':>12} {'sent':>6} {'dropped':>7}")
    for (name, mode), rows in results.items():
        base = results[(name, "no live")]
        wall, cpu, close = (statistics.median(x[i] for x in rows) for i in range(3))
        wall0, cpu0 = (statistics.median(x[i] for x in base) for i in range(2))
        sent, dropped = rows[-1][3], rows[-1][4]
        print(f"{name:<18} {mode:<10} {wall:>7.2f} {wall / wall0:>6.2f} {cpu:>6.2f} "
              f"{cpu / cpu0:>6.2f} {close:>12.2f} {sent:>6} {dropped:>7}")
    print(f"medians of {rounds} rounds; ratio = with / without live. Wall time stops when the "
          "log is closed (complete on disk); CPU time includes the sink's close")
    return 0


if __name__ == "__main__":
    sys.exit(main())
