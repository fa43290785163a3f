"""Repeated hops (issue 12): the gait controller, the per-hop table and the gait metrics; and the
hop controller started in the air (issue 8, item 6)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from twolink.control.tracker import ComputedTorque
from twolink.control.gait import gait_metrics, hop_events, hop_table
from twolink.control.hop import HopController, nearest_orbit_phase
from twolink.control.stance import StanceRegulator, design_regulator, pinned_state, wrap_angle
from twolink.control.zero_dynamics import equilibrium, make_orbit
from twolink.experiment.metrics import hop_metrics
from twolink.model.dynamics import energy
from twolink.model.kinematics import heights, velocities
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode
from twolink.sim.hybrid import SimulationOptions, simulate

P = RobotParameters()
PHI = math.pi - 0.5
TWO_PI = 2 * math.pi
OPTIONS = SimulationOptions(t_final=4.2, max_step=0.01)  # experiments/hop.yaml's integration
EQ = equilibrium(P, PHI)
DESIGN = design_regulator(P, EQ, [-5.0] * 4)


def gait_controller(amplitude=0.54, poles=None, **kw) -> HopController:
    """The hop of experiments/hop.yaml (amplitude 0.54, phase 2.7) with gait options."""
    design = DESIGN if poles is None else design_regulator(P, EQ, poles)
    orbit = make_orbit(P, PHI, amplitude, 2.7, allow_under_ground=True)
    return HopController(StanceRegulator(P, design, orbit), StanceRegulator(P, design, EQ), ComputedTorque(), **kw)


@pytest.fixture(scope="module")
def rest_gait():
    """Three hops of the rest gait (0.5 s rests) at the paper's parameters."""
    ctrl = gait_controller(hops=3, gait="rest", rest_time=0.5)
    tr = simulate(P, ctrl, EQ.state(), OPTIONS)
    return tr, ctrl


def _rows_at(tr, times, after=False):
    return [int(np.nonzero(tr.t == t)[0][-1 if after else 0]) for t in times]


def test_rest_gait_hops_three_times_each_landing_in_its_takeoff_configuration(rest_gait):
    tr, ctrl = rest_gait
    assert tr.outcome == "completed"
    assert len(ctrl.plans) == 3 and len(ctrl.landings) == 3
    hops = hop_table(tr, P)
    assert [h.index for h in hops] == [1, 2, 3]
    # directly from the rows: the state at each take-off and just before each touchdown
    i_to = _rows_at(tr, [plan.t_takeoff for plan in ctrl.plans], after=True)
    i_land = _rows_at(tr, ctrl.landings)
    for h, a, b in zip(hops, i_to, i_land):
        d = tr.state[b, 2:4] - tr.state[a, 2:4]
        assert np.all(np.abs(wrap_angle(d)) < 1e-6), d
        assert np.allclose(d, [TWO_PI, -TWO_PI], atol=1e-6)  # n = 1: theta2 -2 pi, theta1 +2 pi
        assert h.n == 1 and h.j == 1
        assert max(h.landing_error_theta1, h.landing_error_theta2) < 1e-6
        assert h.t_landing == pytest.approx(tr.t[b]) and h.t_takeoff == pytest.approx(tr.t[a])
    # rest 0.5 s, then excitation from the orbit's phase again: the clock restarts each time
    assert [t for t, _ in ctrl.excitations[1:]] == pytest.approx([t + 0.5 for t in ctrl.landings[:2]])
    assert ctrl.law_changes == [t for t, _ in ctrl.excitations[1:]]  # where the torque jumps mid-phase


def test_each_advance_is_the_ground_slide_plus_the_ballistic_flight(rest_gait):
    """A hop's advance = the foot's motion since the last landing until take-off (slides, a rebound; read from
    the events) + v_x T in flight: the centre of mass flies at its take-off v_x for the flight time T,
    and the robot lands in its take-off configuration, so the foot moves as far as the centre of mass."""
    tr, ctrl = rest_gait
    hops = hop_table(tr, P)
    takeoffs = [e for e in tr.events if e.mode_after is Mode.FLIGHT and e.mode_before in (Mode.STANCE, Mode.SLIDE)]
    landings = [e for e in tr.events if e.kind == "touchdown"]
    x_prev = tr.events[0].state[0]
    assert len(takeoffs) == len(hops) == 3
    for h, to in zip(hops, takeoffs):
        land = next(e for e in landings if e.t > to.t)
        vx = float(velocities(P, to.state).com[0])
        ground = to.state[0] - x_prev
        assert h.advance == pytest.approx(ground + vx * (land.t - to.t), abs=1e-8)
        assert 0.0 < ground < 0.1 and 0.25 < vx * (land.t - to.t) < 0.3  # slides forward, then flies forward
        x_prev = float(land.state[0])  # the impact keeps the foot where it landed
    assert gait_metrics(tr, P, hops).total_advance == pytest.approx(x_prev - tr.state[0, 0], abs=1e-12)


def test_speed_and_cost_of_transport_equal_a_direct_computation(rest_gait):
    """The speed from the rows; W+ and |W| by the trapezoidal rule on the samples split at the events and the
    rests' ends (kinks of max(P, 0) and |P| cost O(dt^2)); W+ - W- = W from the energy balance."""
    tr, ctrl = rest_gait
    m = gait_metrics(tr, P, breaks=ctrl.law_changes)
    i1, iK = _rows_at(tr, [ctrl.landings[0], ctrl.landings[-1]])
    distance = tr.state[iK, 0] - tr.state[i1, 0]
    speed = distance / (tr.t[iK] - tr.t[i1])
    t, power = tr.t[i1:iK + 1], np.nan_to_num(tr.u * tr.state[:, 7])[i1:iK + 1]
    cuts = sorted({0, t.size, *(np.nonzero(np.diff(t) <= 0)[0] + 1),
                   *(int(np.searchsorted(t, tb)) for tb in ctrl.law_changes if t[0] < tb < t[-1])})
    w_pos = sum(np.trapezoid(np.maximum(power[a:b], 0.0), t[a:b]) for a, b in zip(cuts[:-1], cuts[1:]))
    w_abs = sum(np.trapezoid(np.abs(power[a:b]), t[a:b]) for a, b in zip(cuts[:-1], cuts[1:]))
    weight = P.total_mass * P.g
    assert m.hops_completed == 3
    assert m.average_speed == pytest.approx(speed, rel=1e-12)
    assert m.cost_of_transport == pytest.approx(w_pos / (weight * distance), rel=1e-3)
    assert m.cost_of_transport_absolute == pytest.approx(w_abs / (weight * distance), rel=5e-3)
    # net work W = 2 W+ - |W| against the energy balance: energy change - friction work - impact losses
    E = np.array([energy(P, s) for s in tr.state])
    sl = slice(i1, iK + 1)
    impacts = sum(E[k + 1] - E[k] for k in np.nonzero(np.diff(tr.t[sl]) == 0.0)[0] + i1)
    friction = np.trapezoid(np.where([md is Mode.SLIDE for md in tr.mode], tr.force[:, 0] * tr.state[:, 4], 0.0)[sl],
                            tr.t[sl])
    w_net = (2 * m.cost_of_transport - m.cost_of_transport_absolute) * weight * distance
    assert w_net == pytest.approx(E[iK] - E[i1] - friction - impacts, abs=0.1)  # of ~1300 J moved
    assert m.stride_period == pytest.approx((tr.t[iK] - tr.t[i1]) / 2, rel=1e-12)
    assert 0.0 < m.cost_of_transport < m.cost_of_transport_absolute


def test_a_gait_moving_backward_has_the_same_positive_cost_of_transport(rest_gait):
    """The mirror image of the gait (x -> -x; the work is a scalar): distance and speed change sign, the cost
    of transport, work per weight and distance travelled, does not."""
    tr, ctrl = rest_gait
    hops = hop_table(tr, P, ctrl.law_changes)
    mirrored = [replace(h, x_takeoff=-h.x_takeoff, x_landing=-h.x_landing, advance=-h.advance) for h in hops]
    ahead, back = gait_metrics(tr, P, hops), gait_metrics(tr, P, mirrored)
    assert back.distance == -ahead.distance < 0.0 and back.average_speed == -ahead.average_speed
    assert back.cost_of_transport == ahead.cost_of_transport > 0.0
    assert back.cost_of_transport_absolute == ahead.cost_of_transport_absolute > 0.0


def test_joint_work_balances_energy_friction_and_impact_losses(rest_gait):
    """int u dtheta2 over each cycle = change of energy - friction work - impact losses (physics, not code)."""
    tr, ctrl = rest_gait
    E = np.array([energy(P, s) for s in tr.state])
    friction_power = np.where([m is Mode.SLIDE for m in tr.mode], tr.force[:, 0] * tr.state[:, 4], 0.0)
    for h in hop_table(tr, P, ctrl.law_changes):
        i0 = _rows_at(tr, [h.t_cycle_start])[0]
        i1 = _rows_at(tr, [h.t_landing])[0]
        sl = slice(i0, i1 + 1)
        same_t = np.nonzero(np.diff(tr.t[sl]) == 0.0)[0] + i0  # pairs of rows either side of an event
        jumps = sum(E[k + 1] - E[k] for k in same_t)  # the impacts (zero at the other events)
        friction = np.trapezoid(friction_power[sl], tr.t[sl])
        # 200 Hz samples: the quadrature of the joint power is good to ~0.01 J of ~1000 J moved
        assert h.work_net == pytest.approx(E[i1] - E[i0] - friction - jumps, abs=0.05)
        if h.index > 1:  # the cycle starts with the previous landing's impact
            assert jumps < -10.0  # the inelastic landing loses energy


def _dense_minimum(t: np.ndarray, y: np.ndarray, interior: bool) -> float:
    """Lowest value of densely sampled y(t): its sampled local minima, each refined to the vertex of
    the parabola through it and its neighbours (and, unless ``interior``, the end values)."""
    vals = [] if interior else [y[0], y[-1]]
    for i in np.nonzero((y[1:-1] < y[:-2]) & (y[1:-1] <= y[2:]))[0] + 1:
        c = np.polyfit(t[i - 1:i + 2] - t[i], y[i - 1:i + 2], 2)
        vals.append(c[2] - c[1] ** 2 / (4 * c[0]))
    return min(vals)


def test_flight_clearances_match_a_dense_resampling_after_a_take_off_from_rest():
    """Issue 19 item 14. The foot leaves the ground with zero height and vertical velocity (and
    h ~ t^3 after it); at amplitude 0.565 rad a cubic through the first interval's end values dips
    below zero there, and the per-hop table read -2e-11 m, a graze, for a foot that clears the
    ground by 1.17 cm. The clearances at 200 Hz against the same integration sampled at 40 kHz
    (the sample rate does not change the steps), the dense minima refined by parabolas."""
    opts = replace(OPTIONS, t_final=1.1)
    tr = simulate(P, gait_controller(0.565, hops=1, gait="rest"), EQ.state(), opts)
    dense = simulate(P, gait_controller(0.565, hops=1, gait="rest"), EQ.state(), replace(opts, sample_rate=40000.0))
    (hop,) = hop_table(tr, P)
    ((to, land),) = hop_events(dense)
    assert (to.t, land.t) == (hop.t_takeoff, hop.t_landing)  # the same flight
    i0, i1 = np.nonzero(dense.t == to.t)[0][-1], np.nonzero(dense.t == land.t)[0][0]
    assert dense.state[i0, 1] == 0.0 and dense.state[i0, 5] == 0.0  # a take-off from rest
    t = dense.t[i0:i1 + 1]
    foot, joint, tip = heights(P, dense.state[i0:i1 + 1].T)
    assert hop.min_clearance_foot > 0.01
    assert hop.min_clearance_foot == pytest.approx(_dense_minimum(t, foot, interior=True), abs=2e-9)
    assert hop.min_clearance_joint == pytest.approx(_dense_minimum(t, joint, interior=False), abs=2e-9)
    assert hop.min_clearance_tip == pytest.approx(_dense_minimum(t, tip, interior=False), abs=2e-9)
    # the hop experiment's metrics are the same numbers (one function)
    m = hop_metrics(tr, P, gait_controller(0.565), EQ)
    assert (m["min_clearance_foot"], m["min_clearance_joint"], m["min_clearance_tip"]) == (
        hop.min_clearance_foot, hop.min_clearance_joint, hop.min_clearance_tip)


def test_per_hop_table_reports_flight_clearances_and_torques(rest_gait):
    tr, _ = rest_gait
    for h in hop_table(tr, P):
        assert h.flight_time == pytest.approx(h.t_landing - h.t_takeoff)
        assert 0.01 <= h.min_clearance_foot < 0.5  # the planner's 1 cm bound holds in the simulation
        assert h.min_clearance_joint > 0.01 and h.min_clearance_tip > 0.01
        rows = (tr.t >= h.t_takeoff) & (tr.t <= h.t_landing) & np.array([m is Mode.FLIGHT for m in tr.mode])
        assert h.peak_torque_flight == pytest.approx(np.max(np.abs(tr.u[rows])))
        assert h.peak_torque >= h.peak_torque_flight
        assert h.work_positive <= h.work_absolute


def test_a_failing_hop_ends_the_gait_with_its_outcome_and_the_hops_completed():
    """Continuous gait at the paper's parameters: the second take-off has no solution of Eq. 6."""
    ctrl = gait_controller(hops=8, gait="continuous")
    tr = simulate(P, ctrl, EQ.state(), SimulationOptions(t_final=6.0, max_step=0.01))
    assert tr.outcome == "no_drift_cancellation" and tr.reason == "eq6_no_solution"
    assert tr.message.startswith("hop 2 of 8 failed (1 completed): Eq. 6 has no solution")
    assert len(ctrl.landings) == 1 and len(hop_table(tr, P)) == 1
    m = gait_metrics(tr, P)
    assert m.hops_completed == 1 and m.average_speed is None and m.outcome == "no_drift_cancellation"
    # at the landing the regulator rejoined the orbit at the phase nearest the post-impact state
    i = _rows_at(tr, ctrl.landings, after=True)[0]
    (t_start, t_ref0), phase = ctrl.excitations[1], ctrl.rejoin_phases[0]
    assert t_start == tr.t[i]
    orbit = ctrl.excite.target
    # (the reference a turn on in theta1 and back in theta2: the branch of the landed robot after n = 1)
    turned = orbit.state((phase - orbit.phase) / TWO_PI * orbit.period) + [TWO_PI, -TWO_PI, 0.0, 0.0]
    assert np.allclose(tr.reference[i], turned, atol=1e-12)
    assert phase == pytest.approx(nearest_orbit_phase(orbit, pinned_state(tr.state[i])), abs=1e-9)
    # no second excitation from rest: the regulator went straight on from the landing
    assert t_ref0 != t_start and len(ctrl.excitations) == 2


def test_nearest_orbit_phase_recovers_the_phase_of_a_state_on_the_orbit():
    orbit = make_orbit(P, PHI, 0.54, 2.7, allow_under_ground=True)
    for phase in (0.0, 1.0, 3.2, 6.1):
        w = orbit.state((phase - orbit.phase) / TWO_PI * orbit.period)
        assert nearest_orbit_phase(orbit, w) == pytest.approx(phase, abs=1e-7)


def test_bad_gait_parameters_are_refused():
    for kw in ({"hops": 0}, {"hops": 1.5}, {"gait": "trot"}, {"rest_time": -1.0}, {"rejoin": "far"},
               {"start": "air"}):
        with pytest.raises(ValueError):
            gait_controller(**kw)


# ---------------------------------------------------------------- issue 8, item 6: started in the air

def test_a_hop_started_in_the_air_falls_with_the_joint_held_lands_and_then_hops():
    """y = 0.3 m at rest: with the joint held the robot falls as a rigid body (free fall), lands, hops."""
    ctrl = gait_controller()
    start = EQ.state()
    start[1] = 0.3
    tr = simulate(P, ctrl, start, SimulationOptions(t_final=3.6, max_step=0.01))
    touchdown = tr.events[1]
    assert touchdown.kind == "touchdown" and touchdown.mode_before is Mode.FLIGHT
    assert touchdown.t == pytest.approx(math.sqrt(2 * 0.3 / P.g), rel=1e-7)  # free fall from rest
    fall = tr.t < touchdown.t
    assert np.allclose(tr.state[fall, 2:4], start[2:4], atol=1e-9)  # angles held (zero momentum)
    assert ctrl.plans[0].t_takeoff > touchdown.t + 2.0  # the fall itself was not planned as a hop
    assert len(ctrl.plans) == 1 and len(ctrl.landings) == 1 and tr.outcome == "completed"
    assert ctrl.excitations == [(touchdown.t + 2.0, touchdown.t + 2.0)]  # rest, then excite
    hop = hop_table(tr, P)[0]
    assert hop.n == 1 and max(hop.landing_error_theta1, hop.landing_error_theta2) < 1e-6


def test_a_hop_started_high_in_the_air_does_not_end_at_t0():
    ctrl = gait_controller()
    start = EQ.state()
    start[1] = 5.0
    tr = simulate(P, ctrl, start, SimulationOptions(t_final=1.2, max_step=0.01))
    assert tr.t[-1] == 1.2 and tr.outcome == "completed"
    assert tr.events[1].kind == "touchdown" and tr.events[1].t == pytest.approx(math.sqrt(10.0 / P.g), rel=1e-7)


def test_a_torque_that_throws_the_foot_off_at_t0_is_refused_in_words():
    """poles [-1000]*4: the first regulator torque (~1e10 N m) would need the ground to pull the foot down."""
    ctrl = gait_controller(poles=[-1000.0] * 4)
    tr = simulate(P, ctrl, EQ.state(), OPTIONS)
    assert tr.outcome == "thrown_off" and tr.reason == "torque_lifts_foot_at_start"
    assert tr.t[-1] == 0.0
    assert "would need the ground to pull the foot down" in tr.message
    assert "no take-off to plan a flight from" in tr.message and "slower poles" in tr.message
    assert not ctrl.plans  # no 0 s flight plan any more


def test_a_run_starting_at_a_takeoff_plans_its_flight():
    """A start at ground level with the centre of mass rising is a take-off: planned and landed as planned."""
    ctrl = gait_controller()
    first = simulate(P, ctrl, EQ.state(), SimulationOptions(t_final=0.7, max_step=0.01))
    takeoff = next(e for e in first.events if e.mode_after is Mode.FLIGHT).state.copy()
    takeoff[5] = 1e-6  # the foot just leaving the ground
    tr = simulate(P, ctrl, takeoff, SimulationOptions(t_final=0.45, max_step=0.01))
    assert len(ctrl.plans) == 1 and ctrl.plans[0].t_takeoff == 0.0 and len(ctrl.landings) == 1
    i = int(np.nonzero(tr.t == ctrl.landings[0])[0][0])
    assert np.all(np.abs(wrap_angle(tr.state[i, 2:4] - takeoff[2:4])) < 1e-6)
