"""The logs behind the README screenshots, and what the viewer must hold before a picture.

usage: python scripts/screenshot_logs.py DIR [--synthetic]
       python scripts/screenshot_logs.py --expect OUT.json LOG [LOG ...]

The first form writes DIR/demo.mcap (an expert demonstration recorded in the simulation,
as `kflog record` does), DIR/bo_pi2.mcap and DIR/pi2_es_cov.mcap (repair runs of the two
methods on close-box-1 with the paper's perturbation, as `kflog.repair.session.improve`
writes them). With --synthetic the logs are synthetic sessions from tests/synthetic_logs.py
written with LogWriter (quick, for checking the viewer alone).

The second form writes OUT.json: the entities of the recording `kflog view LOG ...` sends
and the range of each of its timelines (times as strings, nanoseconds on ``sim_time``).
scripts/screenshots.mjs waits until the web viewer holds all of it.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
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


def expectation(logs: list[Path]) -> dict[str, object]:
    """What the viewer holds once ``kflog view LOGS`` has sent it everything.

    Parameters
    ----------
    logs : list of Path
        The logs of one view, in the order they are given to ``kflog view``.

    Returns
    -------
    dict
        ``entities``: every entity path of the recording (not Rerun's own ``/__...``
        ones), sorted; ``timelines``: name -> ``[first, last]`` time, as decimal strings
        (a timestamp timeline does not fit a JSON double).
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    from rerun.chunk import RrdReader

    with tempfile.TemporaryDirectory(prefix="kflog-shots-") as tmp:
        rrd = Path(tmp) / "view.rrd"
        # the CLI itself, so the recording is the one `kflog view --web` serves
        done = subprocess.run(
            [sys.executable, "-m", "kflog", "view", *map(str, logs), "--out", str(rrd)],
            capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"kflog view {' '.join(map(str, logs))} failed:\n{done.stderr}")
        entities: set[str] = set()
        ranges: dict[str, list[int]] = {}
        for chunk in RrdReader(rrd).stream():
            if not chunk.entity_path.startswith("/__"):
                entities.add(chunk.entity_path)
            if chunk.is_static or chunk.num_rows == 0:
                continue
            batch = chunk.to_record_batch()
            for name in chunk.timeline_names:
                column = batch.column(name)
                if pa.types.is_duration(column.type) or pa.types.is_timestamp(column.type):
                    column = column.cast(pa.int64())
                lo_hi = pc.min_max(column).as_py()
                if lo_hi["min"] is None:
                    continue
                old = ranges.setdefault(name, [lo_hi["min"], lo_hi["max"]])
                ranges[name] = [min(old[0], lo_hi["min"]), max(old[1], lo_hi["max"])]
    return {"entities": sorted(entities),
            "timelines": {k: [str(a), str(b)] for k, (a, b) in sorted(ranges.items())}}


def main(argv: list[str]) -> int:
    """Run the command line (see the module's docstring)."""
    if argv[:1] == ["--expect"] and len(argv) >= 3:
        out, logs = Path(argv[1]), [Path(p) for p in argv[2:]]
        expected = expectation(logs)
        out.write_text(json.dumps(expected, indent=1) + "\n")
        print(f"{out}: {len(expected['entities'])} entities, timelines "
              + ", ".join(f"{k} {a}..{b}" for k, (a, b) in expected["timelines"].items()))
        return 0
    if len(argv) not in (1, 2) or argv[0].startswith("-") or argv[1:] not in ([], ["--synthetic"]):
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    if argv[1:] == ["--synthetic"]:
        synthetic(out)
    else:
        real(out)
    print(f"wrote demo.mcap, bo_pi2.mcap, pi2_es_cov.mcap in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
