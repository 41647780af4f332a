"""How long `kflog view` takes on logs the size `make demo` writes (prints a table).

usage: python benchmarks/bench_view.py [N_CLOUDS] [POINTS_PER_CLOUD]

Writes a synthetic repair log (tests/synthetic_logs.py, clouds enlarged) with LogWriter into a
temporary directory, then times reading it (LogReader), logging it to Rerun (to an .rrd
file) and the .rrd read-back.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from kflog.log import LogReader, LogWriter
from replay.rrd_read import read_rrd
from replay.view import log_files, new_stream
from schemas import PointCloud, SessionInfo

# the synthetic sessions are a test fixture: they live in the repository's tests/ folder
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import synthetic_logs  # noqa: E402


def _log(path: Path, n_clouds: int, n_points: int) -> int:
    triples = synthetic_logs.improve(seed=0, episodes=20, rollouts=8)
    rng = np.random.default_rng(0)
    session = next(m for _, _, m in triples if isinstance(m, SessionInfo))
    clouds = 0
    with LogWriter(path, session=session, fsync=False) as w:
        for topic, t, msg in sorted(triples, key=lambda x: x[1]):
            if isinstance(msg, PointCloud):
                if clouds >= n_clouds:
                    continue
                msg = PointCloud(frame_id="object", points=rng.random((n_points, 3)) * 0.2)
                clouds += 1
            if not isinstance(msg, SessionInfo):
                w.write(topic, msg, t)
    return clouds


def main(n_clouds: int = 1500, n_points: int = 3000) -> int:
    with tempfile.TemporaryDirectory() as d:
        log, rrd = Path(d) / "bench.mcap", Path(d) / "bench.rrd"
        t0 = time.perf_counter()
        clouds = _log(log, n_clouds, n_points)
        t1 = time.perf_counter()
        n_msgs = sum(1 for _ in LogReader(log).messages())
        t2 = time.perf_counter()
        rec = new_stream()
        rec.save(rrd)
        log_files(rec, [log])
        rec.flush()
        rec.disconnect()
        t3 = time.perf_counter()
        n_entities = len(read_rrd(rrd))
        t4 = time.perf_counter()
        print(f"{'step':<34}{'seconds':>10}")
        print(f"{'write log (LogWriter)':<34}{t1 - t0:>10.2f}")
        print(f"{'read + decode all messages':<34}{t2 - t1:>10.2f}")
        print(f"{'kflog view --out (read + log)':<34}{t3 - t2:>10.2f}")
        print(f"{'read .rrd back':<34}{t4 - t3:>10.2f}")
        print(
            f"log {log.stat().st_size / 1e6:.1f} MB, {n_msgs} messages, {clouds} clouds x "
            f"{n_points} points; rrd {rrd.stat().st_size / 1e6:.1f} MB, {n_entities} entities"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(*[int(a) for a in sys.argv[1:3]]))
