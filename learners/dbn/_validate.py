"""Input checks for the DBN. Errors carry the demonstration index for the caller."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Size of an action observation: position (3) + quaternion x, y, z, w (4).
ACTION_DIM = 7


class DemoError(ValueError):
    """A demonstration is unusable. ``index`` is its position in the list given to ``fit``."""

    def __init__(self, index: int, reason: str) -> None:
        self.index = index
        self.reason = reason
        super().__init__(f"demo {index}: {reason}")


def check_sequence(
    x: np.ndarray, y: np.ndarray, index: int, n_goal_features: int | None, min_keyframes: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Validate one (X, Y) pair.

    Parameters
    ----------
    x : array of shape (m, 7)
    y : array of shape (m, d)
    index : int, the demo's position (for the message)
    n_goal_features : int or None, the required d (None: any)
    min_keyframes : int, 2 for learning, 1 for decoding

    Returns
    -------
    x, y as float arrays.

    Raises
    ------
    DemoError
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim != 2 or x.shape[1] != ACTION_DIM:
        raise DemoError(index, f"action poses must have shape (n_keyframes, 7) (got {x.shape})")
    if y.ndim != 2:
        raise DemoError(index, f"goal features must have shape (n_keyframes, d) (got {y.shape})")
    if len(x) != len(y):
        raise DemoError(index, f"{len(x)} action poses but {len(y)} goal-feature rows")
    if len(x) < min_keyframes:
        raise DemoError(
            index, f"has {len(x)} keyframe(s); a demonstration needs at least {min_keyframes}"
        )
    if n_goal_features is not None and y.shape[1] != n_goal_features:
        raise DemoError(
            index, f"has {y.shape[1]} goal features but {n_goal_features} are expected"
        )
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise DemoError(index, "contains non-finite values (NaN or inf)")
    norms = np.linalg.norm(x[:, 3:], axis=1)
    if np.any(norms < 1e-6):
        raise DemoError(index, f"keyframe {int(np.argmin(norms))} has a zero quaternion")
    return x, y


def check_demos(
    demos: Sequence[tuple[np.ndarray, np.ndarray]],
    n_goal_features: int | None = None,
    min_keyframes: int = 2,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Validate a list of demonstrations.

    Parameters
    ----------
    demos : list of (X, Y), X of shape (m_i, 7), Y of shape (m_i, d)
    n_goal_features : int or None
        Required d; None takes it from the first demo.
    min_keyframes : int

    Returns
    -------
    xs, ys : lists of float arrays

    Raises
    ------
    ValueError
        If the list is empty.
    DemoError
        Naming the first bad demonstration.
    """
    if len(demos) == 0:
        raise ValueError("no demonstrations given (the list is empty)")
    xs, ys = [], []
    for i, demo in enumerate(demos):
        if len(demo) != 2:
            raise DemoError(i, f"must be a pair (X, Y) (got {len(demo)} items)")
        x, y = check_sequence(demo[0], demo[1], i, n_goal_features, min_keyframes)
        if n_goal_features is None:
            n_goal_features = y.shape[1]
        xs.append(x)
        ys.append(y)
    return xs, ys


__all__ = ["ACTION_DIM", "DemoError", "check_demos", "check_sequence"]
