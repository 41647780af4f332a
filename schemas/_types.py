"""Shared field types and the base class of every kflog message.

Every message is a frozen pydantic v2 model. Validation happens at construction:
numbers must be finite, indices non-negative, quaternions of unit norm (within
``QUAT_TOL``, then normalised), vectors of the documented length, and positions,
translations and points within the workspace (``WORKSPACE_BOUND_M``). A failure raises
``pydantic.ValidationError`` whose text names the field and the offending value.
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

#: Tolerance on the norm of a quaternion before it is normalised.
QUAT_TOL = 1e-3
#: Largest magnitude (m) of any coordinate of a position, translation or cloud point.
#: kflog's robots work on a table (the Panda reaches 0.855 m); 100 m leaves room for a
#: mobile base in a building's map frame and refuses what is no measurement: a
#: corrupted transform (1e300 m), or millimetres taken for metres on a far frame.
#: Every message model checks it when built, so both writing (``kflog import ros2``,
#: every command) and reading (``LogReader``: ``kflog info``, ``learn``, ``view``)
#: refuse such a log, naming the frame, the log time and the value.
WORKSPACE_BOUND_M = 100.0
_AXES = "xyz"


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError(f"must be a finite number (got {v!r})")
    return v


def beyond_workspace(values: np.ndarray | list[float]) -> tuple[int, float] | None:
    """The first finite coordinate outside +-``WORKSPACE_BOUND_M``: (flat index, value).

    NaN (an invalid pixel of an organised cloud) is not a coordinate and is skipped.
    Returns None when every coordinate is within the bound.
    """
    a = np.asarray(values)
    if a.size == 0:
        return None
    if a.ndim == 2 and not a.flags.c_contiguous:  # a view of interleaved cloud data
        whole = _whole_rows(a)
        if whole is not None:
            if not _float32_beyond(whole, a.shape[1]):
                return None
        elif all(-WORKSPACE_BOUND_M <= np.fmin.reduce(c) and np.fmax.reduce(c)
                 <= WORKSPACE_BOUND_M for c in (a[:, j] for j in range(a.shape[1]))):
            return None
    else:
        flat = a.reshape(-1)
        lo, hi = np.fmin.reduce(flat), np.fmax.reduce(flat)
        if not (lo < -WORKSPACE_BOUND_M or hi > WORKSPACE_BOUND_M):
            return None  # (also when all are NaN)
    with np.errstate(invalid="ignore"):
        bad = np.flatnonzero(np.abs(np.asarray(a, dtype=np.float64)) > WORKSPACE_BOUND_M)
    if bad.size == 0:  # e.g. every coordinate NaN (a column's min and max are then NaN)
        return None
    i = int(bad[0])
    return i, float(a.reshape(-1)[i])


#: Bits of float32 100.0 (``WORKSPACE_BOUND_M``) and of +inf: for |x| as bits (sign
#: cleared), ``_BOUND_BITS < bits < _INF_BITS`` means finite and beyond the bound.
_BOUND_BITS = int(np.float32(WORKSPACE_BOUND_M).view(np.uint32))
_INF_BITS = 0x7F800000


def _whole_rows(a: np.ndarray) -> np.ndarray | None:
    """The rows of a strided float32 (n, k) view, padding included, as one contiguous
    (n, stride / 4) array over the same memory; None when that would read outside the
    memory ``a`` comes from (then the caller takes the slow, column-wise way)."""
    from numpy.lib.array_utils import byte_bounds

    if a.dtype != np.float32 or a.strides[1] != 4 or a.strides[0] % 4 or a.shape[0] < 1:
        return None
    width = a.strides[0] // 4
    if width < a.shape[1]:
        return None
    base = a
    while isinstance(base.base, np.ndarray):
        base = base.base
    wide = np.lib.stride_tricks.as_strided(a, shape=(a.shape[0], width),
                                           strides=(a.strides[0], 4), writeable=False)
    lo, hi = byte_bounds(wide)
    b_lo, b_hi = byte_bounds(base)
    if lo < b_lo or hi > b_hi or not wide.flags.c_contiguous:
        return None
    return wide


def _float32_beyond(wide: np.ndarray, k: int) -> bool:
    """True if a finite value of the first ``k`` columns of ``wide`` (n, w) float32
    (contiguous) is beyond the bound; the other columns (colours) are ignored. Works on
    the bits, in contiguous passes: ~10x faster than reducing a strided view."""
    bits = wide.view(np.uint32) & np.uint32(0x7FFFFFFF)
    bits[:, k:] = 0
    return bool(np.any((bits > _BOUND_BITS) & (bits < _INF_BITS)))


def check_in_workspace(values: np.ndarray | list[float], what: str, *,
                       points: bool = False) -> None:
    """Raise ValueError when a coordinate of ``values`` is outside the workspace.

    Parameters
    ----------
    values : array of shape (3,), or (n, 3) with ``points``
        Metres.
    what : str
        What the values are, e.g. ``"translation of 'hand' in 'base'"`` (frame names
        quoted with ``repr``, so no control character reaches a terminal).
    points : bool
        ``values`` are cloud points: the message names the point's row.
    """
    found = beyond_workspace(values)
    if found is None:
        return
    i, v = found
    where = f"point {i // 3} {_AXES[i % 3]}" if points else _AXES[i % 3]
    raise ValueError(f"{what}: {where} = {v:.6g} m is beyond the workspace bound of "
                     f"+-{WORKSPACE_BOUND_M:g} m (schemas.WORKSPACE_BOUND_M)")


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
