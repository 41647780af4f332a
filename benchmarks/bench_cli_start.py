"""Benchmark how fast the command line starts: ``kflog --help`` and ``kflog SUB --help``.

Each command is started as a fresh process ``--repeat`` times, interleaved with the
baseline ``python -c "import argparse"`` (the same interpreter, so the same start-up
cost of Python and of the venv's site packages); the table gives the median wall time
of each and its ratio to the baseline's. Target: every ratio at most 3.

Run: ``.venv/bin/python benchmarks/bench_cli_start.py [--repeat 15]``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

TARGET_RATIO = 3.0


def _subcommands() -> list[str]:
    from kflog.app.cli import build_parser

    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sorted(action.choices)


def _time(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args()
    py = sys.executable
    base_cmd = [py, "-c", "import argparse"]
    cmds = {"kflog --help": [py, "-m", "kflog", "--help"]}
    cmds.update({f"kflog {s} --help": [py, "-m", "kflog", s, "--help"] for s in _subcommands()})
    base, runs = [], {k: [] for k in cmds}
    for _ in range(args.repeat):  # interleaved, so that a load spike hits both
        for name, cmd in cmds.items():
            base.append(_time(base_cmd))
            runs[name].append(_time(cmd))
    b = statistics.median(base)
    print(f"baseline `python -c \"import argparse\"`: median {b * 1e3:.0f} ms "
          f"({len(base)} runs)\n")
    print("| command | median (ms) | ratio to baseline | within 3x |")
    print("|---|---|---|---|")
    worst = 0.0
    for name, ts in runs.items():
        m = statistics.median(ts)
        worst = max(worst, m / b)
        ok = "yes" if m / b <= TARGET_RATIO else "NO"
        print(f"| `{name}` | {m * 1e3:.0f} | {m / b:.2f} | {ok} |")
    print(f"\nworst ratio {worst:.2f} (target <= {TARGET_RATIO:g})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
