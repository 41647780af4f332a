"""Shared field types and the base class of every kflog message.

Every message is a frozen pydantic v2 model. Validation happens at construction:
numbers must be finite, indices non-negative, quaternions of unit norm (within
``QUAT_TOL``, then normalised), vectors of the documented length. A failure raises
``pydantic.ValidationError`` whose text names the field and the offending value.
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

#: Tolerance on the norm of a quaternion before it is normalised.
QUAT_TOL = 1e-3


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError(f"must be a finite number (got {v!r})")
    return v


Finite = Annotated[float, AfterValidator(_finite)]
NonNegInt = Annotated[int, Field(ge=0)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


def _unit_quat(q: list[float]) -> list[float]:
    n = math.sqrt(sum(c * c for c in q))
    if abs(n - 1.0) > QUAT_TOL:
        raise ValueError(
            f"quaternion (x, y, z, w) must have unit norm within {QUAT_TOL} (got norm {n:.6f} "
            f"for {q!r})"
        )
    return [c / n for c in q]


Quat = Annotated[
    list[Finite], Field(min_length=4, max_length=4), AfterValidator(_unit_quat)
]


class KflogMessage(BaseModel):
    """Base of every kflog message: frozen, no unknown fields, named and versioned.

    Subclasses set ``schema_name`` (the MCAP schema name, ``kflog.<Name>``) and
    ``schema_version`` (an integer, bumped only by adding fields; see README
    "Schema versions"). ``encoding`` is ``"kflog"`` when the protobuf description is
    derived from the model, or the full name of a Foxglove well-known schema.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", arbitrary_types_allowed=True)

    schema_name: ClassVar[str] = ""
    schema_version: ClassVar[int] = 1
    encoding: ClassVar[str] = "kflog"


class Pose(BaseModel):
    """A rigid pose: position in metres and unit quaternion (x, y, z, w)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    position: Vec3
    orientation: Quat

    def to_array(self) -> np.ndarray:
        """Return the pose as an array of shape (7,): x, y, z, qx, qy, qz, qw."""
        return np.asarray([*self.position, *self.orientation], dtype=float)

    @classmethod
    def from_array(cls, a: np.ndarray | list[float]) -> Pose:
        """Build from an array of shape (7,): x, y, z, qx, qy, qz, qw."""
        a = [float(v) for v in np.asarray(a, dtype=float).reshape(-1)]
        if len(a) != 7:
            raise ValueError(f"a pose array needs 7 values (got {len(a)})")
        return cls(position=a[:3], orientation=a[3:])


class Matrix(BaseModel):
    """A dense matrix stored row-major: ``data`` has ``rows * cols`` finite values."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    rows: NonNegInt
    cols: NonNegInt
    data: list[Finite]

    @model_validator(mode="after")
    def _check_size(self) -> Matrix:
        if len(self.data) != self.rows * self.cols:
            raise ValueError(
                f"data must have rows*cols = {self.rows * self.cols} values (got {len(self.data)})"
            )
        return self

    def to_array(self) -> np.ndarray:
        """Return an array of shape (rows, cols)."""
        return np.asarray(self.data, dtype=float).reshape(self.rows, self.cols)

    @classmethod
    def from_array(cls, a: np.ndarray) -> Matrix:
        """Build from a 2-D array."""
        a = np.asarray(a, dtype=float)
        if a.ndim != 2:
            raise ValueError(f"a matrix needs a 2-D array (got shape {a.shape})")
        return cls(rows=a.shape[0], cols=a.shape[1], data=a.reshape(-1).tolist())
