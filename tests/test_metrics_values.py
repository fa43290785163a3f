"""Metric values against a direct computation from the trajectory (not only their names)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import energy_independent, point_kinematics
from twolink.control.stance import StanceRegulator, design_regulator
from twolink.control.zero_dynamics import equilibrium, make_orbit
from twolink.experiment.metrics import common_metrics, slide_metrics, tracking_metrics
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode
from twolink.sim.hybrid import SimulationOptions, simulate

PHI = math.pi - 0.5


@pytest.fixture(scope="module")
def slide_run():
    p = RobotParameters()
    eq = equilibrium(p, PHI)
    orbit = make_orbit(p, PHI, 0.15, 0.0)
    tr = simulate(p, StanceRegulator(p, design_regulator(p, eq, [-5.0] * 4), orbit), orbit.full_state(0.0),
                  SimulationOptions(t_final=2.5 * orbit.period, max_step=0.01))
    return p, orbit, tr


def test_common_metrics_values(traj, params):
    m = common_metrics(traj, params)
    assert m["sim_outcome"] == traj.outcome and m["t_end"] == traj.t[-1]
    counts = {}
    for e in traj.events:
        counts[e.kind] = counts.get(e.kind, 0) + 1
    assert {k: v for k, v in m["event_counts"].items() if v} == counts
    for mode in Mode:  # time in each mode: sum of the sample intervals that start in that mode
        direct = sum(b - a for a, b, md in zip(traj.t[:-1], traj.t[1:], traj.mode[:-1]) if md is mode)
        assert m["time_in_mode"][mode.value] == pytest.approx(direct, abs=1e-12)
    assert sum(m["time_in_mode"].values()) == pytest.approx(traj.t[-1] - traj.t[0], abs=1e-12)
    assert m["x_initial"] == traj.state[0, 0] and m["x_final"] == traj.state[-1, 0]
    heights = np.array([[r[1] for r in point_kinematics(params, s)[0]] for s in traj.state])
    assert m["max_foot_height"] == pytest.approx(heights[:, 0].max(), abs=1e-15)
    assert m["min_joint_height"] == pytest.approx(heights[:, 1].min(), abs=1e-12)
    assert m["min_tip_height"] == pytest.approx(heights[:, 2].min(), abs=1e-12)
    assert m["energy_initial"] == pytest.approx(energy_independent(params, traj.state[0]), rel=1e-12)
    assert m["energy_final"] == pytest.approx(energy_independent(params, traj.state[-1]), rel=1e-12)
    assert m["left_ground"] == any(md is Mode.FLIGHT for md in traj.mode)


def test_slide_metrics_values(slide_run):
    p, orbit, tr = slide_run
    m = slide_metrics(tr, orbit.period)
    entries = [e for e in tr.events if e.mode_after is Mode.SLIDE and e.mode_before is not Mode.SLIDE]
    assert m["slide_count"] == len(entries) >= 2
    assert m["slide_directions"] == [1] and m["slide_direction"] == "+x"
    x_at = [tr.state[np.flatnonzero(tr.t == e.t)[-1], 0] for e in entries]
    assert m["distance_per_cycle"] == pytest.approx((x_at[-1] - x_at[0]) / (len(entries) - 1), rel=1e-12)
    assert m["slide_interval"] == pytest.approx(np.median(np.diff([e.t for e in entries])), rel=1e-12)
    # once per period: the interval between slides is the orbit period
    assert m["slide_interval"] == pytest.approx(orbit.period, rel=1e-2)
    duration = tr.t[-1] - tr.t[0]
    assert m["average_speed"] == pytest.approx((tr.state[-1, 0] - tr.state[0, 0]) / duration, rel=1e-12)


def test_tracking_metrics_values(slide_run):
    _, orbit, tr = slide_run
    settle = 0.5
    m = tracking_metrics(tr, settle)
    rows = [i for i in range(len(tr.t)) if tr.t[i] >= settle and tr.mode[i] is not Mode.FLIGHT]
    w = orbit.state(tr.t[rows])  # the reference of this regulator is the orbit itself
    np.testing.assert_allclose(tr.reference[rows].T, w, atol=1e-12)
    for i, name in ((0, "theta1"), (1, "theta2")):
        e = tr.state[rows, 2 + i] - w[i]  # small errors: no wrapping needed
        assert m[f"max_tracking_error_{name}"] == pytest.approx(np.abs(e).max(), rel=1e-9)
        assert m[f"rms_tracking_error_{name}"] == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-9)
        assert m[f"max_tracking_error_{name}"] > 0
