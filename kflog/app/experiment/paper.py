"""The paper's published results (Töre, Negahbani, Akgün), for the tables beside ours.

Values are the paper's Tab. "Expert Demonstration Results" and "HRI Results", real robot,
5 repeats each. Success in percent, return normalised to [0, 250], termination in episodes.
"""

from __future__ import annotations

from typing import Final

#: task -> method -> (success %, return, termination episodes)
PAPER_EXPERT: Final[dict[str, dict[str, tuple[float, float, float]]]] = {
    "close-box-1": {"bo-pi2": (100, 213, 3.2), "pi2-es-cov": (40, 76, 6.4)},
    "close-box-2": {"bo-pi2": (100, 198, 4.6), "pi2-es-cov": (20, 11, 5.8)},
    "open-box-2": {"bo-pi2": (100, 146, 5.6), "pi2-es-cov": (20, 25, 5.8)},
    "open-drawer": {"bo-pi2": (80, 171, 4.6), "pi2-es-cov": (80, 174, 4.8)},
}
PAPER_EXPERT_AVG: Final[dict[str, tuple[float, float, float]]] = {
    "bo-pi2": (95, 182, 4.5),
    "pi2-es-cov": (40, 71.5, 5.7),
}

#: The HRI (naive-user) study: six failed cases, as (task, participant) rows.
PAPER_NAIVE: Final[list[tuple[str, int, dict[str, tuple[float, float, float]]]]] = [
    ("close-box-2", 2, {"bo-pi2": (100, 198, 2.8), "pi2-es-cov": (100, 108, 2.0)}),
    ("close-box-2", 3, {"bo-pi2": (80, 110, 4.0), "pi2-es-cov": (20, 56, 5.6)}),
    ("open-box-2", 6, {"bo-pi2": (100, 195, 4.8), "pi2-es-cov": (60, 109, 5.6)}),
    ("open-box-2", 7, {"bo-pi2": (100, 170, 2.0), "pi2-es-cov": (80, 112, 2.8)}),
    ("open-drawer", 4, {"bo-pi2": (60, 127, 4.6), "pi2-es-cov": (60, 133, 5.6)}),
    ("open-drawer", 1, {"bo-pi2": (80, 164, 4.0), "pi2-es-cov": (60, 129, 4.2)}),
]
PAPER_NAIVE_AVG: Final[dict[str, tuple[float, float, float]]] = {
    "bo-pi2": (86.67, 160, 3.7),
    "pi2-es-cov": (63.33, 107, 4.3),
}
