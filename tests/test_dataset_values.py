"""The dataset's values against the model, recomputed independently; every unit; modes at events;
theta1/theta2 unwrapping on data that needs it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from helpers import energy_independent, point_kinematics
from twolink.control.base import ConstantTorque
from twolink.control.stance import alpha
from twolink.control.zero_dynamics import equilibrium
from twolink.model.parameters import RobotParameters
from twolink.outputs import dataset as ds
from twolink.sim.hybrid import SimulationOptions, simulate

#: Written out from docs/dataset.md, not from the code's constants.
UNITS = {
    "t": "s", "mode": "", "x": "m", "y": "m", "theta1": "rad", "theta2": "rad", "dx": "m/s", "dy": "m/s",
    "dtheta1": "rad/s", "dtheta2": "rad/s", "u": "N m", "Fx": "N", "Fy": "N", "x_com": "m", "y_com": "m",
    "energy": "J", "L_com": "kg m^2/s",
}
REF_UNITS = {"theta1_ref": "rad", "theta2_ref": "rad", "dtheta1_ref": "rad/s", "dtheta2_ref": "rad/s"}
OTHER = RobotParameters(m1=3.0, m2=9.0, m3=5.0, l1=0.5, l2=0.95, mu_s=0.4, mu_d=0.25)


@pytest.fixture(scope="module")
def other_run():
    """Robot B pushed off its equilibrium: stance, cone exit, slide, lift-off, flight, touchdown."""
    eq = equilibrium(OTHER, math.pi - 0.5)
    u = alpha(OTHER, np.array([eq.theta1, eq.theta2, 0.0, 0.0])) + 8.0
    return simulate(OTHER, ConstantTorque(u), eq.state(), SimulationOptions(t_final=1.0))


def independent_columns(p: RobotParameters, s: np.ndarray) -> tuple[float, float, float, float]:
    """(x_com, y_com, energy, L_com) of one state from the point kinematics."""
    rs, vs = point_kinematics(p, s)
    ms = (p.m1, p.m2, p.m3)
    c = sum(m * r for m, r in zip(ms, rs)) / p.total_mass
    vc = sum(m * v for m, v in zip(ms, vs)) / p.total_mass
    L = sum(m * ((r - c)[0] * (v - vc)[1] - (r - c)[1] * (v - vc)[0]) for m, r, v in zip(ms, rs, vs))
    return c[0], c[1], energy_independent(p, s), L


@pytest.mark.parametrize("which", ["paper-drop", "other-push"])
def test_values_against_the_model(which, traj, params, other_run):
    tr, p = (traj, params) if which == "paper-drop" else (other_run, OTHER)
    cols = ds.table_arrays(ds.trajectory_table(tr, p))
    np.testing.assert_array_equal(cols["t"], tr.t)
    for i, name in enumerate(("x", "y", "theta1", "theta2", "dx", "dy", "dtheta1", "dtheta2")):
        np.testing.assert_array_equal(cols[name], tr.state[:, i], err_msg=name)  # never wrapped here
    np.testing.assert_array_equal(cols["u"], tr.u)
    np.testing.assert_array_equal(cols["Fx"], tr.force[:, 0])
    np.testing.assert_array_equal(cols["Fy"], tr.force[:, 1])
    assert list(cols["mode"]) == [m.value for m in tr.mode]
    ref = np.array([independent_columns(p, s) for s in tr.state])
    np.testing.assert_allclose(cols["x_com"], ref[:, 0], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(cols["y_com"], ref[:, 1], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(cols["energy"], ref[:, 2], rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(cols["L_com"], ref[:, 3], rtol=1e-12, atol=1e-12)
    assert ds.table_parameters(ds.trajectory_table(tr, p)) == p


def test_every_unit(traj, params):
    table = ds.trajectory_table(traj, params)
    assert ds.column_units(table) == UNITS
    n = len(traj)
    ref = np.full((n, 4), np.nan)
    ref[n // 3:] = 0.1
    table = ds.trajectory_table(dataclasses.replace(traj, reference=ref), params)
    assert ds.column_units(table) == {**UNITS, **REF_UNITS}


@pytest.mark.parametrize("which", ["paper-drop", "other-push"])
def test_mode_on_each_side_of_every_event(which, traj, params, other_run):
    """Every event (also those that keep the mode, like a slip reversal) has a row before it in
    mode_before and a row after it in mode_after, at the event time, with the event's state."""
    tr, p = (traj, params) if which == "paper-drop" else (other_run, OTHER)
    cols = ds.table_arrays(ds.trajectory_table(tr, p))
    kinds = set()
    for e in tr.events[1:]:
        rows = np.flatnonzero(cols["t"] == e.t)
        assert cols["mode"][rows[0]] == e.mode_before.value
        if e.mode_after is None:  # the run ends here (fell): the last row, in the mode before
            assert rows[-1] == len(cols["t"]) - 1
            continue
        assert rows.size >= 2, e.kind
        assert cols["mode"][rows[-1]] == e.mode_after.value
        state_after = np.array([cols[k][rows[-1]] for k in ("x", "y", "theta1", "theta2", "dx", "dy",
                                                            "dtheta1", "dtheta2")])
        np.testing.assert_array_equal(state_after, e.state)
        kinds.add(e.kind)
    assert {"touchdown", "liftoff"} & kinds or "cone_exit" in kinds
    # between events the mode does not change
    change = np.flatnonzero(cols["mode"][1:] != cols["mode"][:-1]) + 1
    for i in change:
        assert cols["t"][i] == cols["t"][i - 1]


def test_angles_are_unwrapped_on_data_that_needs_it(traj, params):
    """Angles reported in (-pi, pi] (as a wrapped source would give them) come out continuous: the
    same as the true angles up to one constant multiple of 2 pi, and the derived columns unchanged."""
    n = len(traj)
    true = traj.state.copy()
    true[:, 3] += np.linspace(0.0, -5.0 * math.pi, n)  # theta2 turns 2.5 times (like a hop's leg)
    true[:, 2] += np.linspace(0.0, 3.0 * math.pi, n)
    wrapped = true.copy()
    wrapped[:, 2:4] = np.remainder(wrapped[:, 2:4] + math.pi, 2 * math.pi) - math.pi
    assert np.abs(np.diff(wrapped[:, 3])).max() > math.pi  # the wrapped data jumps
    a = ds.table_arrays(ds.trajectory_table(dataclasses.replace(traj, state=wrapped), params))
    b = ds.table_arrays(ds.trajectory_table(dataclasses.replace(traj, state=true), params))
    for name, i in (("theta1", 2), ("theta2", 3)):
        offset = a[name] - true[:, i]
        k = offset[0] / (2 * math.pi)
        assert k == pytest.approx(round(k), abs=1e-9)
        np.testing.assert_allclose(offset, offset[0], atol=1e-9)
        assert np.abs(np.diff(a[name])).max() < math.pi
    for name in ("x_com", "y_com", "energy", "L_com"):
        np.testing.assert_allclose(a[name], b[name], rtol=1e-12, atol=1e-10)
