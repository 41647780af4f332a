"""BO-PI2's choice in 3D: every candidate the GP scored, and the one it executed.

BO-PI2 draws N candidate poses from the search distribution, scores each position by
the UCB of the GP's predicted return and executes the best (docs/algorithms.md §8);
``Rollout.candidate_positions`` / ``candidate_scores`` (schema version 2) record them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from replay import _paths
from replay._clock import TimelineLookup, rollout_start
from schemas import Rollout

#: Radii (m) of a candidate and of the chosen one.
CANDIDATE_RADIUS = 0.004
CHOSEN_RADIUS = 0.011


def _chosen_label(r: Rollout, best: float) -> str:
    gp = f", GP {r.gp_mean:.1f}±{r.gp_std or 0:.1f}" if r.gp_mean is not None else ""
    return f"ep {r.episode} r{r.rollout_index} chosen: UCB {best:.1f}{gp}"


def log_ucb_candidates(
    rec: rr.RecordingStream,
    base: str,
    clock: TimelineLookup,
    rollouts: Sequence[tuple[int, Rollout]],
    *,
    first_counter: int = 0,
    empty_rows: bool = False,
) -> int:
    """Show each rollout's scored candidates and the chosen one, one row per rollout.

    ``{base}/policy/ucb/candidates``: small points coloured by UCB score within the
    rollout (blue = lowest, red = highest), labelled with the score;
    ``{base}/policy/ucb/chosen``: the executed position (``parameters[:3]``), bigger, in
    gold. Rows are at the rollout's start, on its episode and rollout counter; a rollout
    without candidates (mean skill, first rollout, PI2-ES-Cov) gets an empty row, so the
    view shows only the current rollout's choice. Nothing is logged when no rollout has
    candidates, unless ``empty_rows`` (a caller logging rollouts one at a time, once an
    earlier rollout had candidates). Rollout counters start at ``first_counter``.

    Returns
    -------
    int
        Number of rollouts with candidates.
    """
    ordered = sorted(rollouts, key=lambda p: rollout_start(*p))
    xyz, scores, lengths, chosen, labels = [], [], [], [], []
    for _, r in ordered:
        m = r.candidate_positions
        n = 0 if m is None or len(r.parameters) < 3 else m.rows
        lengths.append(n)
        if n:
            s = np.asarray(r.candidate_scores, dtype=float)
            xyz.append(m.to_array())
            scores.append(s)
            chosen.append(r.parameters[:3])
            labels.append(_chosen_label(r, float(s.max())))
    if not ordered or not (chosen or empty_rows):
        return 0
    times = clock.columns(
        [rollout_start(t, r) for t, r in ordered],
        episode=[r.episode for _, r in ordered],
        rollout=first_counter + np.arange(len(ordered)),
    )
    if not chosen:  # rows that clear the previous rollout's choice
        for leaf in ("candidates", "chosen"):
            rec.send_columns(
                f"{base}/policy/ucb/{leaf}",
                indexes=times,
                columns=rr.Points3D.columns(positions=np.zeros((0, 3))).partition(lengths),
            )
        return 0
    colors = [_paths.ramp((s - s.min()) / (float(np.ptp(s)) or 1.0)) for s in scores]
    entity = f"{base}/policy/ucb"
    rec.log(f"{entity}/candidates", rr.Points3D.from_fields(show_labels=False), static=True)
    rec.send_columns(
        f"{entity}/candidates",
        indexes=times,
        columns=rr.Points3D.columns(
            positions=np.concatenate(xyz),
            colors=np.concatenate(colors),
            radii=np.full(sum(lengths), CANDIDATE_RADIUS),
            labels=[f"UCB {v:.1f}" for v in np.concatenate(scores)],
        ).partition(lengths),
    )
    ones = [min(n, 1) for n in lengths]
    rec.send_columns(
        f"{entity}/chosen",
        indexes=times,
        columns=rr.Points3D.columns(
            positions=np.asarray(chosen, dtype=float).reshape(-1, 3),
            colors=np.tile(np.asarray(_paths.COLOR_CHOSEN, np.uint8), (len(chosen), 1)),
            radii=np.full(len(chosen), CHOSEN_RADIUS),
            labels=labels,
        ).partition(ones),
    )
    return len(chosen)
