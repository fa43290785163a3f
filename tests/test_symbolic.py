"""Independent symbolic checks of the robot model against a sympy Lagrangian derivation.

Everything here is derived from scratch from the positions of the three point masses
(coordinates of ``shared/notes/model.md``):

    foot  = (x, y)
    joint = foot  + l1 (-sin th1, cos th1)
    tip   = joint + l2 ( sin(th1 + th2), -cos(th1 + th2))

and compared with the closed-form numpy implementation in ``twolink.model``.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import quad

from twolink.model.dynamics import (
    angular_momentum_com,
    eq5_rates,
    flight_inertia,
    geometric_phase,
    mass_matrix_and_bias,
)
from twolink.model.contact import stance_dynamics
from twolink.model.parameters import RobotParameters

PAPER = RobotParameters()
PHI = math.pi - 0.5


# ----------------------------------------------------------------------------------------
# The derivation
# ----------------------------------------------------------------------------------------


class Derivation:
    """Lagrangian of the three point masses, derived symbolically once."""

    def __init__(self) -> None:
        m1, m2, m3, l1, l2, g = sp.symbols("m1 m2 m3 l1 l2 g", positive=True)
        x, y, t1, t2 = sp.symbols("x y theta1 theta2", real=True)
        dx, dy, dt1, dt2 = sp.symbols("dx dy dtheta1 dtheta2", real=True)
        ddq = sp.symbols("ddx ddy ddtheta1 ddtheta2", real=True)
        self.params = (m1, m2, m3, l1, l2, g)
        self.q = sp.Matrix([x, y, t1, t2])
        self.dq = sp.Matrix([dx, dy, dt1, dt2])
        self.ddq = sp.Matrix(ddq)

        foot = sp.Matrix([x, y])
        joint = foot + l1 * sp.Matrix([-sp.sin(t1), sp.cos(t1)])
        tip = joint + l2 * sp.Matrix([sp.sin(t1 + t2), -sp.cos(t1 + t2)])
        self.points = (foot, joint, tip)
        self.masses = (m1, m2, m3)
        mt = m1 + m2 + m3
        self.com = (m1 * foot + m2 * joint + m3 * tip) / mt

        def vel(r: sp.Matrix) -> sp.Matrix:
            return r.jacobian(self.q) * self.dq

        self.vel = vel
        T = sum((m * vel(r).dot(vel(r)) for m, r in zip(self.masses, self.points)), sp.S(0)) / 2
        V = g * (m1 * foot[1] + m2 * joint[1] + m3 * tip[1])
        self.T, self.V = sp.expand(T), V
        L = T - V

        # Mass matrix from the kinetic energy, bias from Lagrange's equations:
        # d/dt dL/ddq - dL/dq = M ddq + h.
        dLddq = sp.Matrix([sp.diff(L, v) for v in self.dq])
        ddt = dLddq.jacobian(self.q) * self.dq + dLddq.jacobian(self.dq) * self.ddq
        lagrange = ddt - sp.Matrix([sp.diff(L, v) for v in self.q])
        # Lagrange's expression is affine in the accelerations: M is its Jacobian in ddq,
        # h its value at ddq = 0.
        self.M = lagrange.jacobian(self.ddq).applyfunc(sp.trigsimp)
        self.h = lagrange.subs({a: 0 for a in ddq}).applyfunc(sp.expand)
        assert all(not e.has(*ddq) for e in self.M)

        args = (*self.params, *self.q, *self.dq)
        self.M_fn = sp.lambdify(args, self.M, "numpy")
        self.h_fn = sp.lambdify(args, self.h, "numpy")

        # Angular momentum about the centre of mass (counter-clockwise positive).
        vcom = vel(self.com)
        Lc = sp.S(0)
        for m, r in zip(self.masses, self.points):
            rr, vv = r - self.com, vel(r) - vcom
            Lc += m * (rr[0] * vv[1] - rr[1] * vv[0])
        self.L_com = sp.simplify(sp.expand(Lc))
        self.L_com_fn = sp.lambdify(args, self.L_com, "numpy")

    def numeric(self, p: RobotParameters, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        args = (p.m1, p.m2, p.m3, p.l1, p.l2, p.g, *state)
        return np.array(self.M_fn(*args), dtype=float), np.array(self.h_fn(*args), dtype=float).ravel()


@functools.lru_cache(maxsize=1)
def derivation() -> Derivation:
    return Derivation()


def random_params(rng: np.random.Generator) -> RobotParameters:
    m1, m2, m3 = rng.uniform(0.5, 10.0, 3)
    l1, l2 = rng.uniform(0.2, 1.5, 2)
    return RobotParameters(m1=m1, m2=m2, m3=m3, l1=l1, l2=l2, g=rng.uniform(1.0, 20.0))


def random_state(rng: np.random.Generator) -> np.ndarray:
    return np.concatenate(
        [rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi, 1), rng.uniform(0, 2 * math.pi, 1),
         rng.uniform(-5, 5, 4)]
    )


# ----------------------------------------------------------------------------------------
# Mass matrix, bias and the generalized force of the joint torque
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["paper", "random"])
def test_mass_matrix_and_bias_match_lagrangian(which: str) -> None:
    d = derivation()
    rng = np.random.default_rng(1 if which == "paper" else 2)
    for _ in range(20):
        p = PAPER if which == "paper" else random_params(rng)
        s = random_state(rng)
        M_ref, h_ref = d.numeric(p, s)
        M, h = mass_matrix_and_bias(p, s)
        scale_M = max(1.0, np.abs(M_ref).max())
        scale_h = max(1.0, np.abs(h_ref).max())
        np.testing.assert_allclose(M, M.T, atol=1e-12 * scale_M)
        np.testing.assert_allclose(M, M_ref, rtol=0, atol=1e-10 * scale_M)
        np.testing.assert_allclose(h, h_ref, rtol=0, atol=1e-10 * scale_h)


def test_bias_splits_into_gravity_and_velocity_terms() -> None:
    """With zero rates the bias is the gradient of the potential energy only."""
    d = derivation()
    rng = np.random.default_rng(3)
    grad_V = sp.lambdify((*d.params, *d.q), sp.Matrix([sp.diff(d.V, v) for v in d.q]), "numpy")
    for _ in range(10):
        s = random_state(rng)
        s[4:] = 0.0
        _, h = mass_matrix_and_bias(PAPER, s)
        gv = np.array(grad_V(PAPER.m1, PAPER.m2, PAPER.m3, PAPER.l1, PAPER.l2, PAPER.g, *s[:4]), float).ravel()
        np.testing.assert_allclose(h, gv, atol=1e-10)
        # translation rows: total weight on y, nothing on x
        assert abs(h[0]) < 1e-12 and h[1] == pytest.approx(PAPER.total_mass * PAPER.g, rel=1e-14)


def test_torque_generalized_force_is_S_u() -> None:
    """The joint torque (a couple +u on link 2, -u on link 1) has generalized force (0, 0, 0, u).

    Derived two ways: (a) the relative angular velocity of link 2 with respect to link 1 is
    dtheta2, so the torque's power is u dtheta2; (b) the couples written as pairs of point
    forces mapped through the point Jacobians.
    """
    d = derivation()
    m1, m2, m3, l1, l2, g = d.params
    u = sp.Symbol("u", real=True)
    foot, joint, tip = d.points
    e1 = (joint - foot) / l1  # unit vector along link 1
    e2 = (tip - joint) / l2  # unit vector along link 2

    def omega(r: sp.Matrix) -> sp.Expr:
        v = d.vel(r)
        return sp.simplify((r[0] * v[1] - r[1] * v[0]) / (r[0] ** 2 + r[1] ** 2))

    w1, w2 = omega(joint - foot), omega(tip - joint)
    assert sp.simplify(w1 - d.dq[2]) == 0  # link 1 turns at dtheta1
    assert sp.simplify(w2 - w1 - d.dq[3]) == 0  # power u (w2 - w1) = u dtheta2

    def perp(e: sp.Matrix) -> sp.Matrix:
        return sp.Matrix([-e[1], e[0]])  # rotated +90 deg

    # couple +u on link 2: force (u/l2) perp(e2) at the tip, opposite at the joint;
    # couple -u on link 1: force -(u/l1) perp(e1) at the joint, opposite at the foot.
    forces = [
        (tip, u / l2 * perp(e2)),
        (joint, -u / l2 * perp(e2)),
        (joint, -u / l1 * perp(e1)),
        (foot, u / l1 * perp(e1)),
    ]
    Q = sp.zeros(4, 1)
    for r, f in forces:
        Q += r.jacobian(d.q).T * f
    Q = Q.applyfunc(sp.simplify)
    assert list(Q) == [0, 0, 0, u]


# ----------------------------------------------------------------------------------------
# Eqs. 3 and 4: the pinned model on the constraint 2 theta1 + theta2 = phi
# ----------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def pinned():
    d = derivation()
    m1, m2, m3, l1, l2, g = d.params
    x, y, t1, t2 = d.q
    dx, dy, dt1, dt2 = d.dq
    phi = sp.Symbol("phi", real=True)
    pin = {x: 0, y: 0, dx: 0, dy: 0}
    L = (d.T - d.V).subs(pin)
    p1 = sp.diff(L, dt1)  # momentum conjugate to theta1 in the pinned (Acrobot) model
    dp1 = sp.diff(L, t1)  # Lagrange: d p1/dt = dL/dtheta1 (the torque acts on theta2 only)
    on = {t2: phi - 2 * t1, dt2: -2 * dt1}
    return d, phi, L, p1, dp1, on


def test_eq3_momentum_on_constraint() -> None:
    d, phi, L, p1, dp1, on = pinned()
    m1, m2, m3, l1, l2, g = d.params
    dt1 = d.dq[2]
    eq3 = ((m2 + m3) * l1**2 - m3 * l2**2) * dt1
    assert sp.simplify(p1.subs(on) - eq3) == 0
    # matches the implementation's constant
    inertia = ((m2 + m3) * l1**2 - m3 * l2**2).subs({m2: PAPER.m2, m3: PAPER.m3, l1: PAPER.l1, l2: PAPER.l2})
    assert float(inertia) == pytest.approx(PAPER.zero_dynamics_inertia, rel=1e-14)
    assert PAPER.zero_dynamics_inertia < 0.0  # negative for the paper's values (notes)


def test_eq4_corrected_sign() -> None:
    d, phi, L, p1, dp1, on = pinned()
    m1, m2, m3, l1, l2, g = d.params
    t1 = d.q[2]
    corrected = (m2 + m3) * g * l1 * sp.sin(t1) + m3 * g * l2 * sp.sin(t1 - phi)
    printed = (m2 + m3) * g * l1 * sp.sin(t1) - m3 * g * l2 * sp.sin(t1 - phi)
    assert sp.simplify(sp.expand_trig(dp1.subs(on) - corrected)) == 0
    # the printed sign is really different (not an equivalent form)
    diff = (dp1.subs(on) - printed).subs(
        {m2: 7, m3: 7, l1: 0.5, l2: 0.75, g: 9.8, phi: PHI, t1: 0.3}
    )
    assert abs(float(diff)) > 1.0


@functools.lru_cache(maxsize=1)
def _dp1_dt_function():
    """Numeric d/dt of the pinned p_theta1 given the state and the angular accelerations."""
    d, phi, L, p1, dp1, on = pinned()
    t1, t2 = d.q[2], d.q[3]
    dt1, dt2 = d.dq[2], d.dq[3]
    a1, a2 = d.ddq[2], d.ddq[3]
    expr = (sp.diff(p1, t1) * dt1 + sp.diff(p1, t2) * dt2
            + sp.diff(p1, dt1) * a1 + sp.diff(p1, dt2) * a2)
    return sp.lambdify((*d.params, t1, t2, dt1, dt2, a1, a2), expr, "numpy")


def _dp1_dt_numeric(p: RobotParameters, s: np.ndarray, acc: tuple[float, float]) -> float:
    f = _dp1_dt_function()
    return float(f(p.m1, p.m2, p.m3, p.l1, p.l2, p.g, s[2], s[3], s[6], s[7], acc[0], acc[1]))


def test_eq4_against_stance_dynamics() -> None:
    """stance_dynamics reproduces the corrected Eq. 4 on the constraint, for any torque."""
    p = PAPER
    rng = np.random.default_rng(4)
    for _ in range(20):
        th1 = rng.uniform(-1.0, 1.0)
        w1 = rng.uniform(-3, 3)
        s = np.array([0.0, 0.0, th1, PHI - 2 * th1, 0.0, 0.0, w1, -2 * w1])
        u = rng.uniform(-50, 50)
        ds, _ = stance_dynamics(p, s, u)
        lhs = _dp1_dt_numeric(p, s, (ds[6], ds[7]))
        rhs = (p.m2 + p.m3) * p.g * p.l1 * math.sin(th1) + p.m3 * p.g * p.l2 * math.sin(th1 - PHI)
        assert lhs == pytest.approx(rhs, abs=1e-9 * p.total_mass * p.g)


def test_eq4_equilibrium_com_above_foot_and_holding_torque() -> None:
    """At the root of the corrected Eq. 4 the COM is above the foot; holding it is static."""
    from scipy.optimize import brentq

    p = PAPER
    f = lambda t: (p.m2 + p.m3) * p.l1 * math.sin(t) + p.m3 * p.l2 * math.sin(t - PHI)
    th1e = brentq(f, -1.5, 1.5)
    th2e = PHI - 2 * th1e
    d = derivation()
    com = sp.lambdify((*d.params, *d.q), d.com, "numpy")(p.m1, p.m2, p.m3, p.l1, p.l2, p.g, 0, 0, th1e, th2e)
    com = np.asarray(com, float).ravel()
    assert abs(com[0]) < 1e-12
    assert com[1] > 0
    # tip and joint above the ground
    tip_y = p.l1 * math.cos(th1e) - p.l2 * math.cos(th1e + th2e)
    assert tip_y > 0
    # holding torque from statics: u = dV/dtheta2 = m3 g l2 sin(theta1 + theta2)
    u_hold = p.m3 * p.g * p.l2 * math.sin(th1e + th2e)
    s = np.array([0, 0, th1e, th2e, 0, 0, 0, 0.0])
    ds, (fx, fy) = stance_dynamics(p, s, u_hold)
    np.testing.assert_allclose(ds, 0.0, atol=1e-10)
    assert fx == pytest.approx(0.0, abs=1e-10)
    assert fy == pytest.approx(p.total_mass * p.g, rel=1e-12)


# ----------------------------------------------------------------------------------------
# Flight: angular momentum about the COM, Eq. 5, inertia, geometric phase
# ----------------------------------------------------------------------------------------


def test_angular_momentum_com_matches_symbolic() -> None:
    d = derivation()
    rng = np.random.default_rng(5)
    for _ in range(20):
        p = random_params(rng)
        s = random_state(rng)
        ref = float(d.L_com_fn(p.m1, p.m2, p.m3, p.l1, p.l2, p.g, *s))
        assert float(angular_momentum_com(p, s)) == pytest.approx(ref, rel=1e-12, abs=1e-12)
    # vectorised form (8, N)
    S = np.stack([random_state(rng) for _ in range(5)], axis=1)
    L = angular_momentum_com(PAPER, S)
    for k in range(5):
        assert L[k] == pytest.approx(float(angular_momentum_com(PAPER, S[:, k])), rel=1e-14)


def test_eq5_derivation_symbolic() -> None:
    """In COM coordinates the momentum conjugate to theta1 is the angular momentum about the
    COM, the translation decouples, and solving it for dtheta1 gives Eq. 5 with c1..c4."""
    d = derivation()
    m1, m2, m3, l1, l2, g = d.params
    x, y, t1, t2 = d.q
    dx, dy, dt1, dt2 = d.dq
    c1 = m1 + m2 + m3
    c2 = m1 * (m2 + m3) * l1**2
    c3 = m3 * (m1 + m2) * l2**2
    c4 = m1 * m3 * l1 * l2
    # Eq. 5 solved for p: p = ((c2 + c3 - 2 c4 cos th2) dth1 - (c4 cos th2 - c3) dth2) / c1
    eq5_p = ((c2 + c3 - 2 * c4 * sp.cos(t2)) * dt1 - (c4 * sp.cos(t2) - c3) * dt2) / c1
    assert sp.simplify(d.L_com - eq5_p) == 0

    # change to COM coordinates (xc, yc, th1, th2): foot = com - offset(th1, th2)
    xc, yc, dxc, dyc = sp.symbols("xc yc dxc dyc", real=True)
    off = d.com - d.points[0]  # depends on angles only
    foot_sub = {x: xc - off[0], y: yc - off[1]}
    qc = sp.Matrix([xc, yc, t1, t2])
    dqc = sp.Matrix([dxc, dyc, dt1, dt2])
    T = sp.S(0)
    for m, r in zip(d.masses, d.points):
        rc = r.subs(foot_sub)
        v = rc.jacobian(qc) * dqc
        T += m * v.dot(v) / 2
    T = sp.expand(T)
    assert sp.simplify(sp.diff(T, dxc, dt1)) == 0 and sp.simplify(sp.diff(T, dyc, dt2)) == 0
    assert sp.simplify(sp.diff(T, dt1) - eq5_p) == 0
    assert sp.simplify(sp.diff(T, dt1, dt1) - (c2 + c3 - 2 * c4 * sp.cos(t2)) / c1) == 0


def test_eq5_identity_at_random_states() -> None:
    rng = np.random.default_rng(6)
    for k in range(20):
        p = PAPER if k < 10 else random_params(rng)
        s = random_state(rng)
        L = float(angular_momentum_com(p, s))
        assert float(eq5_rates(p, L, s[3], s[7])) == pytest.approx(s[6], rel=1e-11, abs=1e-11)
    # a wrong momentum gives a different rate (the identity is not vacuous)
    s = random_state(rng)
    L = float(angular_momentum_com(PAPER, s))
    assert abs(float(eq5_rates(PAPER, L + 1.0, s[3], s[7])) - s[6]) > 1e-3


def test_flight_inertia_is_inertia_about_com() -> None:
    d = derivation()
    pos = sp.lambdify((*d.params, *d.q), [*d.points, d.com], "numpy")
    rng = np.random.default_rng(7)
    for k in range(20):
        p = PAPER if k < 10 else random_params(rng)
        th1, th2 = rng.uniform(-math.pi, math.pi, 2)
        pts = [np.asarray(a, float).ravel() for a in pos(p.m1, p.m2, p.m3, p.l1, p.l2, p.g, 0.3, -0.2, th1, th2)]
        com = pts[3]
        I = sum(m * float((r - com) @ (r - com)) for m, r in zip((p.m1, p.m2, p.m3), pts[:3]))
        assert float(flight_inertia(p, th2)) == pytest.approx(I, rel=1e-12)
    # rigid rotation: L_com = I * dtheta1 when dtheta2 = 0
    s = np.array([0.1, 0.4, 0.3, 2.0, 1.0, -2.0, 1.7, 0.0])
    assert float(angular_momentum_com(PAPER, s)) == pytest.approx(float(flight_inertia(PAPER, 2.0)) * 1.7, rel=1e-12)


@pytest.mark.parametrize("seed", [None, 8, 9, 10])
def test_geometric_phase_closed_form_equals_quadrature(seed) -> None:
    p = PAPER if seed is None else random_params(np.random.default_rng(seed))
    c2, c3, c4 = p.c2, p.c3, p.c4
    integrand = lambda th: (c4 * math.cos(th) - c3) / (c2 + c3 - 2 * c4 * math.cos(th))
    val, err = quad(integrand, 0.0, 2 * math.pi, epsabs=1e-13, epsrel=1e-13, limit=200)
    assert geometric_phase(p) == pytest.approx(val, abs=1e-10)
    # and the phase over one turn is the same starting anywhere
    val2, _ = quad(integrand, 1.234, 1.234 + 2 * math.pi, epsabs=1e-13, epsrel=1e-13, limit=200)
    assert val2 == pytest.approx(val, abs=1e-10)


def test_geometric_phase_paper_value_is_nontrivial() -> None:
    psi = geometric_phase(PAPER)
    # neither 0 nor a multiple of 2 pi: one turn of the leg really reorients the body
    assert -2 * math.pi < psi < 0
    assert abs(psi) > 0.1
