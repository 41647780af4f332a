"""Goal features: point cloud -> fixed descriptor -> PCA -> <= 8 dims (docs/algorithms.md §1).

Two pieces:

- an *encoder*, anything with ``name``, ``dim``, ``encode(cloud) -> (D,)`` and
  ``get_config() -> dict`` (the ``PointCloudEncoder`` protocol). It is skill-agnostic,
  fixed and deterministic: it sees one cloud and learns nothing. The default is
  ``GridDescriptor``; register your own with ``register_encoder`` so skill files that
  name it can be loaded.
- ``GoalFeatureModel``: a PCA fitted on the descriptors of one skill's demonstrations,
  whose parameters are plain arrays saved in the skill file.

``GridDescriptor`` (name ``"grid-occupancy-v1"``), for a cloud of N points (object frame, m):

1. occupancy: each point is split over the 8 cells around it of a fixed
   ``shape`` grid spanning the box [lower, upper] (trilinear weights, points outside
   the box clamped to the border cells), divided by N, so the block sums to one and
   changes smoothly as the object moves;
2. height histogram: the same, in 1-D, over ``n_height_bins`` bins of z in
   [lower_z, upper_z];
3. moments (metres, times ``moment_weight``): centroid (3), standard deviation along
   x, y, z (3), signed square roots of the xy, xz, yz covariances (3).

Non-finite points are dropped; an empty cloud gives the zero vector. Cost: a few
``bincount`` calls, well under a millisecond for 5k points.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class PointCloudEncoder(Protocol):
    """A fixed, deterministic map from a point cloud to a descriptor vector."""

    name: str

    @property
    def dim(self) -> int:
        """Length D of the descriptor."""
        ...

    def encode(self, cloud: np.ndarray) -> np.ndarray:
        """Map an array of shape (N, 3) (object frame, metres) to one of shape (D,)."""
        ...

    def get_config(self) -> dict[str, Any]:
        """JSON-serialisable keyword arguments that rebuild this encoder."""
        ...


def _splat_weights(u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Linear-interpolation cell indices and weights along one axis.

    Parameters
    ----------
    u : array of shape (N,): continuous cell coordinate (cell centres at 0..n-1)
    n : int, number of cells

    Returns
    -------
    idx : int array of shape (2, N): lower and upper cell
    w : array of shape (2, N): their weights, summing to one
    """
    u = np.clip(u, 0.0, n - 1.0)
    i0 = np.minimum(np.floor(u).astype(np.intp), max(n - 2, 0))
    f = u - i0
    i1 = np.minimum(i0 + 1, n - 1)
    return np.stack([i0, i1]), np.stack([1.0 - f, f])


#: Most cells a ``GridDescriptor`` grid (or its height histogram) may have.
MAX_CELLS = 1 << 20


def _numbers(name: str, value: Any, n: int | None, *, integer: bool = False) -> np.ndarray:
    """``value`` as ``n`` finite numbers (one number when ``n`` is None; integers with
    ``integer``), else a ValueError naming ``name`` and the value (None, strings and
    booleans are not numbers)."""
    kind = "integers" if integer else "finite numbers"
    if n is None:
        items: list | None = [value]
    else:
        items = list(value) if isinstance(value, list | tuple | np.ndarray) else None
    ok = items is not None and len(items) == (n or 1) and all(
        isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
        and np.isfinite(v) and (not integer or float(v).is_integer()) for v in items)
    if not ok:
        what = f"{n} {kind}" if n else ("an integer" if integer else "a finite number")
        raise ValueError(f"{name} must be {what} (got {value!r:.80})")
    return np.asarray(items, dtype=float)


class GridDescriptor:
    """Soft occupancy grid + height histogram + moments (see the module docstring).

    Parameters
    ----------
    lower, upper : sequences of 3 floats
        Corners of the box (object frame, m) the grid spans.
    shape : sequence of 3 ints
        Cells along x, y, z.
    n_height_bins : int
    moment_weight : float
        Scale of the moment block relative to the occupancy blocks.
    """

    name = "grid-occupancy-v1"

    def __init__(
        self,
        *,
        lower: Sequence[float] = (-0.5, -0.3, -0.05),
        upper: Sequence[float] = (0.5, 0.3, 0.45),
        shape: Sequence[int] = (16, 8, 8),
        n_height_bins: int = 16,
        moment_weight: float = 3.0,
    ) -> None:
        self.lower = _numbers("lower", lower, 3)
        self.upper = _numbers("upper", upper, 3)
        self.shape = tuple(int(s) for s in _numbers("shape", shape, 3, integer=True))
        self.n_height_bins = int(_numbers("n_height_bins", n_height_bins, None, integer=True)[0])
        self.moment_weight = float(_numbers("moment_weight", moment_weight, None)[0])
        if int(np.prod(self.shape)) > MAX_CELLS or self.n_height_bins > MAX_CELLS:
            raise ValueError(f"shape {list(self.shape)} and n_height_bins {self.n_height_bins} "
                             f"must give at most {MAX_CELLS} cells each")
        if np.any(self.upper <= self.lower) or min(self.shape) < 1 or self.n_height_bins < 1:
            raise ValueError(
                f"need upper > lower and positive cell counts (got lower={lower}, "
                f"upper={upper}, shape={shape}, n_height_bins={n_height_bins})"
            )

    @property
    def dim(self) -> int:
        """Descriptor length: cells + height bins + 9 moments."""
        return int(np.prod(self.shape)) + self.n_height_bins + 9

    def get_config(self) -> dict[str, Any]:
        """Keyword arguments that rebuild this encoder (JSON-serialisable)."""
        return {
            "lower": self.lower.tolist(),
            "upper": self.upper.tolist(),
            "shape": list(self.shape),
            "n_height_bins": self.n_height_bins,
            "moment_weight": self.moment_weight,
        }

    def encode(self, cloud: np.ndarray) -> np.ndarray:
        """Descriptor of one cloud.

        Parameters
        ----------
        cloud : array of shape (N, 3), object frame, metres (float32 or float64)

        Returns
        -------
        array of shape (D,), float64
        """
        p = np.asarray(cloud, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"a point cloud must have shape (N, 3) (got {p.shape})")
        p = p[np.isfinite(p).all(axis=1)]
        if len(p) == 0:
            return np.zeros(self.dim)
        n_cells = int(np.prod(self.shape))
        return np.concatenate([self._occupancy(p, n_cells), self._heights(p), self._moments(p)])

    def _occupancy(self, p: np.ndarray, n_cells: int) -> np.ndarray:
        u = (p - self.lower) / (self.upper - self.lower) * self.shape - 0.5
        (ix, wx), (iy, wy), (iz, wz) = (_splat_weights(u[:, j], self.shape[j]) for j in range(3))
        sy, sz = self.shape[1], self.shape[2]
        flat = (ix[:, None, None] * sy + iy[None, :, None]) * sz + iz[None, None, :]
        w = wx[:, None, None] * wy[None, :, None] * wz[None, None, :]
        occ = np.bincount(flat.reshape(-1), weights=w.reshape(-1), minlength=n_cells)
        return occ / len(p)

    def _heights(self, p: np.ndarray) -> np.ndarray:
        nb = self.n_height_bins
        u = (p[:, 2] - self.lower[2]) / (self.upper[2] - self.lower[2]) * nb - 0.5
        idx, w = _splat_weights(u, nb)
        return np.bincount(idx.reshape(-1), weights=w.reshape(-1), minlength=nb) / len(p)

    def _moments(self, p: np.ndarray) -> np.ndarray:
        c = p.mean(axis=0)
        d = p - c
        cov = d.T @ d / len(p)
        cross = np.array([cov[0, 1], cov[0, 2], cov[1, 2]])
        m = np.concatenate([c, np.sqrt(np.diag(cov)), np.sign(cross) * np.sqrt(np.abs(cross))])
        return self.moment_weight * m


#: Encoder factories by name; a skill file names its encoder and its config.
ENCODERS: dict[str, Callable[..., PointCloudEncoder]] = {GridDescriptor.name: GridDescriptor}


def register_encoder(name: str, factory: Callable[..., PointCloudEncoder]) -> None:
    """Make an encoder available to ``make_encoder`` (and so to skill-file loading)."""
    ENCODERS[name] = factory


def make_encoder(name: str, config: dict[str, Any] | None = None) -> PointCloudEncoder:
    """Build a registered encoder from its name and ``get_config()`` output.

    Raises
    ------
    ValueError
        If ``name`` is not registered.
    """
    if name not in ENCODERS:
        raise ValueError(
            f"unknown point-cloud encoder {name!r}; registered: {', '.join(sorted(ENCODERS))} "
            "(register yours with learners.features.register_encoder)"
        )
    factory, config = ENCODERS[name], dict(config or {})
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):  # no signature to inspect: let the factory judge
        params = None
    if params is not None and not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        unknown = sorted(set(config) - set(params))
        if unknown:
            raise ValueError(f"encoder {name!r} has no option {unknown[0]!r} (options: "
                             f"{', '.join(k for k in params if k != 'self')})")
    return factory(**config)


def encode_clouds(encoder: PointCloudEncoder, clouds: Sequence[np.ndarray]) -> np.ndarray:
    """Descriptors of several clouds, shape (n_clouds, D)."""
    return np.stack([encoder.encode(c) for c in clouds]) if len(clouds) else np.zeros((0, 0))


class GoalFeatureModel:
    """PCA of descriptors -> goal features y (<= ``n_components`` dims).

    Parameters
    ----------
    n_components : int
        Maximum number of features (8 in docs/algorithms.md §1); fewer if the descriptors'
        rank is lower.
    whiten : bool
        False: all scores are divided by one scale, the standard deviation of the
        first component on the fitting data, so features are O(1) and keep their
        relative variances. True: each component is divided by its own.

    Sign convention: each component's largest-magnitude loading is positive.
    """

    def __init__(self, *, n_components: int = 8, whiten: bool = False) -> None:
        self.n_components = n_components
        self.whiten = whiten

    def fit(self, descriptors: np.ndarray | Sequence[np.ndarray]) -> GoalFeatureModel:
        """Fit the PCA.

        Parameters
        ----------
        descriptors : array of shape (n, D) or list of n arrays of shape (D,), n >= 2

        Returns
        -------
        self
        """
        x = np.asarray(descriptors, dtype=float)
        if x.ndim != 2 or len(x) < 2:
            raise ValueError(f"need descriptors of shape (n >= 2, D) (got {x.shape})")
        if not np.isfinite(x).all():
            raise ValueError("descriptors contain non-finite values")
        if self.n_components < 1:
            raise ValueError(f"n_components must be >= 1 (got {self.n_components})")
        self.mean_ = x.mean(axis=0)
        _, s, vt = np.linalg.svd(x - self.mean_, full_matrices=False)
        rank = int(np.sum(s > s[0] * max(x.shape) * np.finfo(float).eps)) if s[0] > 0 else 0
        if rank == 0:
            raise ValueError("all descriptors are identical: no goal feature can be learned")
        k = min(self.n_components, rank)
        vt = vt[:k]
        big = np.argmax(np.abs(vt), axis=1)
        vt = vt * np.sign(vt[np.arange(k), big])[:, None]
        self.components_ = vt
        self.explained_variance_ = s[:k] ** 2 / (len(x) - 1)
        return self

    @property
    def n_features_(self) -> int:
        """Number of goal features produced."""
        return len(self.components_)

    def _scale(self) -> np.ndarray:
        ev = self.explained_variance_
        return np.sqrt(ev) if self.whiten else np.full(len(ev), np.sqrt(ev[0]))

    def transform(self, descriptors: np.ndarray) -> np.ndarray:
        """Goal features of descriptors: (D,) -> (k,), or (n, D) -> (n, k)."""
        x = np.asarray(descriptors, dtype=float)
        if x.shape[-1] != len(self.mean_):
            raise ValueError(
                f"descriptor has {x.shape[-1]} values but the PCA was fitted on {len(self.mean_)}"
            )
        return (x - self.mean_) @ self.components_.T / self._scale()

    def fit_transform(self, descriptors: np.ndarray | Sequence[np.ndarray]) -> np.ndarray:
        """``fit`` then ``transform`` the same descriptors, shape (n, k)."""
        return self.fit(descriptors).transform(np.asarray(descriptors, dtype=float))

    def get_params_arrays(self) -> dict[str, Any]:
        """Plain arrays and values that rebuild the fitted model (for the skill file)."""
        return {
            "n_components": int(self.n_components),
            "whiten": bool(self.whiten),
            "mean": self.mean_.copy(),
            "components": self.components_.copy(),
            "explained_variance": self.explained_variance_.copy(),
        }

    @classmethod
    def from_arrays(cls, params: dict[str, Any]) -> GoalFeatureModel:
        """Rebuild from ``get_params_arrays()`` output."""
        model = cls(n_components=int(params["n_components"]), whiten=bool(params["whiten"]))
        model.mean_ = np.asarray(params["mean"], dtype=float)
        model.components_ = np.atleast_2d(np.asarray(params["components"], dtype=float))
        model.explained_variance_ = np.asarray(params["explained_variance"], dtype=float)
        if model.components_.shape != (len(model.explained_variance_), len(model.mean_)):
            raise ValueError(
                f"components must have shape ({len(model.explained_variance_)}, "
                f"{len(model.mean_)}) (got {model.components_.shape})"
            )
        return model


__all__ = [
    "ENCODERS",
    "GoalFeatureModel",
    "GridDescriptor",
    "PointCloudEncoder",
    "encode_clouds",
    "make_encoder",
    "register_encoder",
]
