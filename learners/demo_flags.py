"""Flagging demonstrations that disagree with the rest (docs/algorithms.md §11).

A teacher fails sometimes (a naive one leaves the lid open), and nothing tells the
learner which demonstration failed. Two checks find a demonstration that is not like
the others, from the model fitted on all of them:

- **end state**: a demonstration whose end posterior puts less than
  ``MIN_FINAL_MASS`` of its mass on the final goal states F
  (:func:`learners.reward.final_states_from_ends`, chosen by the majority) ends
  somewhere the majority does not;
- **likelihood**: with at least ``MIN_DEMOS_FOR_Z`` demonstrations, one whose
  log-likelihood per keyframe has a robust z-score
  ``z_i = 0.6745 (l_i - median(l)) / max(MAD(l), MAD_FLOOR)`` below ``Z_THRESHOLD``
  (Iglewicz and Hoaglin's modified z-score) fits the model much worse than the rest.

Arrays in, flags out; what to do with a flagged demonstration (kflog drops it and
refits) is the caller's decision.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

#: Least end-posterior mass on F for a demonstration to agree with the majority.
MIN_FINAL_MASS = 0.5
#: Robust z-score below which a demonstration's per-keyframe log-likelihood is an outlier.
Z_THRESHOLD = -3.5
#: Least MAD (nats per keyframe) in the robust z-score: demonstrations that fit almost
#: equally well would otherwise make a tiny difference an outlier.
MAD_FLOOR = 1.0
#: Fewest demonstrations for the likelihood check (a median of two says nothing).
MIN_DEMOS_FOR_Z = 4
#: 0.6745 = Phi^-1(3/4): makes the MAD a consistent estimate of a normal's sd.
_MAD_SCALE = 0.6745


@dataclass(frozen=True)
class DemoFlag:
    """One flagged demonstration.

    Attributes
    ----------
    index : int
        Position of the demonstration in the input.
    check : {"end_state", "likelihood"}
        The check that flagged it (the end state first when both do).
    score : float
        End-posterior mass on F (end state) or robust z-score (likelihood).
    reason : str
        One sentence for a person.
    """

    index: int
    check: Literal["end_state", "likelihood"]
    score: float
    reason: str


def robust_z(values: np.ndarray, mad_floor: float = MAD_FLOOR) -> np.ndarray:
    """Modified z-scores ``0.6745 (v - median) / max(MAD, mad_floor)``.

    Parameters
    ----------
    values : array of shape (n,)
    mad_floor : float > 0

    Returns
    -------
    array of shape (n,)
    """
    v = np.asarray(values, dtype=float)
    med = float(np.median(v))
    mad = float(np.median(np.abs(v - med)))
    return _MAD_SCALE * (v - med) / max(mad, mad_floor)


def flag_demos(
    end_posteriors: np.ndarray,
    loglik_per_keyframe: np.ndarray,
    final_states: np.ndarray,
    *,
    min_final_mass: float = MIN_FINAL_MASS,
    z_threshold: float = Z_THRESHOLD,
    mad_floor: float = MAD_FLOOR,
    min_demos_for_z: int = MIN_DEMOS_FOR_Z,
) -> list[DemoFlag]:
    """Flag demonstrations by their end state and their likelihood (module docstring).

    Parameters
    ----------
    end_posteriors : array of shape (n_demos, n_goal)
        Each demonstration's goal posterior at its last keyframe.
    loglik_per_keyframe : array of shape (n_demos,)
        log p(demonstration i) / m_i under the model fitted on all of them.
    final_states : int array of shape (n_final,)
        F, chosen from the same end posteriors.
    min_final_mass, z_threshold, mad_floor : float
    min_demos_for_z : int

    Returns
    -------
    list of DemoFlag
        In input order, at most one per demonstration.
    """
    post = np.atleast_2d(np.asarray(end_posteriors, dtype=float))
    ll = np.asarray(loglik_per_keyframe, dtype=float).reshape(-1)
    if len(ll) != len(post):
        raise ValueError(f"{len(post)} end posteriors but {len(ll)} log-likelihoods")
    final = np.asarray(final_states, dtype=int)
    on_final = post[:, final].sum(axis=1)
    z = robust_z(ll, mad_floor) if len(ll) >= min_demos_for_z else np.zeros(len(ll))
    names = ", ".join(str(int(g)) for g in final)
    flags = []
    for i in range(len(ll)):
        low_z = bool(z[i] < z_threshold)
        if on_final[i] < min_final_mass:
            end = int(np.argmax(post[i]))
            reason = (f"ends in goal state {end}, not a final goal state ({names}) where most "
                      f"demonstrations end (end posterior on those {on_final[i]:.2f} < "
                      f"{min_final_mass:g})")
            if low_z:
                reason += f"; its log-likelihood is an outlier too (robust z {z[i]:.1f})"
            flags.append(DemoFlag(i, "end_state", float(on_final[i]), reason))
        elif low_z:
            flags.append(DemoFlag(i, "likelihood", float(z[i]), (
                f"log-likelihood {ll[i]:.1f} nats per keyframe is an outlier (robust z "
                f"{z[i]:.1f} < {z_threshold:g}; median {np.median(ll):.1f})")))
    return flags


__all__ = ["MAD_FLOOR", "MIN_DEMOS_FOR_Z", "MIN_FINAL_MASS", "Z_THRESHOLD", "DemoFlag",
           "flag_demos", "robust_z"]
