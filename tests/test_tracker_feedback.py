"""The computed-torque flight tracker's feedback, from a take-off that is off the plan.

In flight theta2'' = f(x) + g(x) u exactly, so u = (theta2_d'' - alpha1 e' - alpha2 e - f) / g
makes the error e = theta2 - theta2_d obey e'' + alpha1 e' + alpha2 e = 0 (Section 2.2). Starting
on the plan (e = e' = 0) the feedback multiplies zero; here the robot leaves the ground with an
error in theta2 and in its rate, and e(t) must follow the closed-form response of the gains,
written out by hand for each pair (a double pole, complex poles, two real poles).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from twolink.control.flight import FlightPlan
from twolink.control.leg_motion import theta2_polynomial as _theta2_polynomial
from twolink.control.tracker import ComputedTorque
from twolink.model.contact import flight_dynamics
from twolink.model.dynamics import angular_momentum_com
from twolink.model.parameters import RobotParameters

ROBOTS = {
    "paper": RobotParameters(),
    "unequal": RobotParameters(m1=3.0, m2=9.0, m3=5.0, l1=0.5, l2=0.95, mu_s=0.4, mu_d=0.25),
}


def response(alpha1: float, alpha2: float, e0: float, de0: float, t: np.ndarray) -> np.ndarray:
    """Closed-form e(t) of e'' + alpha1 e' + alpha2 e = 0, for the gain pairs used below."""
    if (alpha1, alpha2) == (10.0, 25.0):  # s = -5 twice
        return (e0 + (de0 + 5.0 * e0) * t) * np.exp(-5.0 * t)
    if (alpha1, alpha2) == (6.0, 25.0):  # s = -3 +- 4i
        return np.exp(-3.0 * t) * (e0 * np.cos(4.0 * t) + (de0 + 3.0 * e0) / 4.0 * np.sin(4.0 * t))
    if (alpha1, alpha2) == (9.0, 20.0):  # s = -4, -5
        return (5.0 * e0 + de0) * np.exp(-4.0 * t) - (4.0 * e0 + de0) * np.exp(-5.0 * t)
    if (alpha1, alpha2) == (30.0, 200.0):  # s = -10, -20
        return (2.0 * e0 + de0 / 10.0) * np.exp(-10.0 * t) - (e0 + de0 / 10.0) * np.exp(-20.0 * t)
    raise KeyError((alpha1, alpha2))


def make_plan(theta2_0: float, dtheta2_0: float, T: float, bump: float) -> FlightPlan:
    """A leg rotation by -2 pi over T seconds, from the planner's family (one bump coefficient)."""
    poly = _theta2_polynomial(theta2_0, dtheta2_0, 1, T, np.array([bump]))
    return FlightPlan(0.0, T, 0.0, 0.0, (0.0, 0.0), 1, 1, 0.0, theta2_0, dtheta2_0, (bump,),
                      (0.0, 0.0), (0.0, 0.0), 0.0, poly)


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("gains", [(10.0, 25.0), (6.0, 25.0), (9.0, 20.0), (30.0, 200.0)])
@pytest.mark.parametrize("offset", [(0.0, 1.0), (0.05, -0.8)])
def test_error_from_an_offset_take_off_follows_the_closed_form(name, gains, offset):
    p = ROBOTS[name]
    e0, de0 = offset
    plan = make_plan(theta2_0=1.1, dtheta2_0=-4.0, T=0.4, bump=-30.0)
    th, dth, _ = plan.theta2_d(0.0)
    # in the air, spinning; theta2 and its rate off the plan by (e0, de0)
    s0 = np.array([0.0, 1.0, 0.8, th + e0, 0.3, 1.5, 6.0, dth + de0])
    tracker = ComputedTorque(*gains)

    def rhs(t, s):
        return flight_dynamics(p, s, tracker.torque(p, plan, t, s))[0]

    ts = np.linspace(0.0, plan.T, 81)
    sol = solve_ivp(rhs, (0.0, plan.T), s0, method="DOP853", t_eval=ts, rtol=1e-12, atol=1e-12)
    assert sol.success
    e = sol.y[3] - np.array([plan.theta2_d(t)[0] for t in ts])
    de = sol.y[7] - np.array([plan.theta2_d(t)[1] for t in ts])
    expected = response(*gains, e0, de0, ts)
    scale = np.abs(expected).max()
    np.testing.assert_allclose(e, expected, atol=1e-8 * scale)
    h = 1e-6  # the rate error is the derivative of the closed form
    expected_rate = (response(*gains, e0, de0, ts + h) - response(*gains, e0, de0, ts - h)) / (2 * h)
    np.testing.assert_allclose(de, expected_rate, atol=1e-6 * np.abs(expected_rate).max())
    # the joint torque is internal: the angular momentum about the COM stays put
    L = [angular_momentum_com(p, y) for y in sol.y.T]
    assert np.ptp(L) < 1e-9 * max(1.0, abs(L[0]))


@pytest.mark.parametrize("gains", [(10.0, 25.0), (6.0, 25.0)])
def test_error_in_the_simulated_hop_follows_the_closed_form(gains):
    """Through the hybrid simulator: the hop's plan is replaced at take-off by one offset by
    (e0 + de0 tau) (so the robot leaves the ground off its reference), and the recorded error
    theta2 - theta2_ref in the flight rows follows the same closed form."""
    import dataclasses

    from twolink.control.hop import HopController
    from twolink.control.stance import StanceRegulator, design_regulator
    from twolink.control.zero_dynamics import equilibrium, make_orbit
    from twolink.model.state import Mode
    from twolink.sim.hybrid import SimulationOptions, simulate

    # The foot leaves with zero vertical speed, so the feedback torque at take-off must not push it
    # back down: this sign of the offset lifts it (the opposite sign lands it at once).
    p, phi, e0, de0 = RobotParameters(), np.pi - 0.5, -0.03, 0.5
    eq = equilibrium(p, phi)
    design = design_regulator(p, eq, [-5.0] * 4)
    orbit = make_orbit(p, phi, 0.53, 2.7, allow_under_ground=True)
    ctrl = HopController(StanceRegulator(p, design, orbit), StanceRegulator(p, design, eq), ComputedTorque(*gains))
    real = ctrl.on_transition

    def offset_plan(t, state, before, after):
        real(t, state, before, after)
        if after is Mode.FLIGHT and before is not None and before is not Mode.FLIGHT:
            a = np.array(ctrl._plan.power_coefficients, dtype=float)
            a[0] -= e0
            a[1] -= de0 * ctrl._plan.T  # theta2_d(s) - e0 - de0 T s
            ctrl._plan = dataclasses.replace(ctrl._plan, power_coefficients=a)

    ctrl.on_transition = offset_plan
    tr = simulate(p, ctrl, eq.state(), SimulationOptions(t_final=1.6, max_step=0.01, rtol=1e-11, atol=1e-12))
    to = next(e for e in tr.events if e.mode_after is Mode.FLIGHT)
    end = next((e.t for e in tr.events if e.t > to.t), tr.t[-1])
    rows = np.flatnonzero((tr.t > to.t) & (tr.t < end))
    assert rows.size > 20 and all(tr.mode[i] is Mode.FLIGHT for i in rows), (tr.outcome, tr.message, [(ev.kind, ev.t) for ev in tr.events])
    e = tr.state[rows, 3] - tr.reference[rows, 1]
    expected = response(*gains, e0, de0, tr.t[rows] - to.t)
    np.testing.assert_allclose(e, expected, atol=1e-6 * abs(e0))
