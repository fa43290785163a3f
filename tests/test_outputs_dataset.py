"""The parquet dataset and events.json: columns, units, consistency with events, round trip."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pyarrow as pa
import pytest

from twolink.control.base import ZeroTorque
from twolink.model.dynamics import angular_momentum_com, energy
from twolink.model.kinematics import positions
from twolink.model.state import Mode, make_state
from twolink.outputs import dataset as ds
from twolink.sim.hybrid import SimulationOptions, simulate

BASE_COLUMNS = [
    "t", "mode", "x", "y", "theta1", "theta2", "dx", "dy", "dtheta1", "dtheta2",
    "u", "Fx", "Fy", "x_com", "y_com", "energy", "L_com",
]  # fmt: skip
REF_COLUMNS = ["theta1_ref", "theta2_ref", "dtheta1_ref", "dtheta2_ref"]


def assert_same_table(a: pa.Table, b: pa.Table) -> None:
    """Same schema (with field and schema metadata) and same values, NaN equal to NaN."""
    assert a.schema.equals(b.schema, check_metadata=True)
    for name in a.column_names:
        np.testing.assert_array_equal(a.column(name).to_numpy(), b.column(name).to_numpy(), err_msg=name)


@pytest.fixture(scope="module")
def traj_ref(traj):
    """The same run with a synthetic reference defined on the second half of the samples."""
    n = len(traj)
    ref = np.full((n, 4), np.nan)
    ref[n // 2 :] = traj.state[n // 2 :, [2, 3, 6, 7]] + 0.01
    return dataclasses.replace(traj, reference=ref)


def test_columns_dtypes_and_units(traj, params):
    table = ds.trajectory_table(traj, params)
    assert table.column_names == BASE_COLUMNS
    assert table.num_rows == len(traj)
    for f in table.schema:
        assert f.type == (pa.string() if f.name == "mode" else pa.float64()), f.name
        assert b"unit" in f.metadata and b"description" in f.metadata
    units = ds.column_units(table)
    assert units["t"] == "s" and units["theta1"] == "rad" and units["dtheta2"] == "rad/s"
    assert units["u"] == "N m" and units["Fy"] == "N" and units["energy"] == "J"
    assert units["L_com"] == "kg m^2/s" and units["x_com"] == "m"
    assert set(table.column("mode").to_pylist()) <= {"stance", "slide", "flight"}


def test_reference_columns_only_when_present(traj_ref, params):
    table = ds.trajectory_table(traj_ref, params)
    assert table.column_names == BASE_COLUMNS + REF_COLUMNS
    assert all(table.schema.field(c).type == pa.float64() for c in REF_COLUMNS)
    ref = table.column("theta1_ref").to_numpy()
    n = len(traj_ref)
    assert np.isnan(ref[: n // 2]).all() and np.allclose(ref[n // 2 :], traj_ref.reference[n // 2 :, 0])


def test_derived_columns_match_model(traj, params):
    cols = ds.table_arrays(ds.trajectory_table(traj, params))
    e = np.array([energy(params, s) for s in traj.state])
    L = np.array([angular_momentum_com(params, s) for s in traj.state])
    com = np.array([positions(params, s).com for s in traj.state])
    np.testing.assert_allclose(cols["energy"], e, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(cols["L_com"], L, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.column_stack([cols["x_com"], cols["y_com"]]), com, atol=1e-12)
    flight = cols["mode"] == "flight"
    assert flight.any() and (cols["Fx"][flight] == 0).all() and (cols["Fy"][flight] == 0).all()


def test_mode_changes_match_events(traj, params):
    cols = ds.table_arrays(ds.trajectory_table(traj, params))
    mode, t = cols["mode"], cols["t"]
    changes = np.flatnonzero(mode[1:] != mode[:-1]) + 1
    transitions = traj.transitions()
    assert len(changes) == len(transitions) >= 1
    for i, e in zip(changes, transitions):
        assert t[i] == pytest.approx(e.t, abs=1e-12)
        assert (mode[i - 1], mode[i]) == (e.mode_before.value, e.mode_after.value)
    records = ds.events_records(traj)
    assert records[0]["kind"] == "start" and records[0]["mode_after"] == mode[0]
    assert records[-1]["mode_after"] is None and records[-1]["kind"] == traj.outcome == "fell"


def test_events_records_format(traj):
    records = ds.events_records(traj)
    assert len(records) == len(traj.events)
    for rec, e in zip(records, traj.events):
        assert set(rec) == {"t", "kind", "mode_before", "mode_after", "state", "detail"}
        assert rec["t"] == e.t and rec["kind"] == e.kind and len(rec["state"]) == 8
        assert isinstance(rec["detail"], dict)
    touchdown = next(r for r in records if r["kind"] == "touchdown")
    assert len(touchdown["detail"]["impulse"]) == 2
    json.dumps(records, allow_nan=False)  # plain JSON types only


def test_write_json_deterministic(tmp_path):
    obj = {"b": np.float64(np.nan), "a": [np.int64(1), 2.5, float("inf")], "c": (Mode.SLIDE, np.arange(2))}
    p1, p2 = tmp_path / "a.json", tmp_path / "b.json"
    ds.write_json(p1, obj)
    ds.write_json(p2, dict(reversed(list(obj.items()))))
    assert p1.read_bytes() == p2.read_bytes()
    text = p1.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert text.index('"a"') < text.index('"b"') < text.index('"c"')
    assert ds.read_json(p1) == {"a": [1, 2.5, None], "b": None, "c": ["slide", [0, 1]]}


@pytest.mark.parametrize("with_reference", [False, True])
def test_round_trip(tmp_path, traj, traj_ref, params, with_reference):
    src = traj_ref if with_reference else traj
    path = tmp_path / "run" / "trajectory.parquet"
    written = ds.write_trajectory(path, src, params)
    ds.write_json(tmp_path / "run" / "events.json", ds.events_records(src))

    table = ds.read_trajectory(path)
    assert_same_table(table, written)
    assert ds.column_units(table) == ds.column_units(written)
    assert ds.table_parameters(table) == params
    arrays = ds.read_trajectory(path, as_arrays=True)
    assert list(arrays) == table.column_names and arrays["mode"].dtype.kind == "U"

    back = ds.trajectory_from_table(table, ds.read_json(tmp_path / "run" / "events.json"))
    assert back.outcome == src.outcome and back.message == src.message
    np.testing.assert_array_equal(back.t, src.t)
    np.testing.assert_array_equal(back.state, src.state)
    np.testing.assert_array_equal(back.u, src.u)
    np.testing.assert_array_equal(back.force, src.force)
    np.testing.assert_array_equal(back.reference, src.reference)
    assert back.mode == src.mode
    assert len(back.events) == len(src.events)
    for a, b, rec in zip(back.events, src.events, ds.events_records(src)):
        assert (a.t, a.kind, a.mode_before, a.mode_after) == (b.t, b.kind, b.mode_before, b.mode_after)
        np.testing.assert_array_equal(a.state, b.state)
        assert a.detail == rec["detail"]
    # A re-rendered table from the reconstructed trajectory is the same table.
    assert_same_table(ds.trajectory_table(back, params), written)
    # Dict-of-arrays input works too.
    assert ds.trajectory_from_table(arrays, outcome="x").outcome == "x"


def test_empty_trajectory(params):
    tr = simulate(params, ZeroTorque(), make_state(theta1=2.0, theta2=1.02), SimulationOptions(t_final=0.1))
    assert len(tr) == 0
    table = ds.trajectory_table(tr, params)
    assert table.num_rows == 0 and table.column_names == BASE_COLUMNS
    assert len(ds.trajectory_from_table(table, ds.events_records(tr)).events) == len(tr.events)
