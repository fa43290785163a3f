"""MuJoCo as an independent check of the closed-form model (issue 9, item 6).

MuJoCo builds the dynamics from the body tree (`benchmarks/mujoco_model.py`), twolink from the
point-mass Jacobians: the flight and pinned-stance accelerations, the stance ground force and
passive motions must agree. The point masses carry 1e-10 kg m^2 of inertia in MuJoCo, which
limits agreement to about 1e-8.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

mujoco = pytest.importorskip("mujoco")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import mujoco_model as mm  # noqa: E402

from twolink.control.base import ZeroTorque  # noqa: E402
from twolink.model.contact import flight_dynamics, stance_dynamics  # noqa: E402
from twolink.model.kinematics import positions  # noqa: E402
from twolink.model.parameters import RobotParameters  # noqa: E402
from twolink.model.state import Mode, make_state  # noqa: E402
from twolink.sim.hybrid import SimulationOptions, simulate  # noqa: E402

PAPER = RobotParameters()
OTHER = RobotParameters(m1=1.3, m2=4.0, m3=6.1, l1=0.4, l2=0.9, g=9.81)


def random_states(rng: np.random.Generator, count: int, pinned: bool) -> list[tuple[np.ndarray, float]]:
    """(state, u) pairs: any angles, rates up to 6 rad/s, torques up to 60 N m; pinned: foot at rest at 0."""
    out = []
    for _ in range(count):
        s = np.r_[rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi, 2), rng.uniform(-2, 2, 2), rng.uniform(-6, 6, 2)]
        if pinned:
            s[[0, 1, 4, 5]] = 0.0
        out.append((s, float(rng.uniform(-60, 60))))
    return out


@pytest.mark.parametrize("p", [PAPER, OTHER], ids=["paper", "other"])
def test_the_mjcf_places_the_masses_where_twolink_does(p):
    model, data = mm.load(p)
    for s, _ in random_states(np.random.default_rng(1), 5, pinned=False):
        mm.set_state(model, data, s)
        r = positions(p, s)
        for body, point in (("foot", r.foot), ("link1", r.joint), ("link2", r.tip)):
            assert data.body(body).xipos[[0, 2]] == pytest.approx(point, abs=1e-14)


@pytest.mark.parametrize("p", [PAPER, OTHER], ids=["paper", "other"])
def test_flight_accelerations_equal_mujocos(p):
    model, data = mm.load(p)
    for s, u in random_states(np.random.default_rng(2), 20, pinned=False):
        expected = mm.accelerations(model, data, s, u)
        assert flight_dynamics(p, s, u)[0][4:8] == pytest.approx(expected, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("p", [PAPER, OTHER], ids=["paper", "other"])
def test_stance_accelerations_and_ground_force_equal_mujocos(p):
    pinned, pinned_data = mm.load(p, pinned=True)
    free, free_data = mm.load(p)
    for s, u in random_states(np.random.default_rng(3), 20, pinned=True):
        dstate, force = stance_dynamics(p, s, u)
        assert dstate[6:8] == pytest.approx(mm.accelerations(pinned, pinned_data, s, u), rel=1e-6, abs=1e-6)
        # The force that holds the foot still while the links move as MuJoCo's pinned model says,
        # and the torque that produces that motion.
        mj_force, mj_u = mm.stance_force(free, free_data, s, mm.accelerations(pinned, pinned_data, s, u))
        assert np.array(force) == pytest.approx(mj_force, rel=1e-6, abs=1e-6)
        assert mj_u == pytest.approx(u, rel=1e-6, abs=1e-6)


def mujoco_run(model, data, state: np.ndarray, steps: int, every: int) -> np.ndarray:
    """States every ``every`` steps of a passive run (the first row is the initial state)."""
    mm.set_state(model, data, state)
    data.ctrl[0] = 0.0
    rows = [mm.get_state(model, data)]
    for _ in range(steps // every):
        mujoco.mj_step(model, data, nstep=every)
        rows.append(mm.get_state(model, data))
    return np.array(rows)


def test_passive_flight_agrees_with_mujoco_rk4():
    p, horizon, dt = PAPER, 0.5, 1e-4
    start = make_state(y=3.0, theta1=0.8, theta2=1.0, dx=0.3, dy=1.0, dtheta1=3.0, dtheta2=-2.0)
    traj = simulate(p, ZeroTorque(), start, SimulationOptions(
        t_final=horizon, rtol=1e-12, atol=1e-12, method="DOP853", sample_rate=100.0))
    assert all(m is Mode.FLIGHT for m in traj.mode)
    model, data = mm.load(p, integrator="RK4", timestep=dt)
    got = mujoco_run(model, data, start, round(horizon / dt), every=round(0.01 / dt))
    assert traj.t == pytest.approx(np.linspace(0.0, horizon, got.shape[0]), abs=1e-12)
    assert np.max(np.abs(traj.state[:, 2:4] - got[:, 2:4])) < 1e-6  # angles [rad]
    assert np.max(np.abs(traj.state[:, 0:2] - got[:, 0:2])) < 1e-6  # foot [m]


def test_passive_pinned_swing_agrees_with_mujoco_rk4():
    p, horizon, dt = PAPER, 0.5, 1e-4
    start = np.array([0.0, 0.0, 0.3, 2.2, 0.0, 0.0, -1.0, 2.0])
    times = np.linspace(0.0, horizon, 51)
    sol = solve_ivp(lambda t, s: stance_dynamics(p, s, 0.0)[0], (0.0, horizon), start,
                    method="DOP853", rtol=1e-12, atol=1e-12, t_eval=times)
    model, data = mm.load(p, pinned=True, integrator="RK4", timestep=dt)
    got = mujoco_run(model, data, start, round(horizon / dt), every=round(0.01 / dt))
    assert np.ptp(sol.y[2]) > 0.5  # it does swing
    assert np.max(np.abs(sol.y[2:4].T - got[:, 2:4])) < 1e-6
