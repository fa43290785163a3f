"""Flight control and the hopping gait (Section 2.2, Eqs. 5-6, Section 3.2)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from twolink.control.base import ControllerFailure
from twolink.control.flight import plan_flight
from twolink.control.holonomy import (
    MAX_J_PER_N,
    DriftCancellation,
    drift_cancellations,
    dynamic_phase_bounds,
    time_of_flight,
)
from twolink.control.hop import HopController
from twolink.control.stance import StanceRegulator, design_regulator
from twolink.control.tracker import ComputedTorque
from twolink.control.zero_dynamics import equilibrium, make_orbit
from twolink.experiment.metrics import hop_metrics
from twolink.model.contact import flight_dynamics
from twolink.model.dynamics import angular_momentum_com, geometric_phase
from twolink.model.kinematics import velocities
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode
from twolink.sim.hybrid import SimulationOptions, simulate

P = RobotParameters()
PHI = math.pi - 0.5
TWO_PI = 2 * math.pi


def takeoff_like_state(vy_com=1.7, dtheta1=9.0, dtheta2=-5.0):
    """A state at ground level with the COM rising at vy_com and a strong CCW spin."""
    s = np.array([0.0, 0.0, 1.15, 0.35, 0.0, 0.0, dtheta1, dtheta2])
    v = velocities(P, s).com  # COM velocity for a foot at rest
    s[4] = 0.4 - v[0]
    s[5] = vy_com - v[1]
    return s


@pytest.fixture(scope="module")
def hop_run():
    eq = equilibrium(P, PHI)
    design = design_regulator(P, eq, [-5.0] * 4)
    orbit = make_orbit(P, PHI, 0.53, 2.7, allow_under_ground=True)  # experiments/hop.yaml
    ctrl = HopController(StanceRegulator(P, design, orbit), StanceRegulator(P, design, eq), ComputedTorque())
    tr = simulate(P, ctrl, eq.state(), SimulationOptions(t_final=4.0, max_step=0.01))
    return tr, ctrl, eq


def test_time_of_flight_and_bounds():
    assert time_of_flight(P, 1.96) == pytest.approx(0.4)
    lo, hi = dynamic_phase_bounds(P, 2.0, 0.4)
    assert lo == pytest.approx(P.c1 * 2.0 * 0.4 / (P.c2 + P.c3 + 2 * P.c4))
    assert hi == pytest.approx(P.c1 * 2.0 * 0.4 / (P.c2 + P.c3 - 2 * P.c4))
    assert dynamic_phase_bounds(P, -2.0, 0.4) == pytest.approx((-hi, -lo))


def brute_force_eq6(psi_g, U, n_max):
    """Grid check of P(n psi_g) in P(U): sample U finely and compare angles on the circle."""
    found = set()
    grid = np.linspace(U[0], U[1], 200001)[1:-1]
    for n in range(-n_max, n_max + 1):
        d = np.abs(np.angle(np.exp(1j * (grid - n * psi_g))))
        if d.min() < 1e-4:
            k = grid[np.argmin(d)]
            found.add((n, round((k - n * psi_g) / TWO_PI)))
    return found


@pytest.mark.parametrize("seed", range(8))
def test_eq6_search_agrees_with_brute_force(seed):
    rng = np.random.default_rng(seed)
    psi_g = rng.uniform(-6, 6)
    lo = rng.uniform(-3, 3)
    U = (lo, lo + rng.uniform(0.05, 2.5))
    got = drift_cancellations(psi_g, U, 3)
    expected = brute_force_eq6(psi_g, U, 3)
    # Targets within the grid's resolution of an end of U may be missed by the brute force.
    core = {(c.n, c.j) for c in got if U[0] + 1e-3 < c.dynamic_phase(psi_g) < U[1] - 1e-3}
    assert core <= expected <= {(c.n, c.j) for c in got}
    assert [abs(c.n) for c in got] == sorted(abs(c.n) for c in got)
    for c in got:
        assert U[0] < c.dynamic_phase(psi_g) < U[1]


def _all_eq6_solutions(psi_g, U, n_max):
    """Every (n, j) of Eq. 6, ordered as `drift_cancellations` orders them, by enumerating j over U."""
    mid = 0.5 * (U[0] + U[1])
    out = []
    for n in sorted(range(-n_max, n_max + 1), key=lambda k: (abs(k), -k)):
        js = [j for j in range(math.floor((U[0] - n * psi_g) / TWO_PI), math.ceil((U[1] - n * psi_g) / TWO_PI) + 1)
              if U[0] < n * psi_g + TWO_PI * j < U[1]]
        out.append(sorted(js, key=lambda j: abs(n * psi_g + TWO_PI * j - mid)))
    return out


@pytest.mark.parametrize("width", [0.5, 7.0, 30.0, 80.0, 1e5])
def test_eq6_search_keeps_the_few_j_nearest_the_middle_of_a_wide_U(width):
    """A violent take-off makes U wide (~0.2 p_theta1 T rad); the list keeps MAX_J_PER_N j per n, the
    ones a full enumeration puts first, in its order (before: every j, ~1e8 per n at p_theta1 T ~ 1e9)."""
    psi_g = geometric_phase(P)
    U = (1.3, 1.3 + width)
    got = drift_cancellations(psi_g, U, 3)
    assert len(got) <= 7 * MAX_J_PER_N
    expected = [DriftCancellation(n, j) for n, js in zip(sorted(range(-3, 4), key=lambda k: (abs(k), -k)),
                                                          _all_eq6_solutions(psi_g, U, 3))
                for j in js[:MAX_J_PER_N]]
    assert got == expected


@pytest.mark.timeout(10)
def test_eq6_search_at_the_violent_take_off_of_amplitude_pi():
    """hop.yaml at orbit amplitude 3.14159 takes off with U = (8.4e8, 1.39e9) rad."""
    psi_g = geometric_phase(P)
    U = (8.4e8, 1.39e9)
    got = drift_cancellations(psi_g, U, 3)
    assert len(got) == 7 * MAX_J_PER_N
    mid = 0.5 * (U[0] + U[1])
    for c in got:
        assert abs(c.dynamic_phase(psi_g) - mid) < MAX_J_PER_N * TWO_PI


def test_eq6_reports_none_when_none_exists():
    psi_g = geometric_phase(P)  # -5.314: n psi_g mod 2 pi for |n| <= 1 is 0.969 or 5.314
    assert drift_cancellations(psi_g, (0.3, 0.6), 1) == []
    assert drift_cancellations(psi_g, (0.9, 1.0), 1) == [DriftCancellation(1, 1)]


def test_planner_reports_no_drift_cancellation():
    slow = takeoff_like_state(vy_com=0.8, dtheta1=3.0)
    with pytest.raises(ControllerFailure) as info:
        plan_flight(P, 0.0, slow, n_max=1)
    assert info.value.outcome == "no_drift_cancellation"
    falling = takeoff_like_state(vy_com=-0.1)
    with pytest.raises(ControllerFailure, match="not rising"):
        plan_flight(P, 0.0, falling)


def test_tracked_plan_changes_theta1_by_planned_multiple_of_2pi(hop_run):
    tr, _, _ = hop_run
    s0 = next(e for e in tr.events if e.mode_after is Mode.FLIGHT).state
    plan = plan_flight(P, 0.0, s0, n_max=3)
    assert plan.T == pytest.approx(2 * velocities(P, s0).com[1] / P.g)
    tracker = ComputedTorque()

    def rhs(t, s):
        return flight_dynamics(P, s, tracker.torque(P, plan, t, s))[0]

    sol = solve_ivp(rhs, (0, plan.T), s0, method="DOP853", rtol=1e-12, atol=1e-12)
    end = sol.y[:, -1]
    assert end[2] - s0[2] == pytest.approx(plan.delta_theta1, abs=1e-6)
    assert end[3] - s0[3] == pytest.approx(plan.leg_rotation, abs=1e-6)
    assert plan.delta_theta1 != 0.0
    # back at the take-off height with the take-off angular rates
    assert velocities(P, end).com[1] == pytest.approx(-velocities(P, s0).com[1], rel=1e-6)
    assert end[6:8] == pytest.approx(s0[6:8], abs=1e-5)
    L = [angular_momentum_com(P, y) for y in sol.y.T]
    assert np.ptp(L) < 1e-8 * abs(L[0])


def test_hop_momentum_constant_and_flight_time(hop_run):
    tr, ctrl, _ = hop_run
    plan = ctrl.plans[0]
    landing = next(e for e in tr.events if e.kind == "touchdown")
    flight = np.array([m is Mode.FLIGHT for m in tr.mode]) & (tr.t < landing.t)
    flight |= (tr.t == landing.t) & (np.cumsum(tr.t == landing.t) == 1)  # the pre-impact row
    L = angular_momentum_com(P, tr.state[flight].T)
    assert np.ptp(L) < 1e-7 * abs(L[0])
    assert L[0] == pytest.approx(plan.p_theta1, rel=1e-12)
    landing = next(e for e in tr.events if e.kind == "touchdown")
    assert landing.t - plan.t_takeoff == pytest.approx(plan.T, abs=1e-8)


def test_hop_lands_in_takeoff_configuration_and_recovers(hop_run):
    tr, ctrl, eq = hop_run
    m = hop_metrics(tr, P, ctrl, eq)
    assert m["outcome"] == "hopped"
    assert m["n"] == 1 and m["leg_rotation"] == pytest.approx(-TWO_PI)
    assert m["delta_theta1"] == pytest.approx(TWO_PI, abs=1e-3)
    assert m["landing_error_theta1"] < 1e-3 and m["landing_error_theta2"] < 1e-3
    assert m["final_distance_from_equilibrium"] < 0.01
    assert m["min_clearance_foot"] > 0 and m["min_clearance_joint"] > 0 and m["min_clearance_tip"] > 0
    assert m["advance"] > 0


def test_why_n_is_one_and_the_foot_advances(hop_run):
    """n = 1 and advance > 0 from the take-off state alone, not from an earlier run.

    Eq. 6 at take-off: U = c1 p T / (c2 + c3 -+ 2 c4) (Eq. 5 with cos theta2 = -+1) lies inside
    (0, 2 pi), so n = 0 (a multiple of 2 pi) has no solution, while psi_g + 2 pi does lie in U:
    the smallest |n| is 1. In flight the centre of mass moves ballistically and the robot lands in
    its take-off configuration, so the foot moves exactly as the COM does: v_x T, forward because
    the COM leaves the ground moving forward.
    """
    from planner_brute_force import geometric_phase_by_quadrature, takeoff_quantities

    tr, ctrl, eq = hop_run
    to = next(e for e in tr.events if e.mode_after is Mode.FLIGHT)
    L, com, vcom, T = takeoff_quantities(P, to.state)
    lo, hi = sorted(P.c1 * L * T / (P.c2 + P.c3 + k * 2 * P.c4) for k in (1, -1))
    psi_g = geometric_phase_by_quadrature(P)
    assert 0 < lo < hi < TWO_PI  # no multiple of 2 pi: n = 0 impossible
    assert lo < psi_g + TWO_PI < hi  # n = 1, j = 1 solves Eq. 6
    assert ctrl.plans[0].n == 1 and ctrl.plans[0].j == 1
    landing = next(e for e in tr.events if e.kind == "touchdown")
    pre = tr.state[np.flatnonzero(tr.t == landing.t)[0]]
    assert landing.t - to.t == pytest.approx(T, abs=1e-8)
    assert vcom[0] > 0
    assert pre[0] - to.state[0] == pytest.approx(vcom[0] * T, abs=1e-6)
    m = hop_metrics(tr, P, ctrl, eq)
    stance_travel = (to.state[0] - tr.state[0, 0]) + (tr.state[-1, 0] - pre[0])  # slides before/after
    assert m["advance"] == pytest.approx(vcom[0] * T + stance_travel, abs=1e-9)


@pytest.fixture(scope="module")
def takeoff_plans(hop_run):
    """The take-off state of the hop and the plans with one and with two bump coefficients."""
    tr, _, _ = hop_run
    s0 = next(e for e in tr.events if e.mode_after is Mode.FLIGHT).state
    return s0, plan_flight(P, 0.0, s0, coefficients=1), plan_flight(P, 0.0, s0, coefficients=2)


def test_plan_is_the_least_effort_feasible_root_found_by_brute_force(takeoff_plans):
    """The one-coefficient plan is the least-effort feasible root of Eq. 6's first solvable (n, j),
    checked against an independent search: a grid ten times finer, the dynamic phase, theta1
    (Eq. 5), the heights and the effort each computed by other quadratures."""
    from planner_brute_force import brute_force_plan, clears, dynamic_phase, takeoff_quantities, S

    s0, one, two = takeoff_plans
    found, U, psi_g, T = brute_force_plan(P, s0)
    assert one.psi_g_quadrature == pytest.approx(one.psi_g, abs=1e-10)  # closed form checked by quadrature
    assert one.psi_g == pytest.approx(psi_g, abs=1e-10) and one.T == pytest.approx(T, rel=1e-12)
    assert one.U == pytest.approx(U, rel=1e-12)
    first = [f for f in found if (f[0], f[1]) == (found[0][0], found[0][1])]
    assert len(first) >= 3  # a real choice: several roots clear the ground
    n, j, c, least = min(first, key=lambda f: f[3])
    assert (one.n, one.j) == (n, j)
    assert one.coefficients[0] == pytest.approx(c, abs=1e-6)
    assert one.effort == pytest.approx(least, rel=1e-9)
    # the two-coefficient plan meets the same constraints, checked independently
    L, com, vcom, _ = takeoff_quantities(P, s0)
    assert dynamic_phase(P, L, T, two.poly(S)) == pytest.approx(n * psi_g + 2 * math.pi * j, abs=1e-8)
    assert clears(P, two.poly, T, L, s0[2], com, vcom, 0.01)
    assert len(two.coefficients) == 2
    assert two.predicted_clearance > 0 and one.predicted_clearance > 0
    # theta2_d meets its boundary conditions
    for plan in (one, two):
        th, dth, _ = plan.theta2_d(plan.t_takeoff)
        assert (th, dth) == pytest.approx((s0[3], s0[7]), abs=1e-12)
        th, dth, _ = plan.theta2_d(plan.t_landing)
        assert (th, dth) == pytest.approx((s0[3] - 2 * math.pi * plan.n, s0[7]), abs=1e-9)
    # a clearance demand the family cannot meet is reported, not crashed on
    with pytest.raises(ControllerFailure) as info:
        plan_flight(P, 0.0, s0, min_clearance=5.0)
    assert info.value.outcome == "no_drift_cancellation"


def test_two_coefficient_plan_is_no_worse_than_a_brute_force_grid(takeoff_plans):
    """With two coefficients the plan is the least effort over the feasible set: no feasible root of a
    grid over c1 (roots in c0 for each, by the independent search) needs less. (SLSQP started only
    from the one-coefficient roots stopped at 52735 rad^2/s^3; the grid has 47877 at (-30.4, 90).)"""
    from planner_brute_force import brute_force_plan

    s0, one, two = takeoff_plans
    efforts = []
    for c1 in np.linspace(-300.0, 300.0, 61):
        found, _, _, _ = brute_force_plan(P, s0, n_max=1, grid=np.linspace(-600, 600, 2401), extra=(c1,))
        efforts += [f[3] for f in found if (f[0], f[1]) == (two.n, two.j)]
    assert two.effort <= min(efforts) * (1 + 1e-6)


def test_soft_recovery_starts_at_the_landing_state_and_keeps_the_foot_down():
    from twolink.control.stance import Approach

    eq = equilibrium(P, PHI)
    start = np.array([eq.theta1 - 0.3, eq.theta2 + 0.7, 0.2, -0.6])
    ref = Approach(eq, 1.0, start, 0.1)
    assert ref.state(1.0) == pytest.approx(start, abs=1e-15)
    assert ref.state(3.0) == pytest.approx([eq.theta1, eq.theta2, 0, 0], abs=1e-6)
    h = 1e-6  # the rates are the derivatives of the angles
    assert (ref.state(1.2 + h)[:2] - ref.state(1.2 - h)[:2]) / (2 * h) == pytest.approx(ref.state(1.2)[2:], rel=1e-6)

    design = design_regulator(P, eq, [-5.0] * 4)
    orbit = make_orbit(P, PHI, 0.53, 2.7, allow_under_ground=True)
    ctrl = HopController(StanceRegulator(P, design, orbit), StanceRegulator(P, design, eq), ComputedTorque(),
                         recovery_time=0.1)
    tr = simulate(P, ctrl, eq.state(), SimulationOptions(t_final=3.0, max_step=0.01))
    m = hop_metrics(tr, P, ctrl, eq)
    assert m["outcome"] == "hopped"
    assert m["bounces_after_landing"] == 0 and m["landing_mode"] != "flight"


def test_a_run_ending_at_take_off_keeps_a_row_in_flight():
    """no_drift_cancellation at take-off: the liftoff event still has a flight row after it."""
    eq = equilibrium(P, PHI)
    design = design_regulator(P, eq, [-5.0] * 4)
    orbit = make_orbit(P, PHI, 0.44, 2.7)
    ctrl = HopController(StanceRegulator(P, design, orbit), StanceRegulator(P, design, eq), ComputedTorque())
    tr = simulate(P, ctrl, eq.state(), SimulationOptions(t_final=4.0, max_step=0.01))
    assert tr.outcome == "no_drift_cancellation" and tr.reason == "eq6_no_solution"
    last = tr.events[-1]
    assert last.mode_after is Mode.FLIGHT
    assert tr.t[-1] == last.t and tr.mode[-1] is Mode.FLIGHT and tr.mode[-2] is not Mode.FLIGHT


def test_hop_controller_can_be_reused_for_a_second_run():
    eq = equilibrium(P, PHI)
    design = design_regulator(P, eq, [-5.0] * 4)
    orbit = make_orbit(P, PHI, 0.54, 2.7, allow_under_ground=True)
    ctrl = HopController(StanceRegulator(P, design, orbit), StanceRegulator(P, design, eq), ComputedTorque(),
                         recovery_time=0.1)
    options = SimulationOptions(t_final=1.5, max_step=0.01)
    first = simulate(P, ctrl, eq.state(), options)
    second = simulate(P, ctrl, eq.state(), options)
    assert [e.kind for e in first.events] == [e.kind for e in second.events]
    assert np.array_equal(first.state, second.state)
    assert len(ctrl.plans) == 1 and len(ctrl.landings) == 1


def test_an_early_touchdown_is_in_the_event_list():
    """A foot that lands before the planned time ends the run as fell, and the touchdown is listed."""
    eq = equilibrium(P, PHI)
    design = design_regulator(P, eq, [-5.0] * 4)
    orbit = make_orbit(P, PHI, 0.54, 2.7, allow_under_ground=True)
    ctrl = HopController(StanceRegulator(P, design, orbit), StanceRegulator(P, design, eq), ComputedTorque())
    real = ctrl.on_transition

    def shortened(t, state, before, after):  # plan a flight 20 % longer than the ballistic one
        real(t, state, before, after)
        if after is Mode.FLIGHT and before is not None and before is not Mode.FLIGHT:
            import dataclasses
            ctrl._plan = dataclasses.replace(ctrl._plan, T=ctrl._plan.T * 1.2)

    ctrl.on_transition = shortened
    tr = simulate(P, ctrl, eq.state(), SimulationOptions(t_final=2.0, max_step=0.01))
    assert tr.outcome == "fell" and tr.reason == "early_touchdown"
    assert tr.events[-1].kind == "touchdown" and tr.events[-1].detail["ended"] == "fell"


def test_predicted_torque_matches_the_tracked_flight_and_limits_refuse_plans(hop_run):
    tr, ctrl, _ = hop_run
    plan = ctrl.plans[0]
    landing = next(e for e in tr.events if e.kind == "touchdown")
    flight = np.array([m is Mode.FLIGHT for m in tr.mode]) & (tr.t < landing.t)
    from twolink.control.prediction import predicted_torque

    fine = predicted_torque(P, plan.poly, plan.T, plan.p_theta1, plan.theta1_0, samples=4001)
    s = (tr.t[flight] - plan.t_takeoff) / plan.T
    along = np.interp(s, np.linspace(0, 1, 4001), fine)
    assert np.max(np.abs(tr.u[flight] - along)) < 1e-3 * np.max(np.abs(fine))
    assert plan.predicted_max_torque == pytest.approx(np.max(np.abs(fine)), rel=1e-2)
    s0 = next(e for e in tr.events if e.mode_after is Mode.FLIGHT).state
    with pytest.raises(ControllerFailure) as info:
        plan_flight(P, plan.t_takeoff, s0, max_torque=0.5 * plan.predicted_max_torque)
    assert info.value.outcome == "no_drift_cancellation" and info.value.reason == "torque_limit"


def test_hop_metrics_values_against_the_trajectory(hop_run):
    """hop_metrics' numbers recomputed directly from the rows and events of the run."""
    from helpers import point_kinematics

    tr, ctrl, eq = hop_run
    m = hop_metrics(tr, P, ctrl, eq)
    to = next(e for e in tr.events if e.mode_after is Mode.FLIGHT and e.mode_before is not Mode.FLIGHT)
    td = next(e for e in tr.events if e.kind == "touchdown" and e.t > to.t)
    i0, i1 = np.flatnonzero(tr.t == to.t)[-1], np.flatnonzero(tr.t == td.t)[0]
    assert m["takeoff_time"] == to.t and m["landing_time"] == td.t
    assert m["time_of_flight"] == pytest.approx(td.t - to.t, abs=0)
    assert m["delta_theta1"] == pytest.approx(tr.state[i1, 2] - to.state[2], abs=1e-15)
    assert m["delta_theta2"] == pytest.approx(tr.state[i1, 3] - to.state[3], abs=1e-15)
    wrapped = lambda a: abs((a + math.pi) % TWO_PI - math.pi)
    assert m["landing_error_theta1"] == pytest.approx(wrapped(m["delta_theta1"]), abs=1e-15)
    assert m["landing_error_theta2"] == pytest.approx(wrapped(m["delta_theta2"]), abs=1e-15)
    assert m["advance"] == pytest.approx(tr.state[-1, 0] - tr.state[0, 0], abs=1e-15)
    assert m["landing_mode"] == td.mode_after.value and m["landing_impulse"] == td.detail["impulse"]
    assert m["max_torque_flight"] == pytest.approx(np.abs(tr.u[i0:i1 + 1]).max(), abs=0)
    assert m["hops"] == len(ctrl.plans) == 1 and m["landings"] == len(ctrl.landings) == 1
    later = [e for e in tr.events if e.t >= td.t and e.mode_after is Mode.FLIGHT]
    assert m["bounces_after_landing"] == len(later)
    final = tr.state[-1]
    assert m["final_distance_from_equilibrium"] == pytest.approx(
        max(wrapped(final[2] - eq.theta1), wrapped(final[3] - eq.theta2)), abs=1e-15)
    # the minimum clearances are refined between samples: never above the sampled minimum, and
    # within what the sampled heights' spacing allows
    h = np.array([[r[1] for r in point_kinematics(P, s)[0]] for s in tr.state[i0:i1 + 1]])
    for k, name in ((1, "joint"), (2, "tip")):
        sampled = h[:, k].min()
        assert sampled - 1e-3 < m[f"min_clearance_{name}"] <= sampled + 1e-15
    L = [angular_momentum_com(P, s) for s in tr.state[i0:i1 + 1]]
    assert m["L_com_drift"] == pytest.approx(np.max(np.abs(np.array(L) - L[0])), abs=1e-15)
