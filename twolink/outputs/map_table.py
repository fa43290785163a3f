"""``map.parquet``: one row per point of a gait map.

Columns, in order: ``index`` (int64, the point's place in the grid, first key slowest), one
column per grid key named by its dotted key (float64 when every value is a number, else the
value as JSON text), ``outcome``, ``reason``, ``message`` (strings), then the metrics of
`twolink.experiment.points.MAP_COLUMNS` (float64, or int64 for counts; null where a point
has no such value). Each field's metadata carries ``unit`` and ``description``, as in
``trajectory.parquet``; the schema metadata carries ``twolink.grid`` (JSON: the keys and
their values) and ``twolink.code_version``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["map_table", "read_map_rows", "write_map_table"]

_META_GRID = b"twolink.grid"
_META_CODE = b"twolink.code_version"
_FIXED = {
    "outcome": "what happened at the point (hopped, slid, no_drift_cancellation, fell, build_error, invalid, ...)",
    "reason": "why: the controller's cause, the spec key at fault, or the outcome itself",
    "message": "the run's own one-line explanation",
}


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def map_table(
    rows: Sequence[Mapping[str, Any]], axes: Sequence[tuple[str, Sequence[Any]]],
    columns: Mapping[str, tuple[str, str]], key_units: Mapping[str, str], code_version: str,
    int_columns: frozenset[str] = frozenset(),
) -> pa.Table:
    """The rows as an arrow table with units in the field metadata (see the module docstring)."""
    fields, arrays = [], []

    def add(name: str, dtype: pa.DataType, values: list[Any], unit: str, description: str) -> None:
        fields.append(pa.field(name, dtype, nullable=True, metadata={"unit": unit, "description": description}))
        arrays.append(pa.array(values, type=dtype))

    add("index", pa.int64(), [r["index"] for r in rows], "", "point index in the grid (first key varies slowest)")
    for key, values in axes:
        column = [r[key] for r in rows]
        if _numeric(values):
            add(key, pa.float64(), [float(v) for v in column], key_units.get(key, ""), "grid key")
        else:
            add(key, pa.string(), [json.dumps(v) for v in column], key_units.get(key, ""), "grid key (JSON text)")
    for name, description in _FIXED.items():
        add(name, pa.string(), [r.get(name) for r in rows], "", description)
    for name, (unit, description) in columns.items():
        dtype = pa.int64() if name in int_columns else pa.float64()
        add(name, dtype, [r.get(name) for r in rows], unit, description)
    meta = {_META_GRID: json.dumps([{"key": k, "values": list(v)} for k, v in axes]).encode(),
            _META_CODE: code_version.encode()}
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))


def write_map_table(path: str | os.PathLike[str], table: pa.Table) -> None:
    """Write the table as parquet."""
    pq.write_table(table, str(path))


def read_map_rows(path: str | os.PathLike[str]) -> tuple[list[dict[str, Any]], list[tuple[str, list[Any]]]]:
    """Rows (grid keys decoded back to their values) and the grid axes of a ``map.parquet``."""
    table = pq.read_table(str(path))
    axes = [(a["key"], a["values"]) for a in json.loads(table.schema.metadata[_META_GRID])]
    rows = table.to_pylist()
    for key, values in axes:
        if not _numeric(values):
            for r in rows:
                r[key] = json.loads(r[key])
    return rows, axes
