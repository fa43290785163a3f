"""The touchdown impact map, checked against momentum balances written out independently.

At an instantaneous foot impact the only impulse is (Lx, Ly) at the foot (the joint torque is
finite, gravity is finite), so through the impact

* the total linear momentum changes by (Lx, Ly);
* the angular momentum of the whole robot about the contact point is conserved;
* the angular momentum of the tip mass about the joint is conserved (link 2 only receives an
  impulse through the joint).

Together with the contact condition (foot at rest, or dy = 0 with |Lx| = mu_d Ly) these fix the
post-impact velocities, so the tests below also solve them independently.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from twolink.model.impact import impact_map
from helpers import point_kinematics

from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode

P = RobotParameters()


def cross2(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


kin = point_kinematics


def masses(p):
    return (p.m1, p.m2, p.m3)


def ke(p, s) -> float:
    _, vs = kin(p, s)
    return sum(0.5 * m * v @ v for m, v in zip(masses(p), vs))


def momentum(p, s) -> np.ndarray:
    _, vs = kin(p, s)
    return sum(m * v for m, v in zip(masses(p), vs))


def L_about(p, s, point) -> float:
    rs, vs = kin(p, s)
    return sum(m * cross2(r - point, v) for m, r, v in zip(masses(p), rs, vs))


def L_tip_about_joint(p, s) -> float:
    rs, vs = kin(p, s)
    return p.m3 * cross2(rs[2] - rs[1], vs[2])


def random_pre_impact(rng: np.random.Generator, p: RobotParameters = P) -> np.ndarray:
    """Foot at y = 0 moving down; joint and tip above the ground."""
    while True:
        t1 = rng.uniform(-1.3, 1.3)
        t2 = rng.uniform(0.2, 2 * math.pi - 0.2)
        s = np.array([rng.uniform(-1, 1), 0.0, t1, t2,
                      rng.uniform(-2.5, 2.5), -rng.uniform(0.05, 3.0),
                      rng.uniform(-4, 4), rng.uniform(-6, 6)])
        rs, _ = kin(p, s)
        if rs[1][1] > 0.05 and rs[2][1] > 0.05:
            return s


def solve_stick(p, pre):
    """Post rates (w1, w2) with the foot at rest, and the impulse, from the momentum balances."""
    foot = pre[:2].copy()

    def residuals(w):
        post = pre.copy()
        post[4:6] = 0.0
        post[6:8] = w
        return np.array([L_about(p, post, foot) - L_about(p, pre, foot),
                         L_tip_about_joint(p, post) - L_tip_about_joint(p, pre)])

    # the residuals are affine in w: solve exactly from three evaluations
    r0 = residuals(np.zeros(2))
    A = np.column_stack([residuals(np.array([1.0, 0.0])) - r0, residuals(np.array([0.0, 1.0])) - r0])
    w = np.linalg.solve(A, -r0)
    post = pre.copy()
    post[4:6] = 0.0
    post[6:8] = w
    return post, momentum(p, post) - momentum(p, pre)


def solve_slide(p, pre, s):
    """Post (dx, w1, w2) and Ly with dy = 0 and Lx = -mu_d s Ly, from the momentum balances."""
    foot = pre[:2].copy()

    def residuals(z):
        dx, w1, w2, ly = z
        post = pre.copy()
        post[4], post[5], post[6], post[7] = dx, 0.0, w1, w2
        dP = momentum(p, post) - momentum(p, pre)
        return np.array([dP[0] + p.mu_d * s * ly, dP[1] - ly,
                         L_about(p, post, foot) - L_about(p, pre, foot),
                         L_tip_about_joint(p, post) - L_tip_about_joint(p, pre)])

    r0 = residuals(np.zeros(4))
    A = np.column_stack([residuals(e) - r0 for e in np.eye(4)])
    dx, w1, w2, ly = np.linalg.solve(A, -r0)
    post = pre.copy()
    post[4], post[5], post[6], post[7] = dx, 0.0, w1, w2
    return post, np.array([-p.mu_d * s * ly, ly])


N_SAMPLES = 300


@pytest.fixture(scope="module")
def impacts():
    rng = np.random.default_rng(2024)
    out = []
    for _ in range(N_SAMPLES):
        pre = random_pre_impact(rng)
        copy = pre.copy()
        out.append((pre, impact_map(P, pre)))
        np.testing.assert_array_equal(pre, copy)  # the input is not modified
    return out


def test_both_outcomes_occur(impacts) -> None:
    modes = [r.mode for _, r in impacts]
    assert modes.count(Mode.STANCE) > 20 and modes.count(Mode.SLIDE) > 20


def test_positions_unchanged_and_foot_stops_vertically(impacts) -> None:
    for pre, r in impacts:
        np.testing.assert_array_equal(r.state[:4], pre[:4])
        assert r.state[5] == 0.0
        assert r.impulse[1] > 0.0


def test_sticking_impact_stops_the_foot(impacts) -> None:
    for pre, r in impacts:
        if r.mode is Mode.STANCE:
            assert r.direction == 0
            np.testing.assert_array_equal(r.state[4:6], 0.0)


def test_kinetic_energy_never_increases(impacts) -> None:
    for pre, r in impacts:
        assert ke(P, r.state) <= ke(P, pre) * (1 + 1e-12), (pre, r)


def test_impulse_friction_cone(impacts) -> None:
    for pre, r in impacts:
        lx, ly = r.impulse
        if r.mode is Mode.STANCE:
            assert abs(lx) <= P.mu_s * ly * (1 + 1e-12), (pre, r)
        else:
            assert r.direction in (-1, 1)
            assert abs(lx) == pytest.approx(P.mu_d * ly, rel=1e-12)
            post_slip = r.state[4]
            assert post_slip * r.direction > 0  # slides in its reported direction
            assert lx * post_slip < 0  # friction opposes the post-impact slip


def test_momentum_change_equals_impulse(impacts) -> None:
    for pre, r in impacts:
        dP = momentum(P, r.state) - momentum(P, pre)
        np.testing.assert_allclose(dP, r.impulse, rtol=1e-10, atol=1e-10)


def test_angular_momentum_about_contact_conserved(impacts) -> None:
    for pre, r in impacts:
        foot = pre[:2]
        scale = 1.0 + abs(L_about(P, pre, foot))
        assert L_about(P, r.state, foot) == pytest.approx(L_about(P, pre, foot), abs=1e-10 * scale)
        scale3 = 1.0 + abs(L_tip_about_joint(P, pre))
        assert L_tip_about_joint(P, r.state) == pytest.approx(L_tip_about_joint(P, pre), abs=1e-10 * scale3)


def test_matches_independent_impact_solution(impacts) -> None:
    """The impact map agrees with the solution of the momentum balances: it sticks exactly when
    the sticking impulse lies in the static cone, and otherwise slides consistently."""
    for pre, r in impacts:
        post_stick, L_stick = solve_stick(P, pre)
        inside = L_stick[1] >= 0 and abs(L_stick[0]) <= P.mu_s * L_stick[1]
        if inside:
            assert r.mode is Mode.STANCE
            np.testing.assert_allclose(r.state, post_stick, atol=1e-9)
            np.testing.assert_allclose(r.impulse, L_stick, rtol=1e-9, atol=1e-9)
        else:
            assert r.mode is Mode.SLIDE, (pre, L_stick)
            post_slide, L_slide = solve_slide(P, pre, r.direction)
            np.testing.assert_allclose(r.state, post_slide, atol=1e-9)
            np.testing.assert_allclose(r.impulse, L_slide, rtol=1e-9, atol=1e-9)


def test_vertical_drop_of_symmetric_robot_sticks_with_vertical_impulse() -> None:
    """A straight, upright robot falling vertically: Lx = 0, Ly = total momentum, no rotation."""
    pre = np.array([0.0, 0.0, 0.0, math.pi, 0.0, -2.0, 0.0, 0.0])
    r = impact_map(P, pre)
    assert r.mode is Mode.STANCE
    assert r.impulse[0] == pytest.approx(0.0, abs=1e-12)
    assert r.impulse[1] == pytest.approx(2.0 * P.total_mass, rel=1e-12)
    np.testing.assert_allclose(r.state[4:], 0.0, atol=1e-12)


# ----------------------------------------------------------------------------------------
# The slide branch never reverses the slip (why impact_map needs no fallback for it)
# ----------------------------------------------------------------------------------------


def _random_robot(rng: np.random.Generator) -> RobotParameters:
    """Random robot and friction pair (mu_d <= mu_s), light feet included."""
    mu_s = rng.uniform(0.1, 1.2)
    return RobotParameters(m1=rng.uniform(0.05, 4.0), m2=rng.uniform(0.5, 10.0), m3=rng.uniform(0.5, 10.0),
                           l1=rng.uniform(0.2, 1.5), l2=rng.uniform(0.2, 1.5),
                           mu_s=mu_s, mu_d=mu_s * rng.uniform(0.2, 1.0))


def test_sliding_impulse_pushes_and_never_reverses_the_slip_on_random_robots() -> None:
    """impact_map's docstring proves, for mu_d <= mu_s, that the sliding impulse has Ly > 0 and
    leaves the foot slipping along its direction; and that where 1 + k mu_d <= 0 (k = s K10/K00,
    K the foot's effective mass, here from the momentum balances) the impact sticks. Both are
    checked on random robots, including light feet where 1 + k mu_d <= 0 does occur."""
    from helpers import sticking_impulse

    rng = np.random.default_rng(14)
    slides = painleve_geometry = 0
    for _ in range(1500):
        p = _random_robot(rng)
        pre = random_pre_impact(rng, p)
        lam = sticking_impulse(p, pre)
        r = impact_map(p, pre)
        unit = []
        for v in ([1.0, 0.0], [0.0, 1.0]):
            q = pre.copy()
            q[4:6] = v
            unit.append(-sticking_impulse(p, q))
        K = np.column_stack(unit)
        s = -1 if lam[0] > 0 else 1
        if 1.0 + s * K[1, 0] / K[0, 0] * p.mu_d <= 0.0:
            painleve_geometry += 1
            assert r.mode is Mode.STANCE, (p, pre)
            assert abs(lam[0]) <= p.mu_s * lam[1]
        if r.mode is Mode.SLIDE:
            slides += 1
            assert r.direction == s
            assert r.impulse[1] > 0.0
            assert r.state[4] * s > 0.0
            assert r.impulse[0] == pytest.approx(-s * p.mu_d * r.impulse[1], rel=1e-12)
            assert ke(p, r.state) <= ke(p, pre) * (1 + 1e-12)
    assert slides > 300 and painleve_geometry > 20


def test_dynamic_friction_above_static_is_refused() -> None:
    pre = np.array([0.0, 0.0, 0.3, 2.0, 0.5, -1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="mu_d <= mu_s"):
        impact_map(RobotParameters(mu_s=0.3, mu_d=0.5), pre)
