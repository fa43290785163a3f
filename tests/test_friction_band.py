"""Stick or slip between mu_d and mu_s, at every place the simulator decides it.

Coulomb friction: a foot at rest sticks while the force that pins it satisfies |Fx| <= mu_s Fy;
dynamic friction mu_d (< mu_s) acts only once it slides. A force ratio |Fx| / Fy in the band
(mu_d, mu_s) therefore sticks, just above mu_s slides away from the pinning force. The same rule
holds for the impulse of a sticking impact. A decision written with mu_d instead of mu_s (or with
the wrong sign of the slip) is caught here, on several robots and friction pairs, at each
decision point: the start of a run, a slip that stops, and a touchdown (the impact itself, and
the ground mode chosen with the controller's torque after it).

The ratio is set exactly by the torque (the pinning force is affine in u) or, for impacts, by the
foot velocity (the sticking impulse is linear in it; its map is found from the momentum balances
of `helpers.sticking_impulse`, not from the model's mass matrix).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import point_kinematics, sticking_impulse
from twolink.control.base import ConstantTorque
from twolink.control.zero_dynamics import equilibrium
from twolink.model.contact import consistent_ground_mode, flight_dynamics, stance_dynamics
from twolink.model.impact import impact_map
from twolink.model.kinematics import heights
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode
from twolink.sim.hybrid import SimulationOptions, simulate

ROBOTS = {
    "paper": RobotParameters(),
    "light-foot": RobotParameters(m1=1.2, m2=6.0, m3=4.5, l1=0.4, l2=0.85, mu_s=0.6, mu_d=0.45),
    "heavy-tip": RobotParameters(m1=1.5, m2=5.0, m3=8.0, l1=0.45, l2=0.8, mu_s=0.6, mu_d=0.42),
    "heavy-joint": RobotParameters(m1=3.0, m2=9.0, m3=5.0, l1=0.5, l2=0.95, mu_s=0.4, mu_d=0.25),
    "narrow-band": RobotParameters(m1=1.0, m2=4.0, m3=6.0, l1=0.6, l2=0.9, mu_s=0.3, mu_d=0.28),
    "wide-band": RobotParameters(m1=0.8, m2=6.0, m3=6.5, l1=0.5, l2=0.7, mu_s=0.9, mu_d=0.3),
}
PHI = math.pi - 0.5


SPINS = ((0.6, 1.3, 1.5, -2.0), (-0.3, 3.6, -0.8, 2.5), (0.3, 2.2, 0.5, 1.0), (0.9, 0.9, -1.0, 0.5),
         (0.2, 3.0, 0.0, 0.0), (-0.5, 4.2, 1.0, -1.0))


def standing_equilibrium(p: RobotParameters):
    """The equilibrium (Eq. 4) of the first phi in pi - (0.5, 0.3, 0.8, 1.1) whose joint and tip stand."""
    for phi in (PHI, math.pi - 0.3, math.pi - 0.8, math.pi - 1.1):
        eq = equilibrium(p, phi)
        if min(heights(p, eq.state())[1:]) > 0.05:
            return eq
    raise AssertionError("no standing equilibrium")


def configurations(p: RobotParameters) -> list[np.ndarray]:
    """States at ground level, foot at rest, joint and tip above the ground: a standing
    equilibrium and configurations with and without spin."""
    out = [standing_equilibrium(p).state()]
    out += [np.array([0.0, 0.0, th1, th2, 0.0, 0.0, w1, w2]) for th1, th2, w1, w2 in SPINS]
    return [s for s in out if min(heights(p, s)[1:]) > 0.05]


def torque_for_ratio(p: RobotParameters, s: np.ndarray, ratio: float) -> float | None:
    """Torque u [N m] with pinning force Fx = ratio * Fy at ``s`` (F is affine in u).

    None when that force would need Fy <= 0 (no torque reaches the ratio with the ground pushing).
    """
    f0 = np.array(stance_dynamics(p, s, 0.0)[1])
    f1 = np.array(stance_dynamics(p, s, 1.0)[1]) - f0
    u = (ratio * f0[1] - f0[0]) / (f1[0] - ratio * f1[1])
    fx, fy = stance_dynamics(p, s, u)[1]
    if fy <= 1e-3 * p.total_mass * p.g:
        return None
    assert fx == pytest.approx(ratio * fy, rel=1e-9, abs=1e-9 * fy)
    return u


def band_cases(p: RobotParameters, rel: float, limit: int = 99) -> list[tuple[np.ndarray, float, list]]:
    """(state, sign, [(ratio, sticks, u)]) for configurations where every ratio of the band is
    reachable; at least one per sign of Fx, at most ``limit`` per sign."""
    out = []
    for sign in (1.0, -1.0):
        found = 0
        for s in configurations(p):
            torques = [torque_for_ratio(p, s, sign * r) for r, _ in band_ratios(p, rel)]
            if None in torques or found >= limit:
                continue
            if flight_dynamics(p, s, torques[-1])[0][5] >= 0.0:
                continue  # the free foot would lift: above mu_s it may fly instead of sliding
            out.append((s, sign, [(r, st, u) for (r, st), u in zip(band_ratios(p, rel), torques)]))
            found += 1
        assert found, f"no configuration reaches the whole band with sign {sign}"
    return out


def band_ratios(p: RobotParameters, rel: float) -> list[tuple[float, bool]]:
    """(|Fx| / Fy, sticks?): just above mu_d, the middle of the band, just below and above mu_s."""
    lo, hi = p.mu_d, p.mu_s
    return [
        (lo + 0.05 * (hi - lo), True),
        (0.5 * (lo + hi), True),
        (hi * (1.0 - rel), True),
        (hi * (1.0 + rel), False),
    ]


@pytest.mark.parametrize("name", ROBOTS)
def test_ground_mode_band_at_rest(name):
    """consistent_ground_mode: |Fx|/Fy up to mu_s sticks, above it slides against the force."""
    p = ROBOTS[name]
    assert p.mu_d < p.mu_s
    for s, sign, cases in band_cases(p, 1e-6):
        for ratio, sticks, u in cases:
            mode, direction = consistent_ground_mode(p, s, u)
            if sticks:
                assert (mode, direction) == (Mode.STANCE, 0), (name, ratio)
            else:  # the foot moves opposite to the force that would have held it
                assert (mode, direction) == (Mode.SLIDE, -int(sign)), (name, ratio)


@pytest.mark.parametrize("name", ROBOTS)
def test_equal_coefficients_have_no_band(name):
    """With mu_d = mu_s the band is empty: just below the cone sticks, just above slides."""
    base = ROBOTS[name]
    p = RobotParameters(**{**base.as_dict(), "mu_d": base.mu_s})
    checked = 0
    for s in configurations(p):
        for sign in (1.0, -1.0):
            u_in = torque_for_ratio(p, s, sign * p.mu_s * (1 - 1e-6))
            u_out = torque_for_ratio(p, s, sign * p.mu_s * (1 + 1e-6))
            if u_in is None or u_out is None or flight_dynamics(p, s, u_out)[0][5] >= 0.0:
                continue
            assert consistent_ground_mode(p, s, u_in) == (Mode.STANCE, 0)
            assert consistent_ground_mode(p, s, u_out) == (Mode.SLIDE, -int(sign))
            checked += 1
    assert checked >= 4


@pytest.mark.parametrize("name", ROBOTS)
def test_standing_at_rest_in_equilibrium_sticks_even_when_sticking_is_deferred(name):
    """A robot standing in equilibrium (Fx = 0, Fy = weight) is in stance, whatever the flag.

    With ``allow_stance=False`` (the cone-boundary case) a slide is preferred, but at the
    equilibrium neither slide is consistent (friction would accelerate the foot against its
    slip) and flight would need the ground to pull: sticking is the only consistent mode. The
    same holds for any force ratio below mu_d: dynamic friction alone would hold the foot.
    """
    p = ROBOTS[name]
    s = standing_equilibrium(p).state()
    u_hold = torque_for_ratio(p, s, 0.0)
    fx, fy = stance_dynamics(p, s, u_hold)[1]
    assert fx == pytest.approx(0.0, abs=1e-9) and fy == pytest.approx(p.total_mass * p.g, rel=1e-12)
    for allow in (True, False):
        assert consistent_ground_mode(p, s, u_hold, allow_stance=allow) == (Mode.STANCE, 0)
    checked = 0
    for s in configurations(p):
        for sign in (1.0, -1.0):
            u = torque_for_ratio(p, s, sign * 0.5 * p.mu_d)
            if u is not None:
                assert consistent_ground_mode(p, s, u, allow_stance=False) == (Mode.STANCE, 0)
                checked += 1
    assert checked >= 4


@pytest.mark.parametrize("name", ROBOTS)
def test_simulation_starts_in_the_mode_of_the_band(name):
    """The initial mode of a run from rest on the ground follows the same band."""
    p = ROBOTS[name]
    for s, sign, cases in band_cases(p, 1e-6, limit=1):
        for ratio, sticks, u in cases:
            tr = simulate(p, ConstantTorque(u), s, SimulationOptions(t_final=1e-3))
            start = tr.events[0]
            if sticks:
                assert start.mode_after is Mode.STANCE, (name, ratio)
            else:
                assert start.mode_after is Mode.SLIDE and start.detail["direction"] == -int(sign), (name, ratio)
            assert tr.mode[0] is start.mode_after


class RatioOnTheGround:
    """Torque ``u_before`` until the foot is at rest on the ground, then the torque that makes the
    pinning force ratio Fx / Fy equal ``ratio`` (evaluated at each state, in every mode).

    The simulator consults the controller with mode STANCE and a foot at rest (dx == 0) exactly
    where it decides stick or slip: after a slip stops and after a sticking touchdown.
    """

    def __init__(self, p: RobotParameters, ratio: float, u_before: float):
        self.p, self.ratio, self.u_before, self.latched = p, ratio, u_before, False

    def __call__(self, t, state, mode):
        if mode is Mode.STANCE and state[4] == 0.0 and state[1] == 0.0:
            self.latched = True
        if not self.latched:
            return self.u_before
        u = torque_for_ratio(self.p, state, self.ratio)
        assert u is not None, "the ratio is not reachable here"
        return u


@pytest.mark.parametrize("name", ROBOTS)
def test_mode_after_slip_stop_follows_the_band(name):
    """A foot sliding to a stop sticks below mu_s and slides on (or back) above it."""
    p = ROBOTS[name]
    for s, sign, cases in band_cases(p, 1e-4, limit=1):
        u_free = torque_for_ratio(p, s, 0.0)  # while sliding, only friction acts along the ground
        for v0 in (0.02, -0.02):
            s0 = s.copy()
            s0[4] = v0
            for ratio, sticks, _ in cases:
                ctrl = RatioOnTheGround(p, sign * ratio, u_free)
                tr = simulate(p, ctrl, s0, SimulationOptions(t_final=0.03))
                assert tr.events[0].mode_after is Mode.SLIDE
                stop = tr.events[1]
                assert stop.kind == "slip_stop" and stop.state[4] == 0.0
                fx, fy = stance_dynamics(p, stop.state, ctrl(stop.t, stop.state, Mode.STANCE))[1]
                assert fx / fy == pytest.approx(sign * ratio, rel=1e-9)
                if sticks:
                    assert stop.mode_after is Mode.STANCE, (name, v0, ratio)
                else:
                    assert stop.mode_after is Mode.SLIDE and stop.detail["direction"] == -int(sign)


def foot_velocity_for_impulse_ratio(p: RobotParameters, s: np.ndarray, ratio: float) -> np.ndarray | None:
    """Foot velocity (dx, dy) whose sticking impulse has Lx / Ly = ratio and Ly = 1 N s.

    The sticking impulse is linear in the foot velocity, Lambda = -K v; K's columns come from
    the momentum balances (`sticking_impulse`) at unit velocities. None if that needs dy >= 0.
    """
    def impulse(v):
        pre = s.copy()
        pre[4:6] = v
        return sticking_impulse(p, pre)

    K = -np.column_stack([impulse([1.0, 0.0]), impulse([0.0, 1.0])])
    v = -np.linalg.solve(K, np.array([ratio, 1.0]))
    return v if v[1] < 0.0 else None


@pytest.mark.parametrize("name", ROBOTS)
def test_impact_sticks_inside_the_static_cone_of_impulses(name):
    """The impact map sticks when the sticking impulse ratio is up to mu_s, else slides."""
    p = ROBOTS[name]
    checked = 0
    for s in configurations(p):
        for sign in (1.0, -1.0):
            for ratio, sticks in band_ratios(p, 1e-6):
                v = foot_velocity_for_impulse_ratio(p, s, sign * ratio)
                if v is None:
                    continue
                pre = s.copy()
                pre[4:6] = v
                lam = sticking_impulse(p, pre)
                assert lam[0] / lam[1] == pytest.approx(sign * ratio, rel=1e-9)
                res = impact_map(p, pre)
                if sticks:
                    assert res.mode is Mode.STANCE and res.direction == 0, (name, ratio)
                    np.testing.assert_allclose(res.impulse, lam, rtol=1e-9, atol=1e-12)
                else:  # slides away from the sticking impulse, dynamic friction against the slip
                    assert res.mode is Mode.SLIDE and res.direction == -int(sign), (name, ratio)
                    assert res.impulse[0] == pytest.approx(sign * p.mu_d * res.impulse[1], rel=1e-12)
                    assert res.state[4] * res.direction > 0
                checked += 1
    assert checked >= 16


def rigid_drop_cases(p: RobotParameters) -> list[np.ndarray]:
    """Configurations without spin (a robot dropped with zero torque falls without rotating)."""
    return [s for s in configurations(p) if not s[6:8].any()]


@pytest.mark.parametrize("name", ROBOTS)
def test_touchdown_impact_in_the_simulator_follows_the_band(name):
    """A rigid drop reaches the ground with a chosen foot velocity; the touchdown sticks for an
    impulse ratio in the band and slides above mu_s. A run that starts on the ground moving down
    goes through the same impact."""
    p = ROBOTS[name]
    h = 1e-3  # [m] drop height
    checked = 0
    for s in rigid_drop_cases(p):
        for sign in (1.0, -1.0):
            for ratio, sticks in band_ratios(p, 1e-4):
                v = foot_velocity_for_impulse_ratio(p, s, sign * ratio)
                if v is None:
                    continue
                v = v / abs(v[1])  # 1 m/s down at contact
                for start_on_ground in (False, True):
                    s0 = s.copy()
                    if start_on_ground:
                        s0[4:6] = v
                    else:
                        s0[1], s0[4], s0[5] = h, v[0], -math.sqrt(v[1] ** 2 - 2 * p.g * h)
                    tr = simulate(p, ConstantTorque(0.0), s0, SimulationOptions(t_final=2e-3, rtol=1e-11, atol=1e-12))
                    td = next(e for e in tr.events if e.kind == "touchdown")
                    t_contact = 0.0 if start_on_ground else (s0[5] + 1.0) / p.g
                    assert td.t == pytest.approx(t_contact, abs=1e-9)
                    lx, ly = td.detail["impulse"]
                    if sticks:
                        assert lx / ly == pytest.approx(sign * ratio, rel=1e-6), (name, ratio)
                        np.testing.assert_array_equal(td.state[4:6], 0.0)
                    else:
                        assert lx / ly == pytest.approx(sign * p.mu_d, rel=1e-9), (name, ratio)
                        assert td.state[4] * sign < 0  # slides away from the sticking impulse
                    checked += 1
    assert checked >= 8


@pytest.mark.parametrize("name", ROBOTS)
def test_ground_mode_after_a_sticking_touchdown_follows_the_band(name):
    """After a touchdown that stops the foot, the controller's torque decides stick or slip by mu_s."""
    p = ROBOTS[name]
    h = 1e-3
    checked = 0
    for s in rigid_drop_cases(p):
        s = s.copy()
        s[1], s[5] = h, -math.sqrt(2 * p.g * h + 0.25)  # straight down at 0.5 m/s on contact
        pre = s.copy()
        pre[1], pre[5] = 0.0, -0.5
        lam = sticking_impulse(p, pre)
        if not (lam[1] > 0 and abs(lam[0]) < p.mu_d * lam[1]):
            continue  # this drop would not stick
        post = impact_map(p, pre).state
        for sign in (1.0, -1.0):
            torques = [torque_for_ratio(p, post, sign * r) for r, _ in band_ratios(p, 1e-4)]
            if None in torques or flight_dynamics(p, post, torques[-1])[0][5] >= 0.0:
                continue
            for ratio, sticks in band_ratios(p, 1e-4):
                ctrl = RatioOnTheGround(p, sign * ratio, 0.0)
                tr = simulate(p, ctrl, s, SimulationOptions(t_final=5e-3))
                td = next(e for e in tr.events if e.kind == "touchdown")
                np.testing.assert_array_equal(td.state[4:6], 0.0)  # the impact stopped the foot
                fx, fy = stance_dynamics(p, td.state, ctrl(td.t, td.state, Mode.STANCE))[1]
                assert fx / fy == pytest.approx(sign * ratio, rel=1e-9)  # the torque sets the ratio
                if sticks:
                    assert td.mode_after is Mode.STANCE, (name, ratio)
                else:
                    assert td.mode_after is Mode.SLIDE and td.detail["direction"] == -int(sign), (name, ratio)
                row = np.flatnonzero(tr.t == td.t)[-1]
                assert tr.mode[row] is td.mode_after
                checked += 1
    assert checked >= 4


def slide_torque_for_normal_force(p: RobotParameters, s: np.ndarray, direction: int, fy: float) -> float:
    """Torque u [N m] whose slide dynamics in ``direction`` need normal force ``fy`` (affine in u)."""
    from twolink.model.contact import slide_dynamics

    f0 = slide_dynamics(p, s, 0.0, direction)[1][1]
    f1 = slide_dynamics(p, s, 1.0, direction)[1][1] - f0
    return (fy - f0) / f1


@pytest.mark.parametrize("name", ROBOTS)
def test_moving_foot_slides_while_the_ground_pushes_and_flies_when_it_would_pull(name):
    """A foot moving along the ground slides its way if that needs Fy > 0, else it leaves the ground;
    a speed below slip_tol counts as rest (then the pinning force decides)."""
    p = ROBOTS[name]
    W = p.total_mass * p.g
    for s in configurations(p):
        for v in (0.3, -0.3, 2e-9, -2e-9):
            sv = s.copy()
            sv[4] = v
            d = 1 if v > 0 else -1
            for fy, expected in ((1e-6 * W, (Mode.SLIDE, d)), (-1e-6 * W, (Mode.FLIGHT, 0))):
                u = slide_torque_for_normal_force(p, sv, d, fy)
                assert consistent_ground_mode(p, sv, u) == expected, (name, v, fy)
        # at rest within slip_tol the stance decision applies: a ratio in the band sticks
        for s_, sign, cases in band_cases(p, 1e-6, limit=1):
            ratio, sticks, u = cases[1]
            for v in (5e-10, -5e-10):
                sv = s_.copy()
                sv[4] = v
                assert consistent_ground_mode(p, sv, u) == (Mode.STANCE, 0)


@pytest.mark.parametrize("name", ROBOTS)
def test_foot_at_rest_that_the_ground_would_have_to_pull_flies(name):
    """At rest with a pinning force Fy < 0 and no slide that the ground could push, the foot leaves
    the ground, and the free foot does accelerate upward (the flight is consistent)."""
    from twolink.model.contact import slide_dynamics

    p = ROBOTS[name]
    W = p.total_mass * p.g
    checked = 0
    for s in configurations(p):
        f0 = np.array(stance_dynamics(p, s, 0.0)[1])
        f1 = np.array(stance_dynamics(p, s, 1.0)[1]) - f0
        u = (-0.01 * W - f0[1]) / f1[1]  # pinning normal force -1 % of the weight
        assert stance_dynamics(p, s, u)[1][1] == pytest.approx(-0.01 * W)
        if any(slide_dynamics(p, s, u, d)[1][1] > 0 for d in (1, -1)):
            continue
        assert consistent_ground_mode(p, s, u) == (Mode.FLIGHT, 0)
        assert flight_dynamics(p, s, u)[0][5] > 0.0
        checked += 1
    assert checked >= 2
