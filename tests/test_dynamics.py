"""Physics checks of the continuous dynamics: flight, stance (pinned) and slide.

Energy, momentum and force identities are computed here from the notes' point-mass positions
(written out independently below), not from the implementation's kinematics.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from twolink.model.contact import (
    consistent_ground_mode,
    flight_dynamics,
    slide_dynamics,
    stance_dynamics,
)
from twolink.model.dynamics import (
    angular_momentum_com,
    energy,
    geometric_phase,
    mass_matrix_and_bias,
)
from helpers import point_kinematics

from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode

P = RobotParameters()
PHI = math.pi - 0.5
TIGHT = dict(method="DOP853", rtol=1e-11, atol=1e-12)


# ----------------------------------------------------------------------------------------
# Independent kinematics (model notes): foot (x, y); joint = foot + l1 (-s1, c1);
# tip = joint + l2 (s12, -c12).
# ----------------------------------------------------------------------------------------


points = point_kinematics


def cross2(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def my_energy(p: RobotParameters, s: np.ndarray) -> float:
    (rs, vs), ms = points(p, s), (p.m1, p.m2, p.m3)
    return sum(0.5 * m * v @ v + m * p.g * r[1] for m, r, v in zip(ms, rs, vs))


def my_com(p: RobotParameters, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rs, vs = points(p, s)
    ms = (p.m1, p.m2, p.m3)
    mt = sum(ms)
    return sum(m * r for m, r in zip(ms, rs)) / mt, sum(m * v for m, v in zip(ms, vs)) / mt


def my_L_com(p: RobotParameters, s: np.ndarray) -> float:
    rs, vs = points(p, s)
    c, vc = my_com(p, s)
    return sum(m * cross2(r - c, v - vc) for m, r, v in zip((p.m1, p.m2, p.m3), rs, vs))


def energy_scale(p: RobotParameters, s: np.ndarray) -> float:
    rs, vs = points(p, s)
    ke = sum(0.5 * m * v @ v for m, v in zip((p.m1, p.m2, p.m3), vs))
    return ke + p.total_mass * p.g * (abs(s[1]) + p.l1 + p.l2)


def equilibrium() -> tuple[np.ndarray, float]:
    """Root of the corrected Eq. 4 on 2 th1 + th2 = phi, with its holding torque."""
    f = lambda t: (P.m2 + P.m3) * P.l1 * math.sin(t) + P.m3 * P.l2 * math.sin(t - PHI)
    th1 = brentq(f, -1.5, 1.5)
    th2 = PHI - 2 * th1
    u = P.m3 * P.g * P.l2 * math.sin(th1 + th2)
    return np.array([0.0, 0.0, th1, th2, 0.0, 0.0, 0.0, 0.0]), u


def test_independent_energy_matches_implementation() -> None:
    rng = np.random.default_rng(0)
    for _ in range(10):
        s = rng.uniform(-3, 3, 8)
        assert energy(P, s) == pytest.approx(my_energy(P, s), rel=1e-12, abs=1e-12)
        M, _ = mass_matrix_and_bias(P, s)
        assert 0.5 * s[4:] @ M @ s[4:] == pytest.approx(
            my_energy(P, s) - P.g * sum(m * r[1] for m, r in zip((P.m1, P.m2, P.m3), points(P, s)[0])),
            rel=1e-12,
        )


# ----------------------------------------------------------------------------------------
# Energy conservation (zero torque) and the power of the torque
# ----------------------------------------------------------------------------------------


FLIGHT_STARTS = [
    np.array([0.0, 1.0, 0.3, 2.5, 0.4, 2.0, 1.5, -3.0]),
    np.array([0.2, 0.0, -1.0, 4.0, -1.0, 0.5, 4.0, 6.0]),  # masses may pass "through" the ground
    np.array([0.0, 0.5, 2.0, 0.5, 0.0, 0.0, -0.7, 0.2]),
]


@pytest.mark.parametrize("s0", FLIGHT_STARTS)
def test_flight_conserves_energy_zero_torque(s0: np.ndarray) -> None:
    sol = solve_ivp(lambda t, s: flight_dynamics(P, s, 0.0)[0], (0, 2.0), s0, dense_output=False,
                    t_eval=np.linspace(0, 2, 41), **TIGHT)
    assert sol.success
    E = np.array([my_energy(P, s) for s in sol.y.T])
    scale = energy_scale(P, s0)
    assert np.max(np.abs(E - E[0])) < 1e-8 * scale
    # the motion is not trivial: the internal angle moved
    assert np.ptp(sol.y[3]) > 0.1 or np.ptp(sol.y[2]) > 0.1


STANCE_STARTS = [
    np.array([0.0, 0.0, 0.3, 2.8, 0.0, 0.0, 0.0, 0.0]),
    np.array([0.0, 0.0, -0.5, 1.0, 0.0, 0.0, 2.0, -3.0]),
    np.array([0.0, 0.0, 1.2, 3.5, 0.0, 0.0, -1.0, 5.0]),
]


@pytest.mark.parametrize("s0", STANCE_STARTS)
def test_stance_conserves_energy_zero_torque(s0: np.ndarray) -> None:
    sol = solve_ivp(lambda t, s: stance_dynamics(P, s, 0.0)[0], (0, 2.0), s0,
                    t_eval=np.linspace(0, 2, 41), **TIGHT)
    assert sol.success
    np.testing.assert_array_equal(sol.y[0:2], 0.0)  # the foot stays pinned
    np.testing.assert_array_equal(sol.y[4:6], 0.0)
    E = np.array([my_energy(P, s) for s in sol.y.T])
    assert np.max(np.abs(E - E[0])) < 1e-8 * energy_scale(P, s0)
    assert np.ptp(sol.y[2]) > 0.1


def _torque(t: float) -> float:
    return 30.0 * math.sin(4.0 * t) + 10.0 * math.cos(11.0 * t) + 5.0


@pytest.mark.parametrize("mode", ["flight", "stance"])
def test_torque_power_is_u_dtheta2(mode: str) -> None:
    """E(t) - E(0) = integral of u dtheta2 (the ground does no work on a pinned foot)."""
    dyn = flight_dynamics if mode == "flight" else stance_dynamics
    s0 = FLIGHT_STARTS[0] if mode == "flight" else STANCE_STARTS[1]

    def rhs(t, z):
        u = _torque(t)
        ds = dyn(P, z[:8], u)[0]
        return np.append(ds, u * z[7])

    sol = solve_ivp(rhs, (0, 1.0), np.append(s0, 0.0), t_eval=np.linspace(0, 1, 21), **TIGHT)
    assert sol.success
    E = np.array([my_energy(P, z[:8]) for z in sol.y.T])
    W = sol.y[8]
    assert np.max(np.abs(W)) > 1.0  # the torque really did work
    assert np.max(np.abs(E - E[0] - W)) < 1e-8 * energy_scale(P, s0)


def test_slide_power_is_torque_plus_friction() -> None:
    """In slide dE/dt = u dtheta2 + Fx dx (friction dissipates; the normal force does no work)."""
    s0, u0 = equilibrium()
    s0 = s0.copy()
    s0[4] = 1.5  # sliding toward +x

    def rhs(t, z):
        ds, (fx, fy) = slide_dynamics(P, z[:8], u0, +1)
        return np.append(ds, [u0 * z[7], fx * z[4]])

    sol = solve_ivp(rhs, (0, 0.05), np.append(s0, [0.0, 0.0]), t_eval=np.linspace(0, 0.05, 11), **TIGHT)
    assert sol.success
    assert np.all(sol.y[4] > 0)  # still sliding the same way
    np.testing.assert_allclose(sol.y[1], 0.0, atol=1e-12)
    E = np.array([my_energy(P, z[:8]) for z in sol.y.T])
    Wu, Wf = sol.y[8], sol.y[9]
    assert Wf[-1] < -0.1  # friction dissipated energy
    assert np.max(np.abs(E - E[0] - Wu - Wf)) < 1e-8 * energy_scale(P, s0)


# ----------------------------------------------------------------------------------------
# Flight: angular momentum about the COM, ballistic COM, geometric phase
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("s0", FLIGHT_STARTS[:2])
def test_flight_angular_momentum_conserved_under_torque(s0: np.ndarray) -> None:
    sol = solve_ivp(lambda t, s: flight_dynamics(P, s, _torque(t))[0], (0, 2.0), s0,
                    t_eval=np.linspace(0, 2, 41), **TIGHT)
    assert sol.success
    L = np.array([my_L_com(P, s) for s in sol.y.T])
    L_impl = np.array([float(angular_momentum_com(P, s)) for s in sol.y.T])
    np.testing.assert_allclose(L_impl, L, rtol=1e-12, atol=1e-12)
    I_scale = P.total_mass * (P.l1 + P.l2) ** 2 * (1 + np.max(np.abs(sol.y[6:8])))
    assert np.max(np.abs(L - L[0])) < 1e-8 * I_scale
    # whereas angular momentum about the (moving) foot is not conserved: the check can fail
    def L_foot(s):
        rs, vs = points(P, s)
        return sum(m * cross2(r - rs[0], v) for m, r, v in zip((P.m1, P.m2, P.m3), rs, vs))
    Lf = np.array([L_foot(s) for s in sol.y.T])
    assert np.ptp(Lf) > 1e-2


def test_flight_com_is_ballistic() -> None:
    s0 = FLIGHT_STARTS[0]
    ts = np.linspace(0, 1.5, 31)
    sol = solve_ivp(lambda t, s: flight_dynamics(P, s, _torque(t))[0], (0, 1.5), s0, t_eval=ts, **TIGHT)
    assert sol.success
    c0, v0 = my_com(P, s0)
    for t, s in zip(ts, sol.y.T):
        c, v = my_com(P, s)
        np.testing.assert_allclose(c, c0 + v0 * t + np.array([0, -0.5 * P.g * t * t]), atol=1e-8)
        np.testing.assert_allclose(v, v0 + np.array([0, -P.g * t]), atol=1e-8)
    # the foot itself is not ballistic under the torque
    foot_dev = sol.y[1] - (s0[1] + s0[5] * ts - 0.5 * P.g * ts**2)
    assert np.max(np.abs(foot_dev)) > 1e-2


@pytest.mark.parametrize("torque", [25.0, -25.0])
def test_geometric_phase_realised_by_flight_dynamics(torque: float) -> None:
    """With zero angular momentum, one turn of theta2 rotates theta1 by psi_g (sign of the turn)."""
    s0 = np.array([0.0, 5.0, 0.4, 2.0, 0.0, 0.0, 0.0, 0.0])
    turn = math.copysign(2 * math.pi, torque)
    ev = lambda t, s: s[3] - (s0[3] + turn)
    ev.terminal = True
    sol = solve_ivp(lambda t, s: flight_dynamics(P, s, torque)[0], (0, 10.0), s0, events=ev, **TIGHT)
    assert sol.status == 1
    s1 = sol.y_events[0][0]
    assert abs(my_L_com(P, s1)) < 1e-9
    dth1 = s1[2] - s0[2]
    assert dth1 == pytest.approx(math.copysign(1.0, torque) * geometric_phase(P), abs=1e-7)


# ----------------------------------------------------------------------------------------
# Ground forces: stance and slide against the equations of motion M q'' + h = S u + J^T F
# ----------------------------------------------------------------------------------------


def _eom_residual(p, s, qdd, u, F):
    M, h = mass_matrix_and_bias(p, s)
    rhs = np.array([F[0], F[1], 0.0, u])
    return M @ qdd + h - rhs


def test_flight_accelerations_solve_eom() -> None:
    rng = np.random.default_rng(11)
    for _ in range(20):
        s = rng.uniform(-3, 3, 8)
        u = rng.uniform(-50, 50)
        ds, F = flight_dynamics(P, s, u)
        assert F == (0.0, 0.0)
        np.testing.assert_array_equal(ds[:4], s[4:])
        M, h = mass_matrix_and_bias(P, s)
        np.testing.assert_allclose(_eom_residual(P, s, ds[4:], u, (0, 0)), 0, atol=1e-9 * (1 + np.abs(h).max()))


def test_mass_accelerations_are_the_rate_of_the_velocities() -> None:
    """`kinematics.accelerations` against the time derivative of the notes' velocities along the
    motion, d/dt v(q, q') = dv/dq q' + dv/dq' q'' (a central difference in the direction (q', q''))."""
    from twolink.model.kinematics import accelerations

    rng = np.random.default_rng(13)
    states, ddq = rng.uniform(-3, 3, (8, 6)), rng.uniform(-20, 20, (4, 6))
    a = accelerations(P, states, ddq)
    eps = 1e-5
    for j in range(6):
        s, step = states[:, j], np.r_[states[4:, j], ddq[:, j]]
        vp, vm = point_kinematics(P, s + eps * step)[1], point_kinematics(P, s - eps * step)[1]
        for k, part in enumerate((a.foot, a.joint, a.tip)):
            np.testing.assert_allclose(part[:, j], (vp[k] - vm[k]) / (2 * eps), rtol=0, atol=1e-6)
        com = sum(m * (vp[k] - vm[k]) for k, m in enumerate((P.m1, P.m2, P.m3))) / (2 * eps * P.total_mass)
        np.testing.assert_allclose(a.com[:, j], com, rtol=0, atol=1e-6)
    single = accelerations(P, states[:, 0], ddq[:, 0])  # one state: shape (2,) each
    np.testing.assert_allclose(single.tip, a.tip[:, 0], rtol=0, atol=0)


def test_stance_force_pins_the_foot() -> None:
    rng = np.random.default_rng(12)
    for _ in range(20):
        s = np.concatenate([[0.0, 0.0], rng.uniform(-3, 3, 2), [0.0, 0.0], rng.uniform(-4, 4, 2)])
        u = rng.uniform(-80, 80)
        ds, (fx, fy) = stance_dynamics(P, s, u)
        # apply the force to the free equations of motion
        M, h = mass_matrix_and_bias(P, s)
        qdd = np.linalg.solve(M, np.array([fx, fy, 0.0, u]) - h)
        scale = 1 + np.max(np.abs(ds[6:8]))
        assert abs(qdd[0]) < 1e-9 * scale and abs(qdd[1]) < 1e-9 * scale
        np.testing.assert_allclose(qdd[2:], ds[6:8], rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(ds[0:2], 0.0)
        np.testing.assert_array_equal(ds[4:6], 0.0)
    # at rest in the upright equilibrium with its holding torque: F = (0, weight)
    s, u = equilibrium()
    ds, (fx, fy) = stance_dynamics(P, s, u)
    assert fx == pytest.approx(0.0, abs=1e-10) and fy == pytest.approx(P.total_mass * P.g, rel=1e-12)


def test_stance_force_is_total_momentum_rate() -> None:
    """Newton for the whole robot: F = m_t a_com + m_t g e_y (independent of the Lagrangian)."""
    rng = np.random.default_rng(13)
    for _ in range(10):
        s = np.concatenate([[0.0, 0.0], rng.uniform(-3, 3, 2), [0.0, 0.0], rng.uniform(-4, 4, 2)])
        u = rng.uniform(-80, 80)
        ds, F = stance_dynamics(P, s, u)
        eps = 1e-6  # central difference of the COM velocity along the motion
        _, vp = my_com(P, s + eps * ds)
        _, vm = my_com(P, s - eps * ds)
        a_com = (vp - vm) / (2 * eps)
        np.testing.assert_allclose(F, P.total_mass * (a_com + np.array([0, P.g])), rtol=1e-6, atol=1e-5)


@pytest.mark.parametrize("direction", [+1, -1])
def test_slide_friction_and_constraint(direction: int) -> None:
    rng = np.random.default_rng(14 + direction)
    n_positive = 0
    for _ in range(20):
        s = np.concatenate([[rng.uniform(-1, 1), 0.0], rng.uniform(-1.5, 1.5, 1), rng.uniform(0.5, 5.5, 1),
                            [direction * rng.uniform(0.1, 2.0), 0.0], rng.uniform(-2, 2, 2)])
        u = rng.uniform(-40, 40)
        ds, (fx, fy) = slide_dynamics(P, s, u, direction)
        assert ds[5] == 0.0 and ds[1] == 0.0  # y'' = 0, y' = 0
        assert ds[0] == s[4]
        assert fx == pytest.approx(-P.mu_d * fy * direction, rel=1e-14, abs=1e-14)
        if fy > 0:
            n_positive += 1
            assert fx * s[4] < 0  # opposes the slip
        qdd = np.array([ds[4], 0.0, ds[6], ds[7]])
        _, h = mass_matrix_and_bias(P, s)
        np.testing.assert_allclose(_eom_residual(P, s, qdd, u, (fx, fy)), 0, atol=1e-9 * (1 + np.abs(h).max()))
    assert n_positive > 5


# ----------------------------------------------------------------------------------------
# consistent_ground_mode
# ----------------------------------------------------------------------------------------


def test_ground_mode_inside_cone_sticks() -> None:
    s, u = equilibrium()
    assert consistent_ground_mode(P, s, u) == (Mode.STANCE, 0)
    # moderately perturbed torque: force still well inside the cone
    for du in (-10.0, 10.0):
        _, F = stance_dynamics(P, s, u + du)
        assert P.mu_s * F[1] - abs(F[0]) > 0.2 * P.mu_s * F[1]
        assert consistent_ground_mode(P, s, u + du) == (Mode.STANCE, 0)


def test_ground_mode_moving_foot_slides_its_way() -> None:
    s, u = equilibrium()
    for v in (0.3, -0.3):
        sv = s.copy()
        sv[4] = v
        mode, d = consistent_ground_mode(P, sv, u)
        assert mode is Mode.SLIDE and d == (1 if v > 0 else -1)


def test_ground_mode_outside_cone_slides_consistently() -> None:
    s, u_hold = equilibrium()
    for du in (-50.0, -45.0):
        u = u_hold + du
        _, (fx, fy) = stance_dynamics(P, s, u)
        assert fy > 0 and abs(fx) > P.mu_s * fy  # outside the static cone
        mode, d = consistent_ground_mode(P, s, u)
        assert mode is Mode.SLIDE
        assert d == (-1 if fx > 0 else 1)  # the foot moves opposite to the holding force
        ds, (fxs, fys) = slide_dynamics(P, s, u, d)
        assert fys > 0 and d * ds[4] > 0  # consistent: normal force pushes, slip grows along d
        # and the other direction is inconsistent
        ds2, (_, fy2) = slide_dynamics(P, s, u, -d)
        assert not (fy2 > 0 and -d * ds2[4] >= 0)
    # Sticking deferred (the cone-boundary case) at the standing equilibrium: Fx = 0, so neither
    # slide is consistent (friction would drive the foot against its slip) and flight would need
    # the ground to pull; sticking is the only consistent mode.
    assert consistent_ground_mode(P, s, u_hold, allow_stance=False) == (Mode.STANCE, 0)


def test_ground_mode_pulling_foot_flies() -> None:
    s, u_hold = equilibrium()
    u = u_hold - 100.0
    _, (fx, fy) = stance_dynamics(P, s, u)
    assert fy < 0  # the ground would have to pull
    assert consistent_ground_mode(P, s, u) == (Mode.FLIGHT, 0)
    ds, _ = flight_dynamics(P, s, u)
    assert ds[5] > 0  # and the free foot does accelerate upward


@pytest.mark.parametrize("kw", [{}, {"m1": 0.01}, {"m3": 10.0, "l2": 0.3}, {"m2": 1e-3, "l1": 1.0, "l2": 1.0}])
def test_geometric_phase_quadrature_is_the_closed_form_and_scipys_quad(kw):
    """The planner's independent check of psi_g (trapezoidal rule on the periodic integrand, refined
    until converged) against the closed form and against scipy's adaptive quad, on robots whose
    integrand ranges from gentle to sharply peaked ((c2 + c3) / 2 c4 = 1.0003 in the last)."""
    from scipy.integrate import quad

    from twolink.model.dynamics import geometric_phase, geometric_phase_quadrature

    p = RobotParameters(**kw)
    q = geometric_phase_quadrature(p)
    assert q == pytest.approx(geometric_phase(p), abs=1e-13)
    ref = quad(lambda th: (p.c4 * math.cos(th) - p.c3) / (p.c2 + p.c3 - 2 * p.c4 * math.cos(th)),
               0.0, 2 * math.pi, epsabs=1e-13, epsrel=1e-13, limit=500)[0]
    assert q == pytest.approx(ref, abs=1e-11)


def test_geometric_phase_quadrature_warns_when_it_cannot_converge():
    from twolink.model.dynamics import geometric_phase_quadrature

    with pytest.warns(RuntimeWarning, match="did not converge"):
        geometric_phase_quadrature(RobotParameters(m2=1e-6, l1=1.0, l2=1.001), max_nodes=256)  # sharply peaked
