"""Write the logs behind the README screenshots into a scratch directory.

usage: python scripts/screenshot_logs.py DIR [--synthetic]

Writes DIR/demo.mcap (an expert demonstration recorded in the simulation, as
`kflog record` does), DIR/bo_pi2.mcap and DIR/pi2_es_cov.mcap (repair runs of the two
methods on close-box-1 with the paper's perturbation, as `kflog.repair.session.improve` writes
them). With --synthetic the logs are synthetic sessions from tests/synthetic_logs.py
written with LogWriter (quick, for checking the viewer alone).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from kflog.log import LogWriter
from schemas import SessionInfo

# the synthetic sessions are a test fixture: they live in the repository's tests/ folder
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import synthetic_logs  # noqa: E402

TASK = "close-box-1"


def write(path: Path, triples: list) -> None:
    """Write ``(topic, log_time_ns, message)`` triples to a kflog log at ``path``."""
    session = next(m for _, _, m in triples if isinstance(m, SessionInfo))
    with LogWriter(path, session=session, threaded=False, fsync=False, overwrite=True) as w:
        for topic, t, msg in sorted(triples, key=lambda x: x[1]):
            if not isinstance(msg, SessionInfo):
                w.write(topic, msg, t)


def synthetic(out: Path) -> None:
    """Synthetic stand-ins for the three logs."""
    write(out / "demo.mcap", synthetic_logs.demonstration(seed=0))
    write(out / "bo_pi2.mcap", synthetic_logs.improve(seed=0, episodes=6, rollouts=6))
    write(
        out / "pi2_es_cov.mcap",
        synthetic_logs.improve(seed=1, sampler="pi2-es-cov", episodes=6, rollouts=6, gain=0.5),
    )


def real(out: Path) -> None:
    """The three logs from the pipeline itself (simulation, learning, repair)."""
    from kflog.record import learn_sim_skill, record_demonstrations
    from kflog.repair.session import improve
    from kflog.sim.teachers import PAPER_PERTURBATIONS

    (result,) = record_demonstrations(TASK, "expert", 1, 0, out / "rec", overwrite=True)
    shutil.move(result.path, out / "demo.mcap")
    skill = learn_sim_skill(TASK, seed=0)
    perturbation = dict(PAPER_PERTURBATIONS[TASK])
    for method, name in (("bo-pi2", "bo_pi2"), ("pi2-es-cov", "pi2_es_cov")):
        r = improve(
            skill, TASK, perturbation, method, seed=0, out=str(out / f"{name}.mcap"),
            show_progress=False, overwrite=True,
        )
        print(
            f"{method}: success={r.assessed_success} episodes={r.episodes} "
            f"return {r.initial_return:.1f} -> {r.final_return:.1f}"
        )


def main(out: Path, use_synthetic: bool) -> int:
    out.mkdir(parents=True, exist_ok=True)
    if use_synthetic:
        synthetic(out)
    else:
        real(out)
    print(f"wrote demo.mcap, bo_pi2.mcap, pi2_es_cov.mcap in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]), "--synthetic" in sys.argv[2:]))
