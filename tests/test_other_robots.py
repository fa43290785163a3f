"""Physics invariants, a sliding gait and a hop on two robots other than the paper's.

The paper's robot has m2 = m3 and mu_d = 0.8 mu_s, which hide swapped masses and swapped friction
coefficients. These robots have unequal masses, other lengths and other friction pairs:

* B: m = (3, 9, 5) kg, l = (0.5, 0.95) m, mu_s = 0.4, mu_d = 0.25;
* C: m = (2.5, 6.5, 8) kg, l = (0.5, 0.7) m, mu_s = 0.55, mu_d = 0.35.

Expectations are derived, not copied from a run: the slide amplitude and direction come from the
Figure 4 force analysis of each robot (an orbit whose pinning force leaves the static cone on one
side only, with Fy > 0 throughout, slides once per period away from that side, first at the
instant the orbit's force reaches the cone); the hop's (n, j), flight time, landing configuration
and flight advance come from the take-off state (Eq. 6 with an independent search, the ballistic
centre of mass, conservation of p_theta1). Energy, momentum, friction and mode-consistency
invariants are checked on every run, with the energy and momenta from `helpers.point_kinematics`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from helpers import energy_independent, point_kinematics
from planner_brute_force import brute_force_plan, takeoff_quantities
from twolink.control.base import ConstantTorque
from twolink.control.tracker import ComputedTorque
from twolink.control.hop import HopController
from twolink.control.orbit_forces import amplitude_scan, force_stats
from twolink.control.stance import StanceRegulator, alpha, design_regulator, orbit_ground_force
from twolink.control.zero_dynamics import equilibrium, make_orbit
from twolink.experiment.metrics import hop_metrics
from twolink.model.contact import stance_dynamics
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode
from twolink.sim.hybrid import SimulationOptions, simulate

PHI = math.pi - 0.5
TWO_PI = 2 * math.pi
ROBOTS = {
    "B": RobotParameters(m1=3.0, m2=9.0, m3=5.0, l1=0.5, l2=0.95, mu_s=0.4, mu_d=0.25),
    "C": RobotParameters(m1=2.5, m2=6.5, m3=8.0, l1=0.5, l2=0.7, mu_s=0.55, mu_d=0.35),
}
#: Hopping orbits (amplitude, phase at t = 0) [rad]: large enough that Fy reaches zero on the orbit.
HOPS = {"B": (0.80, 2.0), "C": (0.44, 2.7)}
SAMPLE_RATE = 2000.0  # [Hz] dense output rows for the quadratures of the power balance


def com_and_velocity(p: RobotParameters, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rs, vs = point_kinematics(p, s)
    ms = (p.m1, p.m2, p.m3)
    return (sum(m * r for m, r in zip(ms, rs)) / p.total_mass, sum(m * v for m, v in zip(ms, vs)) / p.total_mass)


def L_com(p: RobotParameters, s: np.ndarray) -> float:
    rs, vs = point_kinematics(p, s)
    c, vc = com_and_velocity(p, s)
    return sum(m * ((r - c)[0] * (v - vc)[1] - (r - c)[1] * (v - vc)[0])
               for m, r, v in zip((p.m1, p.m2, p.m3), rs, vs))


def slide_orbit(p: RobotParameters):
    """Figure 4 for this robot: an amplitude a quarter of the way from the first cone exit to the
    first Fy < 0 (or to the largest valid orbit), its force statistics and the orbit."""
    result, _ = amplitude_scan(p, PHI, np.linspace(0.02, 0.6, 30))
    lo = result["cone_exit_amplitude"]
    assert lo is not None, "Figure 4: no orbit's pinning force leaves the static cone"
    hi = result["negative_fy_amplitude"] or result["largest_valid_amplitude"]
    amplitude = lo + 0.25 * (hi - lo)
    orbit = make_orbit(p, PHI, amplitude)
    return orbit, force_stats(p, orbit_ground_force(p, orbit)[1])


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name, p in ROBOTS.items():
        eq = equilibrium(p, PHI)
        design = design_regulator(p, eq, [-5.0] * 4)
        orbit, stats = slide_orbit(p)
        slide = simulate(p, StanceRegulator(p, design, orbit), orbit.full_state(0.0),
                         SimulationOptions(t_final=3 * orbit.period, max_step=0.01, sample_rate=SAMPLE_RATE))
        amp, phase = HOPS[name]
        hop_orbit = make_orbit(p, PHI, amp, phase, allow_under_ground=True)
        ctrl = HopController(StanceRegulator(p, design, hop_orbit), StanceRegulator(p, design, eq),
                             ComputedTorque(), recovery_time=0.1)
        hop = simulate(p, ctrl, eq.state(), SimulationOptions(t_final=3.0, max_step=0.01, sample_rate=SAMPLE_RATE))
        u_hold = alpha(p, np.array([eq.theta1, eq.theta2, 0.0, 0.0]))
        push = ConstantTorque(u_hold + 8.0)  # cone exit, slide, lift-off, flight, touchdown
        pushed = simulate(p, push, eq.state(), SimulationOptions(t_final=1.0, sample_rate=SAMPLE_RATE,
                                                                  rtol=1e-10, atol=1e-11))
        out[name] = {"p": p, "eq": eq, "orbit": orbit, "stats": stats, "slide": slide, "hop": hop,
                     "hop_ctrl": ctrl, "pushed": pushed}
    return out


KINDS = ("slide", "hop", "pushed")


def segments(tr):
    """(start, end) row ranges of the continuous phases (rows strictly between two events)."""
    cuts = [0] + [i for i in range(1, len(tr.t)) if tr.t[i] == tr.t[i - 1]] + [len(tr.t)]
    return [(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b - a >= 2]


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("kind", KINDS)
def test_event_chain_and_rows_on_each_side(runs, name, kind):
    tr = runs[name][kind]
    assert tr.outcome == "completed", tr.message
    ev = tr.events
    assert ev[0].kind == "start" and ev[0].mode_after is tr.mode[0]
    for a, b in zip(ev[:-1], ev[1:]):
        assert a.mode_after is b.mode_before, (a.kind, b.kind)
    for e in ev[1:]:
        rows = np.flatnonzero(tr.t == e.t)
        assert rows.size >= 2
        assert tr.mode[rows[0]] is e.mode_before and tr.mode[rows[-1]] is e.mode_after
        np.testing.assert_array_equal(tr.state[rows[-1]], e.state)


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("kind", KINDS)
def test_contact_forces_and_mode_consistency(runs, name, kind):
    """Stance inside the static cone, slide on the dynamic cone against the slip, flight force-free;
    at every event the mode entered is the consistent one for the force there."""
    p, tr = runs[name]["p"], runs[name][kind]
    W = p.total_mass * p.g
    fx, fy = tr.force[:, 0], tr.force[:, 1]
    for i, m in enumerate(tr.mode):
        s = tr.state[i]
        if m is Mode.STANCE:
            assert s[1] == 0.0 and s[4] == 0.0 and s[5] == 0.0
            assert p.mu_s * fy[i] - abs(fx[i]) > -1e-6 * W
        elif m is Mode.SLIDE:
            assert s[1] == 0.0 and s[5] == 0.0 and fy[i] > -1e-6 * W
            assert abs(fx[i]) == pytest.approx(p.mu_d * fy[i], rel=1e-9, abs=1e-9)
            assert fx[i] * s[4] <= 1e-9 * W
        else:
            assert fx[i] == 0.0 and fy[i] == 0.0
    for e in tr.events[1:]:
        after = np.flatnonzero(tr.t == e.t)[-1]
        u = tr.u[after]
        if e.mode_after is Mode.STANCE:  # the pinning force is inside the static cone
            f = stance_dynamics(p, e.state, u)[1]
            assert f[1] > 0 and abs(f[0]) <= p.mu_s * f[1] * (1 + 1e-9)
        if e.kind == "cone_exit":  # on the cone boundary, then sliding away from the pinning force
            f = stance_dynamics(p, e.state, u)[1]
            assert abs(p.mu_s * f[1] - abs(f[0])) < 1e-6 * W
            assert e.mode_after is Mode.SLIDE and e.detail["direction"] == (-1 if f[0] > 0 else 1)
        if e.kind == "slip_stop" and e.mode_after is Mode.SLIDE:  # only when it cannot stick
            f = stance_dynamics(p, e.state, u)[1]
            assert abs(f[0]) > p.mu_s * f[1] * (1 - 1e-9)
        if e.kind == "liftoff":
            before = np.flatnonzero(tr.t == e.t)[0]
            assert abs(tr.force[before, 1]) < 1e-6 * W and e.mode_after is Mode.FLIGHT


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("kind", KINDS)
def test_power_balance_in_every_phase(runs, name, kind):
    """dE/dt = u dtheta2/dt + Fx dx/dt in every continuous phase (the normal force does no work,
    the foot does not move in stance); an impact never adds energy."""
    p, tr = runs[name]["p"], runs[name][kind]
    E = np.array([energy_independent(p, s) for s in tr.state])
    power = tr.u * tr.state[:, 7] + tr.force[:, 0] * tr.state[:, 4]
    checked = 0
    for a, b in segments(tr):
        t = tr.t[a:b]
        work = np.trapezoid(power[a:b], t)
        # trapezoid error ~ dt^2/12 * T * max|P''|; bound it from the samples' own second differences
        dt = np.diff(t).max()
        ddp = np.abs(np.diff(power[a:b], 2)).max() / dt**2 if b - a > 2 else 0.0
        tol = dt**2 / 12 * (t[-1] - t[0]) * ddp + 1e-7 * (1 + abs(E[a]))
        assert E[b - 1] - E[a] == pytest.approx(work, abs=tol), (tr.mode[a], t[0])
        checked += 1
    assert checked >= 2
    for e in tr.events:
        if e.kind == "touchdown":
            rows = np.flatnonzero(tr.t == e.t)
            assert E[rows[-1]] <= E[rows[0]] + 1e-9 * abs(E[rows[0]])


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("kind", ("hop", "pushed"))
def test_momentum_in_flight(runs, name, kind):
    """In flight: p_theta1 (L about the COM) is constant whatever the torque, the COM moves on a parabola."""
    p, tr = runs[name]["p"], runs[name][kind]
    flights = [(a, b) for a, b in segments(tr) if tr.mode[a] is Mode.FLIGHT and b - a > 10]
    assert flights
    for a, b in flights:
        L = np.array([L_com(p, s) for s in tr.state[a:b]])
        assert np.ptp(L) < 1e-7 * max(1.0, abs(L[0]))
        c0, v0 = com_and_velocity(p, tr.state[a])
        for i in range(a, b, 7):
            tau = tr.t[i] - tr.t[a]
            c, v = com_and_velocity(p, tr.state[i])
            np.testing.assert_allclose(c, c0 + v0 * tau + np.array([0.0, -0.5 * p.g * tau**2]), atol=3e-7)
            np.testing.assert_allclose(v, v0 + np.array([0.0, -p.g * tau]), atol=1e-6)


@pytest.mark.parametrize("name", ROBOTS)
def test_sliding_gait_follows_the_figure_4_analysis(runs, name):
    """The orbit's force leaves the cone on one side only with Fy > 0: the foot slides away from
    that side, once per period, never leaves the ground, and first slides exactly when the pinned
    orbit's force reaches the cone (the run starts on the orbit, so it follows it until then)."""
    r = runs[name]
    p, orbit, stats, tr = r["p"], r["orbit"], r["stats"], r["slide"]
    assert stats["leaves_cone"] and not stats["needs_negative_Fy"] and len(stats["leaves_cone_sides"]) == 1
    expected = 1 if stats["leaves_cone_sides"] == ["left"] else -1  # left: Fx < 0 holds the foot back
    exits = [e for e in tr.events if e.kind == "cone_exit"]
    assert {e.detail["direction"] for e in exits} == {expected}
    assert all(m is not Mode.FLIGHT for m in tr.mode)
    assert np.all(expected * np.diff(tr.state[:, 0]) >= -1e-12) and expected * tr.state[-1, 0] > 0

    def margin(t):
        w = orbit.state(t)
        s = np.array([0.0, 0.0, w[0], w[1], 0.0, 0.0, w[2], w[3]])
        fx, fy = stance_dynamics(p, s, alpha(p, w))[1]
        return p.mu_s * fy - abs(fx)

    ts = np.linspace(0.0, orbit.period, 2001)
    m = np.array([margin(t) for t in ts])
    down = np.flatnonzero((m[:-1] > 0) & (m[1:] <= 0))
    assert len(down) == 1  # one excursion out of the cone per period
    t_first = brentq(margin, ts[down[0]], ts[down[0] + 1], xtol=1e-13)
    assert exits[0].t == pytest.approx(t_first, abs=1e-6)
    # the reference keeps the orbit's clock: a slide at t1 + k T within the three periods
    assert len(exits) == math.floor((3 * orbit.period - t_first) / orbit.period) + 1
    assert np.diff([e.t for e in exits]) == pytest.approx(orbit.period, rel=1e-2)


@pytest.mark.parametrize("name", ROBOTS)
def test_hop_matches_eq6_and_the_ballistic_flight(runs, name):
    r = runs[name]
    p, tr, ctrl, eq = r["p"], r["hop"], r["hop_ctrl"], r["eq"]
    to = next(e for e in tr.events if e.mode_after is Mode.FLIGHT)
    assert to.kind == "liftoff"
    found, U, psi_g, T = brute_force_plan(p, to.state)
    assert found, "Eq. 6 and the clearance bound admit a plan"
    n, j = found[0][0], found[0][1]
    plan = ctrl.plans[0]
    assert (plan.n, plan.j) == (n, j) and plan.T == pytest.approx(T, rel=1e-12)
    assert U[0] < n * psi_g + TWO_PI * j < U[1]
    landing = next(e for e in tr.events if e.kind == "touchdown")
    pre = tr.state[np.flatnonzero(tr.t == landing.t)[0]]
    assert landing.t - to.t == pytest.approx(T, abs=1e-7)
    assert pre[2] - to.state[2] == pytest.approx(TWO_PI * j, abs=1e-6)  # theta1 turns by 2 pi j
    assert pre[3] - to.state[3] == pytest.approx(-TWO_PI * n, abs=1e-6)  # theta2 by -2 pi n
    np.testing.assert_allclose(pre[6:8], to.state[6:8], atol=1e-5)  # lands with the take-off rates
    _, com, vcom, _ = takeoff_quantities(p, to.state)
    assert pre[0] - to.state[0] == pytest.approx(vcom[0] * T, abs=1e-6)  # the foot moved as the COM
    m = hop_metrics(tr, p, ctrl, eq)
    assert m["outcome"] == "hopped" and m["bounces_after_landing"] == 0
    assert m["landing_error_theta1"] < 1e-6 and m["landing_error_theta2"] < 1e-6
