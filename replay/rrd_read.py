"""Read a saved ``.rrd`` back into plain Python rows (for tests and ``kflog view --check``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
from rerun.chunk import RrdReader

ROW_ID = "rerun.controls.RowId"


@dataclass
class EntityRows:
    """Rows of one entity: static ones, and temporal ones with their timeline values.

    Attributes
    ----------
    static : dict
        Component column name (``Archetype:field``) -> value of the last static row.
    rows : list of dict
        One dict per temporal row: timeline names and component column names -> values.
    """

    static: dict[str, Any] = field(default_factory=dict)
    rows: list[dict[str, Any]] = field(default_factory=list)

    def series(self, component: str, timeline: str) -> list[tuple[Any, Any]]:
        """``(time, value)`` of every row holding ``component``, sorted by ``timeline``."""
        pairs = [
            (r[timeline], r[component])
            for r in self.rows
            if r.get(component) is not None and timeline in r
        ]
        return sorted(pairs, key=lambda p: p[0])

    def last(self, component: str, timeline: str) -> Any:
        """Value of ``component`` in the latest row on ``timeline``, or the static value."""
        s = self.series(component, timeline)
        return s[-1][1] if s else self.static.get(component)


def _pylist(column: pa.Array) -> list[Any]:
    if pa.types.is_duration(column.type) or pa.types.is_timestamp(column.type):
        column = column.cast(pa.int64())
    return column.to_pylist()


def read_rrd(path: str | Path) -> dict[str, EntityRows]:
    """Every entity of the first recording in ``path``, as :class:`EntityRows`.

    Values are what pyarrow's ``to_pylist`` returns: a component batch is a list (one
    entry per instance); times on ``sim_time`` are integer nanoseconds.
    """
    out: dict[str, EntityRows] = {}
    for chunk in RrdReader(path).stream():
        ent = out.setdefault(chunk.entity_path, EntityRows())
        batch = chunk.to_record_batch()
        cols = {n: _pylist(batch.column(n)) for n in batch.schema.names if n != ROW_ID}
        for i in range(batch.num_rows):
            row = {n: v[i] for n, v in cols.items()}
            if chunk.is_static:
                ent.static.update({k: v for k, v in row.items() if v is not None})
            else:
                ent.rows.append(row)
    return out
