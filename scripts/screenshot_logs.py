"""Write the logs behind the README screenshots into a scratch directory.

usage: python scripts/screenshot_logs.py DIR

Writes DIR/demo.mcap (a demonstration), DIR/bo_pi2.mcap and DIR/pi2_es_cov.mcap (repair
runs of the two methods). Synthetic sessions (replay._synthetic) written with LogWriter;
the pipeline's own `kflog record` / `kflog improve` logs can replace them.
"""

from __future__ import annotations

import sys
from pathlib import Path

from kflog.log import LogWriter
from replay import _synthetic
from schemas import SessionInfo


def write(path: Path, triples: list) -> None:
    """Write ``(topic, log_time_ns, message)`` triples to a kflog log at ``path``."""
    session = next(m for _, _, m in triples if isinstance(m, SessionInfo))
    with LogWriter(path, session=session, threaded=False, fsync=False) as w:
        for topic, t, msg in sorted(triples, key=lambda x: x[1]):
            if not isinstance(msg, SessionInfo):
                w.write(topic, msg, t)


def main(out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    write(out / "demo.mcap", _synthetic.demonstration(seed=0))
    write(out / "bo_pi2.mcap", _synthetic.improve(seed=0, sampler="bo-pi2", episodes=6, rollouts=6))
    write(
        out / "pi2_es_cov.mcap",
        _synthetic.improve(seed=1, sampler="pi2-es-cov", episodes=6, rollouts=6, gain=0.5),
    )
    print(f"wrote demo.mcap, bo_pi2.mcap, pi2_es_cov.mcap in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
