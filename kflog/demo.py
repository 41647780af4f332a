"""``make demo``: the project's main job on the built-in simulation (grows with the pipeline)."""

from __future__ import annotations

import sys


def main() -> int:
    """Run the demo."""
    print("kflog demo: the pipeline is being assembled; nothing to run yet.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
