"""End-to-end checks of the hybrid simulator `twolink.sim.hybrid.simulate`."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from twolink.control.base import ConstantTorque, ZeroTorque
from twolink.model.contact import consistent_ground_mode, flight_dynamics, slide_dynamics, stance_dynamics
from twolink.model.impact import impact_map
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode, make_state
from twolink.sim.hybrid import SimulationOptions, simulate

P = RobotParameters()
PHI = math.pi - 0.5
WEIGHT = P.total_mass * P.g


def heights(p: RobotParameters, s: np.ndarray) -> tuple[float, float, float]:
    """Foot, joint, tip heights (model-notes convention, written out independently)."""
    yj = s[1] + p.l1 * math.cos(s[2])
    return s[1], yj, yj - p.l2 * math.cos(s[2] + s[3])


def energy(p: RobotParameters, s: np.ndarray) -> float:
    x, y, t1, t2, dx, dy, w1, w2 = s
    vf = np.array([dx, dy])
    vj = vf + p.l1 * w1 * np.array([-math.cos(t1), -math.sin(t1)])
    vt = vj + p.l2 * (w1 + w2) * np.array([math.cos(t1 + t2), math.sin(t1 + t2)])
    _, yj, yt = heights(p, s)
    ke = 0.5 * (p.m1 * vf @ vf + p.m2 * vj @ vj + p.m3 * vt @ vt)
    return ke + p.g * (p.m1 * y + p.m2 * yj + p.m3 * yt)


def equilibrium() -> tuple[np.ndarray, float]:
    f = lambda t: (P.m2 + P.m3) * P.l1 * math.sin(t) + P.m3 * P.l2 * math.sin(t - PHI)
    th1 = brentq(f, -1.5, 1.5)
    th2 = PHI - 2 * th1
    return make_state(theta1=th1, theta2=th2), P.m3 * P.g * P.l2 * math.sin(th1 + th2)


# ----------------------------------------------------------------------------------------
# Drop tests
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "h, theta1, theta2",
    [(0.3, 0.0, math.pi), (0.05, 0.2, 2.5), (1.0, -0.4, 3.6), (0.7, 0.3, 1.2)],
)
def test_drop_touches_down_at_free_fall_time(h: float, theta1: float, theta2: float) -> None:
    s0 = make_state(y=h, theta1=theta1, theta2=theta2)
    _, yj, yt = heights(P, s0)
    assert yj > h and yt > h  # the foot is the lowest point, so it lands first
    t_td = math.sqrt(2 * h / P.g)
    traj = simulate(P, ZeroTorque(), s0, SimulationOptions(t_final=t_td + 0.01))
    kinds = [e.kind for e in traj.events]
    assert kinds[0] == "start" and kinds[1] == "touchdown"
    start, td = traj.events[0], traj.events[1]
    assert start.mode_after is Mode.FLIGHT and start.mode_before is None
    assert td.mode_before is Mode.FLIGHT
    assert abs(td.t - t_td) < 1e-9
    # the post-impact state is the impact map of the free-fall state at touchdown
    pre = s0.copy()
    pre[1], pre[5] = 0.0, -P.g * t_td
    res = impact_map(P, pre)
    np.testing.assert_allclose(td.state, res.state, atol=1e-7)
    np.testing.assert_allclose(td.detail["impulse"], res.impulse, rtol=1e-7, atol=1e-7)
    # after the impact the mode is the consistent one: stance/slide, or flight when the
    # post-impact rotation needs a pulling ground (then the free foot accelerates upward)
    mode, _ = consistent_ground_mode(P, res.state, 0.0)
    assert td.mode_after is mode
    if mode is Mode.FLIGHT:
        _, (_, fy) = stance_dynamics(P, res.state, 0.0)
        assert fy < 0 and flight_dynamics(P, res.state, 0.0)[0][5] > 0
    # the rigid body fell without rotating
    pre_row = [i for i, t in enumerate(traj.t) if t == td.t][0]
    np.testing.assert_allclose(traj.state[pre_row, 2:4], s0[2:4], atol=1e-12)


def test_symmetric_vertical_drop_sticks() -> None:
    s0 = make_state(y=0.3, theta1=0.0, theta2=math.pi)
    traj = simulate(P, ZeroTorque(), s0, SimulationOptions(t_final=0.3))
    td = traj.events[1]
    assert td.kind == "touchdown" and td.mode_after is Mode.STANCE
    assert td.detail["impulse"][0] == pytest.approx(0.0, abs=1e-9)
    assert td.detail["impulse"][1] == pytest.approx(P.total_mass * P.g * td.t, rel=1e-9)
    np.testing.assert_allclose(td.state[4:], 0.0, atol=1e-9)
    assert traj.outcome == "completed"


def test_joint_hitting_ground_ends_with_fell() -> None:
    # link 1 points down from the foot: the joint is the lowest mass
    s0 = make_state(y=0.6, theta1=2.5, theta2=math.pi - 2.5)
    _, yj, yt = heights(P, s0)
    assert 0 < yj < 0.6 < yt
    traj = simulate(P, ZeroTorque(), s0, SimulationOptions(t_final=1.0))
    assert traj.outcome == "fell"
    last = traj.events[-1]
    assert last.kind == "fell" and last.detail.get("mass") == "joint" and last.mode_after is None
    assert last.t == pytest.approx(math.sqrt(2 * yj / P.g), abs=1e-8)
    assert heights(P, last.state)[1] == pytest.approx(0.0, abs=1e-9)
    assert traj.t[-1] == pytest.approx(last.t) and traj.t[-1] < 1.0


def test_start_below_ground_is_fell() -> None:
    s0 = make_state(y=0.0, theta1=2.5, theta2=math.pi - 2.5)
    traj = simulate(P, ZeroTorque(), s0, SimulationOptions(t_final=1.0))
    assert traj.outcome == "fell"


# ----------------------------------------------------------------------------------------
# Trajectory bookkeeping on an eventful run
# ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def eventful():
    """Stance under a constant torque: cone exit, slide, lift-off, flight, touchdowns."""
    s0, u_hold = equilibrium()
    u = u_hold + 10.0
    traj = simulate(P, ConstantTorque(u), s0, SimulationOptions(t_final=1.5))
    return traj, u


def test_trajectory_shapes_and_times(eventful) -> None:
    traj, u = eventful
    n = len(traj)
    assert n > 100
    assert traj.t.shape == (n,) and traj.state.shape == (n, 8) and traj.u.shape == (n,)
    assert traj.force.shape == (n, 2) and traj.reference.shape == (n, 4) and len(traj.mode) == n
    assert np.all(np.diff(traj.t) >= 0.0)
    assert traj.t[0] == 0.0 and traj.t[-1] == pytest.approx(1.5)
    assert np.all(np.isfinite(traj.state))
    np.testing.assert_array_equal(traj.u, u)
    assert np.all(np.isnan(traj.reference))  # ConstantTorque has no reference
    # regular output grid (200 Hz by default) is present
    grid = np.arange(0.0, 1.5 + 1e-12, 1 / 200.0)
    for tg in grid[::25]:
        assert np.min(np.abs(traj.t - tg)) < 1e-12


def test_event_kinds_and_modes(eventful) -> None:
    traj, _ = eventful
    kinds = [e.kind for e in traj.events]
    assert kinds[0] == "start" and traj.events[0].mode_after is Mode.STANCE
    for needed in ("cone_exit", "liftoff", "touchdown"):
        assert needed in kinds
    for a, b in zip(traj.events[1:-1], traj.events[2:]):
        assert a.mode_after is b.mode_before  # events chain mode to mode
    assert traj.outcome == "completed"


def test_two_rows_at_each_event(eventful) -> None:
    traj, u = eventful
    for ev in traj.events[1:]:
        rows = np.flatnonzero(traj.t == ev.t)
        assert rows.size >= 2, ev.kind
        before, after = rows[0], rows[-1]
        assert traj.mode[before] is ev.mode_before
        assert traj.mode[after] is ev.mode_after
        np.testing.assert_array_equal(traj.state[after], ev.state)
        s_pre = traj.state[before]
        if ev.kind == "touchdown":
            assert abs(s_pre[1]) < 1e-9 and s_pre[5] < 0.0  # reached the ground moving down
            np.testing.assert_array_equal(ev.state[:4], np.r_[s_pre[0], 0.0, s_pre[2:4]])
        elif ev.kind == "liftoff":
            assert abs(traj.force[before, 1]) < 1e-6 * WEIGHT  # normal force fell to zero
        elif ev.kind == "slip_stop":
            assert abs(s_pre[4]) < 1e-9


def test_forces_respect_each_mode(eventful) -> None:
    traj, _ = eventful
    fx, fy = traj.force[:, 0], traj.force[:, 1]
    for i, m in enumerate(traj.mode):
        s = traj.state[i]
        if m is Mode.FLIGHT:
            assert fx[i] == 0.0 and fy[i] == 0.0
        elif m is Mode.STANCE:
            assert s[1] == 0.0 and s[4] == 0.0 and s[5] == 0.0
            assert P.mu_s * fy[i] - abs(fx[i]) > -1e-6 * WEIGHT
        else:
            assert s[1] == 0.0 and s[5] == 0.0
            assert fy[i] > -1e-6 * WEIGHT
            assert fx[i] * s[4] <= 1e-9 * WEIGHT  # friction opposes the slip
            assert abs(fx[i]) == pytest.approx(P.mu_d * abs(fy[i]), rel=1e-9, abs=1e-9)


def test_cone_exit_on_the_cone_boundary(eventful) -> None:
    traj, u = eventful
    exits = [e for e in traj.events if e.kind == "cone_exit"]
    assert exits
    for ev in exits:
        assert ev.mode_before is Mode.STANCE and ev.t > 0.0
        _, (fx, fy) = stance_dynamics(P, ev.state, u)
        assert abs(P.mu_s * fy - abs(fx)) < 1e-6 * WEIGHT
        assert fy > 0
        assert ev.mode_after is Mode.SLIDE
        d = ev.detail["direction"]
        assert d == (-1 if fx > 0 else 1)  # the foot slides away from the holding force
        ds, (_, fys) = slide_dynamics(P, ev.state, u, d)
        assert fys > 0 and d * ds[4] > 0
        # just before the exit the stance force was strictly inside the cone
        rows = np.flatnonzero((traj.t < ev.t) & (traj.t > ev.t - 0.05))
        assert np.all(P.mu_s * traj.force[rows, 1] - np.abs(traj.force[rows, 0]) > 0)


@pytest.mark.parametrize("du", [-30.0, 40.0])
def test_cone_exit_other_torques(du: float) -> None:
    s0, u_hold = equilibrium()
    u = u_hold + du
    traj = simulate(P, ConstantTorque(u), s0, SimulationOptions(t_final=1.0))
    ev = next(e for e in traj.events if e.kind == "cone_exit")
    _, (fx, fy) = stance_dynamics(P, ev.state, u)
    assert abs(P.mu_s * fy - abs(fx)) < 1e-6 * WEIGHT
    # the run stayed in stance until then
    assert all(m is Mode.STANCE for m, t in zip(traj.mode, traj.t) if t < ev.t)


# ----------------------------------------------------------------------------------------
# Energy over a passive flight segment
# ----------------------------------------------------------------------------------------


def test_passive_flight_segment_conserves_energy() -> None:
    s0 = make_state(y=0.8, theta1=0.3, theta2=2.4, dx=0.5, dy=1.5, dtheta1=2.0, dtheta2=-4.0)
    opts = SimulationOptions(t_final=3.0, rtol=1e-11, atol=1e-12, method="DOP853")
    traj = simulate(P, ZeroTorque(), s0, opts)
    assert traj.events[1].kind in ("touchdown", "fell")
    t_end = traj.events[1].t
    # flight rows up to and including the pre-event row (the row after it is post-impact)
    rows = [i for i, (t, m) in enumerate(zip(traj.t, traj.mode)) if m is Mode.FLIGHT and t < t_end]
    rows.append(int(np.flatnonzero(traj.t == t_end)[0]))
    assert len(rows) > 20 and traj.mode[rows[-1]] is Mode.FLIGHT
    E = np.array([energy(P, traj.state[i]) for i in rows])
    assert np.max(np.abs(E - E[0])) < 1e-8 * abs(E[0])
    assert np.ptp(traj.state[rows, 3]) > 0.5  # the joint really moved


# ----------------------------------------------------------------------------------------
# Chatter guard
# ----------------------------------------------------------------------------------------


class _PullPush:
    """A mode-dependent torque with no consistent contact mode.

    On the ground it demands a torque whose pinned normal force is negative (the foot must
    lift), in flight the opposite torque accelerates the foot back into the ground: every
    touchdown is followed immediately by lift-off. A real robot would chatter.
    """

    def __init__(self, u_hold: float, du: float) -> None:
        self.u_hold, self.du, self.calls = u_hold, du, 0

    def __call__(self, t: float, state: np.ndarray, mode: Mode) -> float:
        self.calls += 1
        return self.u_hold - self.du if mode is not Mode.FLIGHT else self.u_hold + self.du


@pytest.mark.timeout(20)  # simulate must return: a failing chatter guard hangs instead
def test_chatter_guard_ends_run() -> None:
    s0, u_hold = equilibrium()
    ctrl = _PullPush(u_hold, 100.0)
    # preconditions that make this a genuine chatter case
    _, (_, fy_ground) = stance_dynamics(P, s0, u_hold - 100.0)
    assert fy_ground < 0
    for d in (1, -1):
        _, (_, fy_slide) = slide_dynamics(P, s0, u_hold - 100.0, d)
        assert fy_slide <= 0

    opts = SimulationOptions(t_final=0.5)
    traj = simulate(P, ctrl, s0, opts)
    assert traj.outcome == "chattering", traj.message
    assert ctrl.calls < 1000  # work, not wall time: 91 torque evaluations when the guard works
    switches = traj.events[1:]
    assert len(switches) == opts.chatter_count + 1
    assert switches[-1].t - switches[0].t <= opts.chatter_window
    assert traj.t[-1] < opts.t_final


# ----------------------------------------------------------------------------------------
# Slip stop and an initial impact
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("v0", [0.5, -0.5])
def test_slip_stop_time_and_sticking(v0: float) -> None:
    """A foot sliding at the upright equilibrium stops when an independent integration of the
    slide dynamics says so, and then sticks (the holding force is inside the cone)."""
    from scipy.integrate import solve_ivp

    s0, u = equilibrium()
    s0[4] = v0
    d = 1 if v0 > 0 else -1
    stop = lambda t, s: s[4]
    stop.terminal = True
    ref = solve_ivp(lambda t, s: slide_dynamics(P, s, u, d)[0], (0, 1.0), s0, events=stop,
                    method="DOP853", rtol=1e-11, atol=1e-12)
    t_stop = ref.t_events[0][0]
    traj = simulate(P, ConstantTorque(u), s0, SimulationOptions(t_final=t_stop + 0.01))
    assert traj.events[0].mode_after is Mode.SLIDE and traj.events[0].detail.get("direction") == d
    ev = traj.events[1]
    assert ev.kind == "slip_stop" and ev.mode_before is Mode.SLIDE
    assert ev.t == pytest.approx(t_stop, abs=1e-7)
    assert ev.state[4] == 0.0
    np.testing.assert_allclose(ev.state[:4], ref.y_events[0][0][:4], atol=1e-7)
    _, (fx, fy) = stance_dynamics(P, ev.state, u)
    assert fy > 0 and abs(fx) < P.mu_s * fy  # the holding force is inside the static cone...
    assert ev.mode_after is Mode.STANCE  # ...so the foot sticks
    # the slip never reversed during the slide
    slide_rows = [i for i, m in enumerate(traj.mode) if m is Mode.SLIDE]
    assert np.all(d * traj.state[slide_rows, 4] >= -1e-12)


def test_start_on_ground_moving_down_goes_through_impact() -> None:
    s0, u = equilibrium()
    s0[5] = -1.0
    traj = simulate(P, ConstantTorque(u), s0, SimulationOptions(t_final=0.05))
    td = next(e for e in traj.events if e.kind == "touchdown")
    assert td.t == 0.0 and td.mode_before is Mode.FLIGHT
    res = impact_map(P, s0)
    np.testing.assert_array_equal(td.state, res.state)
    assert td.mode_after is res.mode
    np.testing.assert_allclose(td.detail["impulse"], res.impulse)
    np.testing.assert_array_equal(traj.state[0], res.state)  # the run starts post-impact


def test_start_on_the_ground_moving_down_keeps_the_event_chain():
    """A run starting with the foot at ground level moving down goes start -> touchdown."""
    import numpy as np

    from twolink.control.base import ZeroTorque
    from twolink.model.parameters import RobotParameters
    from twolink.model.state import Mode, make_state
    from twolink.sim.hybrid import SimulationOptions, simulate

    p = RobotParameters()
    tr = simulate(p, ZeroTorque(), make_state(y=0.0, theta1=0.81, theta2=1.02, dy=-1.0),
                  SimulationOptions(t_final=0.05))
    start, touchdown = tr.events[0], tr.events[1]
    assert (start.kind, start.mode_after) == ("start", Mode.FLIGHT)
    assert (touchdown.kind, touchdown.mode_before) == ("touchdown", Mode.FLIGHT)
    assert start.state[5] == -1.0 and touchdown.state[5] == 0.0
    for a, b in zip(tr.events[1:], tr.events[2:]):
        if b.mode_before is not None and a.mode_after is not None:
            assert b.mode_before is a.mode_after
    import pytest
    with pytest.raises(ValueError, match="below the ground"):
        simulate(p, ZeroTorque(), make_state(y=-0.01, theta1=0.81, theta2=1.02), SimulationOptions(t_final=0.1))
    assert np.isfinite(tr.state).all()
