"""Stance control: zero-dynamics feedback, orbits of Eqs. 1-4, the regulator (Section 2.1)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from twolink.control.stance import (
    StanceRegulator,
    alpha,
    decoupling_and_alpha,
    design_regulator,
    linearizing_torque,
    orbit_ground_force,
    pinned_dynamics,
)
from twolink.control.zero_dynamics import OrbitError, eq4_rhs, equilibrium, make_orbit
from twolink.model.contact import stance_dynamics
from twolink.model.kinematics import positions
from twolink.model.parameters import RobotParameters
from twolink.sim.hybrid import SimulationOptions, simulate

P = RobotParameters()
PHI = math.pi - 0.5
RNG = np.random.default_rng(7)


def random_pinned_states(n):
    return np.column_stack(
        [RNG.uniform(-1, 1, n), RNG.uniform(0.3, 2.8, n), RNG.normal(0, 2, n), RNG.normal(0, 2, n)]
    )


def output_acceleration(x, u):
    dx = pinned_dynamics(P, x, u)
    return 2 * dx[2] + dx[3]


@pytest.mark.parametrize("x", random_pinned_states(10))
def test_alpha_gives_zero_output_acceleration_and_beta_v(x):
    beta, a = decoupling_and_alpha(P, x)
    assert output_acceleration(x, a) == pytest.approx(0.0, abs=1e-9)
    v = 3.7
    assert output_acceleration(x, a + v) == pytest.approx(beta * v, rel=1e-9)
    assert output_acceleration(x, linearizing_torque(P, x, v)) == pytest.approx(v, rel=1e-9)


def test_equilibrium_has_com_over_foot_and_weight_as_ground_force():
    eq = equilibrium(P, PHI)
    assert 2 * eq.theta1 + eq.theta2 == pytest.approx(PHI)
    assert eq4_rhs(P, PHI, eq.theta1) == pytest.approx(0.0, abs=1e-12)
    s = eq.state()
    assert positions(P, s).com[0] == pytest.approx(0.0, abs=1e-12)
    assert positions(P, s).com[1] > 0
    x = np.array([eq.theta1, eq.theta2, 0, 0])
    _, F = stance_dynamics(P, s, alpha(P, x))
    assert F[0] == pytest.approx(0.0, abs=1e-9)
    assert F[1] == pytest.approx(P.total_mass * P.g, rel=1e-12)
    assert eq.is_centre  # I < 0 for the paper's masses


def test_orbit_period_matches_integrated_eqs_3_4():
    orbit = make_orbit(P, PHI, 0.3, 0.0)
    inertia = P.zero_dynamics_inertia

    def rhs(t, z):
        return [z[1], eq4_rhs(P, PHI, z[0]) / inertia]

    def upward_crossing(t, z):
        return z[1]

    upward_crossing.direction = -1.0  # dtheta1 falls through zero at the maximum
    w0 = orbit.state(0.0)
    sol = solve_ivp(rhs, (0, 3 * orbit.period), [w0[0], w0[2]], events=upward_crossing,
                    rtol=1e-12, atol=1e-12)
    maxima = sol.t_events[0]
    maxima = maxima[maxima > 1e-6]
    assert np.diff(np.r_[0.0, maxima])[:2] == pytest.approx([orbit.period] * 2, rel=1e-8)
    ts = np.linspace(0, 2 * orbit.period, 50)
    dense = solve_ivp(rhs, (0, ts[-1]), [w0[0], w0[2]], t_eval=ts, rtol=1e-12, atol=1e-12)
    assert dense.y[0] == pytest.approx(orbit.theta1(ts), abs=1e-8)


def test_orbit_rejects_separatrix_and_under_ground():
    with pytest.raises(OrbitError, match="closed orbit"):
        make_orbit(P, PHI, math.pi)
    with pytest.raises(OrbitError, match="under the ground"):
        make_orbit(P, PHI, 0.6)
    deep = make_orbit(P, PHI, 0.6, allow_under_ground=True)
    assert min(deep.min_heights()) < 0
    with pytest.raises(OrbitError, match="saddle"):
        make_orbit(RobotParameters(m3=1.0), PHI, 0.1)


def test_state_on_orbit_stays_on_it_under_alpha():
    orbit = make_orbit(P, PHI, 0.2, 0.4)

    def rhs(t, x):
        return pinned_dynamics(P, x, alpha(P, x))

    T = 5 * orbit.period
    sol = solve_ivp(rhs, (0, T), orbit.state(0.0), method="DOP853", rtol=1e-12, atol=1e-12,
                    t_eval=np.linspace(0, T, 200))
    drift = np.max(np.abs(sol.y - orbit.state(sol.t)))
    assert drift < 1e-7


def characteristic_polynomial(M):
    """Faddeev-LeVerrier: coefficients of det(sI - M), leading 1."""
    n = M.shape[0]
    coeffs = [1.0]
    Mk = np.zeros_like(M)
    for k in range(1, n + 1):
        Mk = M @ Mk + coeffs[-1] * np.eye(n)
        coeffs.append(-np.trace(M @ Mk) / k)
    return np.array(coeffs)


def test_closed_loop_poles_repeated_and_distinct():
    eq = equilibrium(P, PHI)
    design = design_regulator(P, eq, [-5.0] * 4)
    # A 4-fold pole is too ill-conditioned for eigvals to 1e-6; compare the characteristic polynomial.
    assert characteristic_polynomial(design.closed_loop) == pytest.approx(np.poly([-5.0] * 4), rel=1e-6)
    N = design.closed_loop + 5 * np.eye(4)
    assert np.linalg.norm(np.linalg.matrix_power(N, 4)) < 1e-6 * np.linalg.norm(N) ** 4
    distinct = design_regulator(P, eq, [-3.0, -4.0, -5.0, -6.0])
    assert np.sort(np.linalg.eigvals(distinct.closed_loop).real) == pytest.approx([-6, -5, -4, -3], abs=1e-6)
    assert np.abs(np.linalg.eigvals(distinct.closed_loop).imag).max() < 1e-6


def test_regulator_converges_to_orbit_on_pinned_model():
    eq = equilibrium(P, PHI)
    orbit = make_orbit(P, PHI, 0.1, 1.0)
    ctrl = StanceRegulator(P, design_regulator(P, eq, [-5.0] * 4), orbit)
    x0 = orbit.state(0.0) + np.array([0.03, -0.02, 0.1, -0.1])

    def rhs(t, x):
        s = np.array([0, 0, x[0], x[1], 0, 0, x[2], x[3]])
        return pinned_dynamics(P, x, ctrl(t, s, None))

    sol = solve_ivp(rhs, (0, 6), x0, rtol=1e-10, atol=1e-10, t_eval=[0.0, 6.0])
    e0 = np.abs(sol.y[:, 0] - orbit.state(0.0)).max()
    e_end = np.abs(sol.y[:, -1] - orbit.state(6.0)).max()
    assert e_end < 1e-3 * e0


def test_small_orbit_leaves_cone_on_left_only_and_large_needs_negative_fy():
    _, F_small = orbit_ground_force(P, make_orbit(P, PHI, 0.15))
    margin = P.mu_s * F_small[:, 1] - np.abs(F_small[:, 0])
    assert (margin < 0).any() and F_small[:, 1].min() > 0
    assert (F_small[margin < 0, 0] < 0).all()  # left side of the cone (Fx < 0)
    _, F_large = orbit_ground_force(P, make_orbit(P, PHI, 0.35))
    assert F_large[:, 1].min() < 0


def test_sliding_gait_slides_in_one_direction_and_stays_on_the_ground():
    eq = equilibrium(P, PHI)
    orbit = make_orbit(P, PHI, 0.15, 0.0)
    ctrl = StanceRegulator(P, design_regulator(P, eq, [-5.0] * 4), orbit)
    tr = simulate(P, ctrl, orbit.full_state(0.0), SimulationOptions(t_final=4.0, max_step=0.01))
    assert tr.outcome == "completed"
    slides = [e for e in tr.events if e.kind == "cone_exit"]
    # Figure 4 for this orbit: its pinning force leaves the cone once per period, first at t1 (the run
    # starts on the orbit and follows it until then); the reference is phase-locked to the orbit's
    # clock, so the foot slides at t1 + k T: floor((t_final - t1) / T) + 1 times.
    from scipy.optimize import brentq

    def margin(t):
        w = orbit.state(t)
        fx, fy = stance_dynamics(P, np.array([0, 0, w[0], w[1], 0, 0, w[2], w[3]]), alpha(P, w))[1]
        return P.mu_s * fy - abs(fx)

    ts = np.linspace(0.0, orbit.period, 2001)
    m = np.array([margin(t) for t in ts])
    down = np.flatnonzero((m[:-1] > 0) & (m[1:] <= 0))
    assert len(down) == 1
    t1 = brentq(margin, ts[down[0]], ts[down[0] + 1], xtol=1e-13)
    assert slides[0].t == pytest.approx(t1, abs=1e-6)
    assert len(slides) == math.floor((4.0 - t1) / orbit.period) + 1
    assert np.diff([e.t for e in slides]) == pytest.approx(orbit.period, rel=1e-2)
    assert {e.detail["direction"] for e in slides} == {1}
    assert np.all(tr.state[:, 1] == 0.0)
    assert np.all(np.diff(tr.state[:, 0]) >= -1e-12)  # never slides back
    assert tr.state[-1, 0] > 0.02


def test_orbits_solve_eqs_3_4_for_other_masses_and_saddles_are_refused():
    """For random robots the orbit w(t) satisfies Eq. 3-4, or make_orbit says there is none."""
    rng = np.random.default_rng(11)
    built = refused = 0
    for _ in range(60):
        p = RobotParameters(m1=rng.uniform(0.5, 5), m2=rng.uniform(1, 10), m3=rng.uniform(1, 10),
                            l1=rng.uniform(0.3, 1.2), l2=rng.uniform(0.3, 1.2))
        phi = rng.uniform(1.5, 3.1)
        try:
            orbit = make_orbit(p, phi, 0.05, allow_under_ground=True)
        except OrbitError as err:
            assert "saddle" in str(err)
            refused += 1
            continue
        built += 1
        ts = np.linspace(0, orbit.period, 7)
        h = 1e-5
        acc = (orbit.theta1(ts + h) - 2 * orbit.theta1(ts) + orbit.theta1(ts - h)) / h**2
        rhs = eq4_rhs(p, phi, orbit.theta1(ts)) / p.zero_dynamics_inertia
        assert acc == pytest.approx(rhs, rel=1e-4, abs=1e-4 * np.abs(rhs).max())
    assert built > 5 and refused > 5


def test_vanishing_decoupling_term_ends_the_run_as_controller_singular():
    """beta = I / det(M_t): with (m2 + m3) l1^2 = m3 l2^2 the feedback alpha cannot be formed."""
    l2 = math.sqrt((3.5 + 1e-9) / 7.0)  # I = -1e-9 kg m^2
    p = RobotParameters(l2=l2)
    eq = equilibrium(p, PHI)
    design = design_regulator(RobotParameters(), equilibrium(RobotParameters(), PHI), [-5.0] * 4)
    ctrl = StanceRegulator(p, design, eq)
    beta, _ = decoupling_and_alpha(p, np.array([eq.theta1, eq.theta2, 0.0, 0.0]))
    assert abs(beta) < 1e-6
    tr = simulate(p, ctrl, eq.state(), SimulationOptions(t_final=1.0))
    assert tr.outcome == "controller_singular"
    assert tr.reason == "decoupling_near_zero"
    assert "t = 0 s" in tr.message
    assert len(tr.t) >= 1


def test_amplitude_scan_brackets_the_first_cone_exit_and_negative_fy():
    from twolink.control.orbit_forces import amplitude_scan, force_stats

    result, table = amplitude_scan(P, PHI, np.linspace(0.02, 0.5, 12))
    for key, leaves in (("cone_exit_amplitude", lambda s: s["leaves_cone"]),
                        ("negative_fy_amplitude", lambda s: s["needs_negative_Fy"])):
        a = result[key]
        below = force_stats(P, orbit_ground_force(P, make_orbit(P, PHI, a - 1e-4))[1])
        above = force_stats(P, orbit_ground_force(P, make_orbit(P, PHI, a + 1e-4))[1])
        assert not leaves(below) and leaves(above), key
    assert result["cone_exit_amplitude"] < result["negative_fy_amplitude"]
    assert len(table["amplitude"]) == result["scan_valid"] < 12  # 0.5 rad puts the tip under the ground


@pytest.mark.parametrize("method", ["RK45", "compiled"])
def test_decoupling_term_falling_to_singular_tol_mid_run_is_a_located_event(method):
    """On the 0.3 rad orbit |beta| rises from 0.03678 to 0.0372 and falls back through 0.0367 near
    t = 0.128 s. The run ends there as a located controller_singular event, at the crossing of a
    run without the guard sampled every 10 us (before, the torque was refused as soon as |beta| <
    singular_tol, at a trial stage past the crossing: both integrators ended at t = 0.12889 s, no event)."""
    tol = 0.0367
    eq = equilibrium(P, PHI)
    design = design_regulator(P, eq, [-5.0] * 4)
    orbit = make_orbit(P, PHI, 0.3, allow_under_ground=True)
    opts = SimulationOptions(t_final=0.2, method=method)
    tr = simulate(P, StanceRegulator(P, design, orbit, singular_tol=tol), eq.state(), opts)
    assert tr.outcome == "controller_singular", tr.message
    event = tr.events[-1]
    assert event.kind == "controller_singular"
    assert tr.t[-1] == event.t and 0.12 < event.t < 0.13

    dense = simulate(P, StanceRegulator(P, design, orbit, singular_tol=1e-6), eq.state(),
                     SimulationOptions(t_final=0.2, method=method, sample_rate=1e5))
    g = np.array([abs(decoupling_and_alpha(P, s[[2, 3, 6, 7]])[0]) - tol for s in dense.state])
    i = np.flatnonzero((g[:-1] > 0) & (g[1:] <= 0))[0]
    crossing = dense.t[i] - g[i] * (dense.t[i + 1] - dense.t[i]) / (g[i + 1] - g[i])
    assert event.t == pytest.approx(crossing, abs=1e-9)
    assert abs(decoupling_and_alpha(P, event.state[[2, 3, 6, 7]])[0]) == pytest.approx(tol, abs=1e-12)


@pytest.mark.parametrize("method", ["RK45", "compiled"])
def test_decoupling_term_under_singular_tol_at_the_start_ends_the_run_there(method):
    """|beta| = 0.03678 at the equilibrium: with singular_tol = 0.05 (above |beta|, but under the
    torque's floor of 2 |beta|) the run ends at t = 0 as controller_singular, not silently on."""
    eq = equilibrium(P, PHI)
    design = design_regulator(P, eq, [-5.0] * 4)
    tr = simulate(P, StanceRegulator(P, design, eq, singular_tol=0.05), eq.state(),
                  SimulationOptions(t_final=1.0, method=method))
    assert tr.outcome == "controller_singular"
    assert tr.events[-1].kind == "controller_singular" and tr.events[-1].t == 0.0
    assert tr.t.tolist() == [0.0]
