"""The saved run: one parquet row per trajectory sample, events as JSON records.

``trajectory.parquet`` holds the columns of `COLUMNS` (plus the reference columns of
`REFERENCE_COLUMNS` when the controller supplied a reference); every column's unit and
meaning are in its schema field metadata (``unit``, ``description``). The table-level
schema metadata carries ``twolink.outcome``, ``twolink.message`` and
``twolink.parameters`` (JSON) so a run can be re-rendered with `trajectory_from_table`
without simulating again. ``events.json`` holds `events_records`. See ``docs/dataset.md``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..model.dynamics import angular_momentum_com
from ..model.kinematics import positions, velocities
from ..model.parameters import RobotParameters
from ..model.state import STATE_NAMES, Mode
from ..sim.trajectory import Event, Trajectory

PathLike = str | os.PathLike[str]

#: name -> (unit, description), in column order. All float64 except ``mode`` (string).
COLUMNS: dict[str, tuple[str, str]] = {
    "t": ("s", "sample time"),
    "mode": ("", "contact mode of the foot: stance, slide or flight"),
    "x": ("m", "foot position, horizontal"),
    "y": ("m", "foot height above the ground"),
    "theta1": ("rad", "angle of link 1 (foot to joint) from the upward vertical, CCW positive, unwrapped"),
    "theta2": ("rad", "interior joint angle (pi = straight), unwrapped"),
    "dx": ("m/s", "foot velocity, horizontal"),
    "dy": ("m/s", "foot velocity, vertical"),
    "dtheta1": ("rad/s", "rate of theta1"),
    "dtheta2": ("rad/s", "rate of theta2"),
    "u": ("N m", "joint torque (generalized force on theta2)"),
    "Fx": ("N", "horizontal ground reaction force on the foot (zero in flight)"),
    "Fy": ("N", "normal ground reaction force on the foot (zero in flight)"),
    "x_com": ("m", "centre of mass, horizontal"),
    "y_com": ("m", "centre of mass, height"),
    "energy": ("J", "total mechanical energy (kinetic + potential, zero potential at ground level)"),
    "L_com": ("kg m^2/s", "angular momentum about the centre of mass, CCW positive"),
}

#: Present only when the trajectory has at least one non-NaN reference value.
REFERENCE_COLUMNS: dict[str, tuple[str, str]] = {
    "theta1_ref": ("rad", "controller reference for theta1 (NaN where none)"),
    "theta2_ref": ("rad", "controller reference for theta2 (NaN where none)"),
    "dtheta1_ref": ("rad/s", "controller reference for dtheta1 (NaN where none)"),
    "dtheta2_ref": ("rad/s", "controller reference for dtheta2 (NaN where none)"),
}

_META_OUTCOME = b"twolink.outcome"
_META_MESSAGE = b"twolink.message"
_META_PARAMETERS = b"twolink.parameters"


def float_array(values: np.ndarray) -> pa.Array:
    """A float64 Arrow array holding ``values`` (no copy when already contiguous float64).

    Built from the buffer directly: ``pa.array`` on a numpy array imports pandas when it is
    installed (to check for a Series), about 0.3 s of a run. NaN stays a value, not a null,
    as with ``pa.array``.
    """
    a = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    return pa.Array.from_buffers(pa.float64(), len(a), [None, pa.py_buffer(a)])


def string_array(values: Sequence[str]) -> pa.Array:
    """A UTF-8 string Arrow array of ``values`` built from its offsets and bytes (see `float_array`)."""
    encoded = [v.encode("utf-8") for v in values]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    np.cumsum([len(b) for b in encoded], out=offsets[1:])
    return pa.StringArray.from_buffers(len(encoded), pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded)))


def column_array(column: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """A float64 column as a read-only numpy array, without the pandas import of ``to_numpy``.

    Columns with nulls or of another type go through ``to_numpy`` (nulls become NaN).
    """
    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    if arr.type != pa.float64() or arr.null_count:
        return arr.to_numpy(zero_copy_only=False).astype(float, copy=False)
    if not len(arr):
        return np.empty(0, dtype=float)
    return np.frombuffer(arr.buffers()[1], dtype=np.float64, count=len(arr), offset=arr.offset * 8)


def _field(name: str, unit: str, description: str) -> pa.Field:
    dtype = pa.string() if name == "mode" else pa.float64()
    return pa.field(name, dtype, nullable=False, metadata={"unit": unit, "description": description})


def mechanical_energy(p: RobotParameters, states: np.ndarray) -> np.ndarray:
    """Total mechanical energy [J] of each column of ``states`` (8, N), vectorised.

    Same quantity as `twolink.model.dynamics.energy`, which only takes one (8,) state.
    """
    r = positions(p, states)
    v = velocities(p, states)
    kinetic = 0.5 * (
        p.m1 * np.sum(v.foot**2, axis=0) + p.m2 * np.sum(v.joint**2, axis=0) + p.m3 * np.sum(v.tip**2, axis=0)
    )
    potential = p.g * (p.m1 * r.foot[1] + p.m2 * r.joint[1] + p.m3 * r.tip[1])
    return kinetic + potential


def has_reference(traj: Trajectory) -> bool:
    """True when any reference value of ``traj`` is not NaN."""
    ref = np.asarray(traj.reference, dtype=float)
    return bool(ref.size) and bool(np.any(~np.isnan(ref)))


def trajectory_table(traj: Trajectory, p: RobotParameters) -> pa.Table:
    """One row per sample of ``traj``, with derived COM, energy and momentum columns.

    Parameters
    ----------
    traj : Trajectory
    p : RobotParameters
        Parameters the trajectory was simulated with (for the derived columns).

    Returns
    -------
    pyarrow.Table
        Columns `COLUMNS` in order, then `REFERENCE_COLUMNS` if `has_reference`.
        Units are in each field's metadata; outcome, message and parameters in the
        schema metadata.
    """
    n = len(traj.t)
    state = np.asarray(traj.state, dtype=float).reshape(n, 8)
    s = state.T.copy()  # (8, N)
    if n:
        s[2] = np.unwrap(s[2])
        s[3] = np.unwrap(s[3])
    force = np.asarray(traj.force, dtype=float).reshape(n, 2)
    com = positions(p, s).com
    data: dict[str, np.ndarray | list[str]] = {
        "t": np.asarray(traj.t, dtype=float),
        "mode": [Mode(m).value for m in traj.mode],
        **{name: s[i] for i, name in enumerate(STATE_NAMES)},
        "u": np.asarray(traj.u, dtype=float).reshape(n),
        "Fx": force[:, 0],
        "Fy": force[:, 1],
        "x_com": com[0],
        "y_com": com[1],
        "energy": mechanical_energy(p, s),
        "L_com": np.asarray(angular_momentum_com(p, s), dtype=float).reshape(n),
    }
    columns = dict(COLUMNS)
    if has_reference(traj):
        ref = np.asarray(traj.reference, dtype=float).reshape(n, 4)
        for i, name in enumerate(REFERENCE_COLUMNS):
            data[name] = ref[:, i]
        columns.update(REFERENCE_COLUMNS)
    fields = [_field(name, unit, desc) for name, (unit, desc) in columns.items()]
    schema = pa.schema(
        fields,
        metadata={
            _META_OUTCOME: traj.outcome.encode(),
            _META_MESSAGE: traj.message.encode(),
            _META_PARAMETERS: json.dumps(p.as_dict(), sort_keys=True).encode(),
        },
    )
    arrays = [string_array(data[f.name]) if f.name == "mode" else float_array(data[f.name]) for f in fields]
    return pa.Table.from_arrays(arrays, schema=schema)


def write_trajectory(path: PathLike, traj: Trajectory, p: RobotParameters) -> pa.Table:
    """Write `trajectory_table` to a parquet file at ``path`` and return the table."""
    table = trajectory_table(traj, p)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, str(path))
    return table


def read_trajectory(path: PathLike, *, as_arrays: bool = False) -> pa.Table | dict[str, np.ndarray]:
    """Read a parquet file written by `write_trajectory`.

    Returns the pyarrow Table (with its field and schema metadata), or with
    ``as_arrays=True`` a dict of numpy arrays (``mode`` as an array of str).
    """
    table = pq.ParquetFile(str(path)).read()  # pq.read_table imports pyarrow.dataset and pandas
    return table_arrays(table) if as_arrays else table


def check_trajectory_table(table: pa.Table) -> pa.Table:
    """``table`` if it has the columns of `COLUMNS` with their types, each mode a `Mode`, and
    the reference columns all or none; else `ValueError` naming the column.

    For a ``trajectory.parquet`` read back from disk (`read_trajectory` reads any parquet file).
    """
    names = set(table.column_names)
    for name in COLUMNS:
        if name not in names:
            raise ValueError(f"column {name}: missing")
        want = pa.string() if name == "mode" else pa.float64()
        if table.schema.field(name).type != want:
            raise ValueError(f"column {name}: {table.schema.field(name).type}, not {want}")
    refs = [name for name in REFERENCE_COLUMNS if name in names]
    if refs and len(refs) != len(REFERENCE_COLUMNS):
        missing = next(name for name in REFERENCE_COLUMNS if name not in names)
        raise ValueError(f"column {missing}: missing (the reference columns come all together)")
    for name in refs:
        if table.schema.field(name).type != pa.float64():
            raise ValueError(f"column {name}: {table.schema.field(name).type}, not {pa.float64()}")
    modes = set(table.column("mode").to_pylist())
    bad = sorted(str(m) for m in modes - {m.value for m in Mode})
    if bad:
        raise ValueError(f"column mode: {bad[0]!r} is not a contact mode (stance, slide, flight)")
    return table


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_event_records(records: Any) -> list[dict[str, Any]]:
    """``records`` if they are `events_records` as ``events.json`` holds them, else `ValueError`
    naming the record and key (``[3].state: ...``)."""
    if not isinstance(records, list):
        raise ValueError("not a JSON list of event records")
    modes = {m.value for m in Mode}
    for i, r in enumerate(records):
        if not isinstance(r, dict):
            raise ValueError(f"[{i}]: not an event record (a JSON object)")
        if not _is_number(r.get("t")):
            raise ValueError(f"[{i}].t: " + ("missing" if "t" not in r else "not a number"))
        if not isinstance(r.get("kind"), str):
            raise ValueError(f"[{i}].kind: " + ("missing" if "kind" not in r else "not a string"))
        for key in ("mode_before", "mode_after"):
            if r.get(key) is not None and r[key] not in modes:
                raise ValueError(f"[{i}].{key}: {r[key]!r} is not a contact mode (stance, slide, flight) or null")
        state = r.get("state")
        if not isinstance(state, list) or len(state) != 8 or not all(v is None or _is_number(v) for v in state):
            raise ValueError(f"[{i}].state: not a list of 8 numbers (x, y, theta1, theta2, dx, dy, dtheta1, dtheta2)")
        if r.get("detail") is not None and not isinstance(r["detail"], dict):
            raise ValueError(f"[{i}].detail: not a JSON object")
    return records


def table_arrays(table: pa.Table) -> dict[str, np.ndarray]:
    """Columns of ``table`` as numpy arrays, in column order."""
    out: dict[str, np.ndarray] = {}
    for name in table.column_names:
        col = table.column(name)
        if name == "mode":
            out[name] = np.array(col.to_pylist(), dtype=str)
        else:
            out[name] = column_array(col)
    return out


def column_units(table: pa.Table) -> dict[str, str]:
    """Unit of each column, read from the schema field metadata."""
    return {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in table.schema}


def table_parameters(table: pa.Table) -> RobotParameters | None:
    """The RobotParameters stored in the schema metadata, or None if absent."""
    raw = (table.schema.metadata or {}).get(_META_PARAMETERS)
    return None if raw is None else RobotParameters(**json.loads(raw))


def _jsonable(obj: Any) -> Any:
    """Convert ``obj`` into plain JSON types; NaN and infinities become None."""
    if isinstance(obj, Enum):
        return _jsonable(obj.value)
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def write_json(path: PathLike, obj: Any) -> None:
    """Write ``obj`` as deterministic JSON: sorted keys, 2-space indent, NaN/inf -> null.

    numpy scalars and arrays, tuples and Enums (their value) are converted.
    """
    text = json.dumps(_jsonable(obj), sort_keys=True, indent=2, allow_nan=False)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(text + "\n", encoding="utf-8")


def read_json(path: PathLike) -> Any:
    """Read a JSON file (null stays None)."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


def events_records(traj: Trajectory) -> list[dict[str, Any]]:
    """The events of ``traj`` as JSON-ready records.

    Each record is ``{t, kind, mode_before, mode_after, state, detail}``: time [s], event
    kind, the modes on either side (strings, or None), the 8-state at the event (after
    any impact map) and the detail dict (``{}`` when there is none).
    """
    records = []
    for e in traj.events:
        rec = e.as_dict()
        rec["detail"] = _jsonable(e.detail or {})
        records.append(_jsonable(rec))
    return records


def event_from_record(record: Mapping[str, Any]) -> Event:
    """Rebuild an Event from one `events_records` record (null state entries become NaN)."""
    state = np.array([np.nan if v is None else v for v in record["state"]], dtype=float)
    mb, ma = record.get("mode_before"), record.get("mode_after")
    return Event(
        t=float(record["t"]),
        kind=str(record["kind"]),
        mode_before=None if mb is None else Mode(mb),
        mode_after=None if ma is None else Mode(ma),
        state=state,
        detail=dict(record.get("detail") or {}),
    )


def trajectory_from_table(
    table: pa.Table | Mapping[str, np.ndarray],
    events: Sequence[Mapping[str, Any]] | None = None,
    *,
    outcome: str | None = None,
    message: str | None = None,
) -> Trajectory:
    """Rebuild a Trajectory from a saved table and its events.json records.

    Parameters
    ----------
    table : pyarrow.Table or mapping of column name to array
        As written by `write_trajectory` (or `table_arrays` of it).
    events : sequence of dict, optional
        `events_records` (e.g. read back from events.json); no events when omitted.
    outcome, message : str, optional
        Default to the values in the table's schema metadata (``"unknown"`` / ``""``
        when the table has none).

    Returns
    -------
    Trajectory
        Samples, modes, torque, force and reference as saved (reference NaN when the
        table has no reference columns).
    """
    meta: Mapping[bytes, bytes] = {}
    if isinstance(table, pa.Table):
        meta = table.schema.metadata or {}
        cols = table_arrays(table)
    else:
        cols = {k: np.asarray(v) for k, v in table.items()}
    n = len(cols["t"])
    state = np.column_stack([np.asarray(cols[name], dtype=float) for name in STATE_NAMES]).reshape(n, 8)
    if all(name in cols for name in REFERENCE_COLUMNS):
        reference = np.column_stack([np.asarray(cols[name], dtype=float) for name in REFERENCE_COLUMNS])
    else:
        reference = np.full((n, 4), np.nan)
    if outcome is None:
        outcome = meta.get(_META_OUTCOME, b"unknown").decode()
    if message is None:
        message = meta.get(_META_MESSAGE, b"").decode()
    return Trajectory(
        t=np.asarray(cols["t"], dtype=float),
        state=state,
        mode=[Mode(str(m)) for m in cols["mode"]],
        u=np.asarray(cols["u"], dtype=float),
        force=np.column_stack([cols["Fx"], cols["Fy"]]).astype(float).reshape(n, 2),
        reference=reference.reshape(n, 4),
        events=[event_from_record(r) for r in (events or [])],
        outcome=outcome,
        message=message,
    )


__all__ = [
    "COLUMNS",
    "REFERENCE_COLUMNS",
    "mechanical_energy",
    "has_reference",
    "float_array",
    "string_array",
    "column_array",
    "trajectory_table",
    "write_trajectory",
    "read_trajectory",
    "check_trajectory_table",
    "check_event_records",
    "table_arrays",
    "column_units",
    "table_parameters",
    "write_json",
    "read_json",
    "events_records",
    "event_from_record",
    "trajectory_from_table",
]
