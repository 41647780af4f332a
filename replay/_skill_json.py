"""Read the action emissions out of a skill-file JSON (a ``ModelSnapshot``), defensively.

The skill-file layout belongs to ``schemas/skill.py`` / ``kflog/skill/model.py``; this module only
needs the DBN's action emission means (l_A, 7) and covariances (l_A, 7, 7) (or their diagonals
(l_A, 7)). It looks for the keys anywhere in the JSON tree so that nesting changes do not
break the viewer; anything it cannot read yields ``None`` and the caller reports it.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

MEAN_KEYS = ("means_action_", "means_action", "action_means", "mu_action")
COVAR_KEYS = ("covars_action_", "covars_action", "action_covars", "sigma_action")


@dataclass(frozen=True)
class ActionEmissions:
    """Position part of the action emissions.

    Attributes
    ----------
    means : array of shape (l_A, 3)
        Emission mean positions (m) in the object frame.
    covs : array of shape (l_A, 3, 3)
        Position covariances (m^2).
    quats : array of shape (l_A, 4) or None
        Mean orientations (x, y, z, w) when the means have 7 columns.
    """

    means: np.ndarray
    covs: np.ndarray
    quats: np.ndarray | None


def _walk(node: Any) -> Iterator[tuple[str, Any]]:
    if isinstance(node, dict):
        for k, v in node.items():
            yield str(k), v
            yield from _walk(v)
    elif isinstance(node, list) and node and isinstance(node[0], dict | list):
        for v in node:
            if isinstance(v, dict):
                yield from _walk(v)


def _find(tree: Any, keys: tuple[str, ...]) -> Any | None:
    for k, v in _walk(tree):
        if k in keys:
            return v
    return None


def _as_array(value: Any) -> np.ndarray | None:
    if isinstance(value, dict):  # e.g. {"shape": [...], "data": [...]} or a Matrix
        data = value.get("data")
        shape = value.get("shape") or [value.get("rows"), value.get("cols")]
        if data is None or any(s is None for s in shape):
            return None
        try:
            return np.asarray(data, dtype=float).reshape([int(s) for s in shape])
        except (TypeError, ValueError):
            return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    return arr if np.isfinite(arr).all() else None


def _position_covs(covs: np.ndarray | None, n: int) -> np.ndarray:
    if covs is not None and covs.ndim == 3 and covs.shape[0] == n and covs.shape[1] >= 3:
        return covs[:, :3, :3]
    if covs is not None and covs.ndim == 2 and covs.shape[0] == n and covs.shape[1] >= 3:
        return np.stack([np.diag(c[:3]) for c in covs])
    return np.tile(np.eye(3) * 1e-4, (n, 1, 1))


def parse_action_emissions(skill_json: str) -> ActionEmissions | None:
    """Return the action emissions of a skill JSON, or None when they cannot be found.

    Parameters
    ----------
    skill_json : str
        The ``ModelSnapshot.skill_json`` text.

    Returns
    -------
    ActionEmissions or None
        None when the text is not JSON or holds no usable ``means_action_`` array of shape
        (l_A, >=3). Missing or malformed covariances become a 1 cm isotropic placeholder.
    """
    try:
        tree = json.loads(skill_json)
    except (json.JSONDecodeError, TypeError):
        return None
    means = _as_array(_find(tree, MEAN_KEYS))
    if means is None or means.ndim != 2 or means.shape[1] < 3 or means.shape[0] == 0:
        return None
    covs = _position_covs(_as_array(_find(tree, COVAR_KEYS)), means.shape[0])
    quats = None
    if means.shape[1] >= 7:
        q = means[:, 3:7]
        norm = np.linalg.norm(q, axis=1, keepdims=True)
        quats = q / np.where(norm > 0, norm, 1.0)
    return ActionEmissions(means=means[:, :3].copy(), covs=covs, quats=quats)
