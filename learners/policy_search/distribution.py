"""The immutable Gaussian search distribution over one action state's pose."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learners.policy_search.defaults import POSITION_STD, QUATERNION_STD
from learners.quaternion import align_hemisphere, normalize_poses

#: Dimension of a policy parameter: position (3, m) and quaternion (4, x y z w).
POSE_DIM = 7



def initial_covariance(
    position_std: float = POSITION_STD, quaternion_std: float = QUATERNION_STD
) -> np.ndarray:
    """Diagonal initial exploration covariance, array of shape (7, 7)."""
    return np.diag([position_std**2] * 3 + [quaternion_std**2] * 4)


@dataclass(frozen=True)
class SearchDistribution:
    """N(mean, covariance) over 7-D poses; samples have their quaternion re-normalised.

    Attributes
    ----------
    mean : array of shape (7,)
        Position and unit quaternion (x, y, z, w).
    covariance : array of shape (7, 7)
        Symmetric positive definite, in the 7-D pose coordinates.
    """

    mean: np.ndarray
    covariance: np.ndarray

    def __post_init__(self) -> None:
        mean = normalize_poses(np.asarray(self.mean, dtype=float).reshape(POSE_DIM))
        cov = np.asarray(self.covariance, dtype=float)
        if cov.shape != (POSE_DIM, POSE_DIM):
            raise ValueError(f"covariance must have shape (7, 7) (got {cov.shape})")
        if not np.allclose(cov, cov.T, atol=1e-12):
            raise ValueError("covariance must be symmetric")
        mean.setflags(write=False)
        cov = cov.copy()
        cov.setflags(write=False)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "covariance", cov)

    @classmethod
    def exact(cls, mean: np.ndarray, covariance: np.ndarray) -> SearchDistribution:
        """A distribution holding ``mean`` bit for bit (no re-normalisation).

        For distributions read back from a log (``kflog reupdate``): re-normalising an
        already unit quaternion can change its last bits, and the update would then
        differ from the logged one by an ulp.
        """
        out = cls(mean, covariance)
        exact = np.array(mean, dtype=float).reshape(POSE_DIM)
        exact.setflags(write=False)
        object.__setattr__(out, "mean", exact)
        return out

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Draw n poses, array of shape (n, 7), quaternions re-normalised and put in
        the mean's hemisphere."""
        raw = rng.multivariate_normal(self.mean, self.covariance, size=n, method="cholesky")
        poses = normalize_poses(raw)
        poses[:, 3:7] = align_hemisphere(poses[:, 3:7], self.mean[3:7], normalise=False)
        return poses

    @property
    def position_std(self) -> np.ndarray:
        """Per-axis position std (m), array of shape (3,)."""
        return np.sqrt(np.diag(self.covariance)[:3])
