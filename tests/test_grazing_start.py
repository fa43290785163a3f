"""A guard exactly zero where a phase starts: no event there when the guard leaves zero away from its crossing.

solve_ivp's rule (a zero at a step's start counts as a crossing, and its root finder returns the
start) fired the touchdown guard at the very start of a flight that began on the ground, with the
state the previous event left: a touchdown with zero impulse, the same flight again, at the same
instant, until nine mode changes within 1 µs ended the run ``chattering`` (issue 19, item 15: four
points of experiments/hop-map.yaml, one inside the hopping band). `twolink.sim.events` states the
rule both integrators now follow; these cases have the true next event in closed form.

Both cases use the robot as a rigid body under u = 0, where the motion is known exactly:

* at rest in shape (all angle rates zero) gravity alone acts, every mass falls alike, and the robot
  translates: a foot leaving y = 0 at vertical speed v lands at t* = 2 v / g with velocity
  (dx, -v) (the Runge-Kutta method is exact on this quadratic, so the check is to rounding);
* straight (theta2 = pi) and spinning at omega with theta2' = 0, the links stay collinear with no
  joint torque (every mass's centripetal force points along the line), so theta1 = theta10 + omega t
  (angular momentum about the centre of mass, at a constant inertia) and the centre of mass, at
  d = (m2 l1 + m3 (l1 + l2)) / M from the foot, falls freely. With the foot at rest on the ground
  at t = 0, its height is y(t) = d cos theta10 - d omega sin theta10 t - g t^2 / 2 - d cos(theta10 +
  omega t): y(0) = y'(0) = 0 and y''(0) = d omega^2 cos theta10 - g, chosen 0.04 m/s^2 upward: the
  foot leaves the ground tangentially, as after the band point's landing impact (0.038 m/s^2
  there), and lands again at the first positive root t* of y, in about 1.6 ms.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from twolink.control.base import ZeroTorque
from twolink.experiment.build import build
from twolink.experiment.loader import load_spec
from twolink.experiment.metrics import grazing_resolved, simulate_metrics
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode
from twolink.sim.hybrid import SimulationOptions, simulate

P = RobotParameters()
METHODS = ("compiled", "RK45")
#: Distance of the centre of mass from the foot of the straight robot [m].
D = (P.m2 * P.l1 + P.m3 * (P.l1 + P.l2)) / (P.m1 + P.m2 + P.m3)


def _first_touchdown(traj):
    """The first touchdown event and the state just before its impact (the row on its near side)."""
    event = next(e for e in traj.events if e.kind == "touchdown")
    row = int(np.nonzero(traj.t == event.t)[0][0])
    assert traj.mode[row] is Mode.FLIGHT
    return event, traj.state[row]


@pytest.mark.parametrize("method", METHODS)
def test_a_foot_leaving_the_ground_at_speed_v_lands_at_2v_over_g(method):
    """The rigid robot thrown up from the ground at (dx, v): touchdown at t* = 2 v / g, not at t = 0.

    The run starts in flight with the foot at y = 0 (`hybrid._initial_mode`: ground level, moving
    up), so the touchdown guard is exactly zero at the phase start and the first step (longer than
    t* = 0.2 ms) ends with it below zero. solve_ivp's rule put the touchdown at t = 0 and applied the
    impact map to a foot moving *up* (an impulse that pulls the foot down).
    """
    v, dx = 1e-3, 0.2
    start = np.array([0.0, 0.0, 0.3, math.pi, dx, v, 0.0, 0.0])
    traj = simulate(P, ZeroTorque(), start, SimulationOptions(t_final=0.01, method=method))
    assert traj.events[0].mode_after is Mode.FLIGHT
    event, pre = _first_touchdown(traj)
    t_star = 2.0 * v / P.g
    assert event.t == pytest.approx(t_star, rel=1e-12)
    expected = np.array([dx * t_star, 0.0, 0.3, math.pi, dx, -v, 0.0, 0.0])
    np.testing.assert_allclose(pre, expected, rtol=0, atol=1e-12)
    assert event.detail["grazing"] == "touchdown"
    assert event.detail["impulse"][1] > 0.0  # the ground pushes: the foot arrived moving down
    assert grazing_resolved(traj) == 1


def _spinning_start(upward_acceleration: float, theta10: float = 1.0) -> tuple[np.ndarray, float]:
    """The straight robot with its foot at rest on the ground, spinning at the omega that gives the
    foot ``upward_acceleration`` [m/s^2] in flight: (state, omega)."""
    omega = math.sqrt((P.g + upward_acceleration) / (D * math.cos(theta10)))
    return np.array([0.0, 0.0, theta10, math.pi, 0.0, 0.0, omega, 0.0]), omega


def _spinning_foot(t: float, theta10: float, omega: float) -> np.ndarray:
    """Closed form of the straight spinning robot's state at t (foot at rest at the origin at t = 0)."""
    th = theta10 + omega * t
    x = -D * math.sin(theta10) - D * omega * math.cos(theta10) * t + D * math.sin(th)
    y = D * math.cos(theta10) - D * omega * math.sin(theta10) * t - 0.5 * P.g * t * t - D * math.cos(th)
    dx = -D * omega * math.cos(theta10) + D * omega * math.cos(th)
    dy = -D * omega * math.sin(theta10) - P.g * t + D * omega * math.sin(th)
    return np.array([x, y, th, math.pi, dx, dy, omega, 0.0])


@pytest.mark.parametrize("method", METHODS)
def test_a_tangential_take_off_lands_at_the_closed_form_root_instead_of_chattering(method):
    """The foot at rest on the ground with a small upward acceleration in flight (no contact force
    can hold it: the contact mode is flight) flies for t* ~ 1.6 ms and lands at the first root of
    the closed-form height, with the closed-form state.

    The first step (longer than t*) ends with the foot below the ground; solve_ivp's rule took the
    guard's zero at the start as the touchdown, with zero impulse, chose flight again, and repeated
    it at t = 0 until the run ended ``chattering``.
    """
    theta10 = 1.0
    start, omega = _spinning_start(0.04, theta10)
    t_star = brentq(lambda t: _spinning_foot(t, theta10, omega)[1], 1e-4, 5e-3, xtol=1e-18, rtol=1e-15)
    assert all(_spinning_foot(t, theta10, omega)[1] > 0.0 for t in np.linspace(1e-5, t_star - 1e-6, 200))
    traj = simulate(P, ZeroTorque(), start, SimulationOptions(t_final=1.5 * t_star, method=method))
    assert traj.outcome != "chattering", traj.message
    assert traj.events[0].mode_after is Mode.FLIGHT
    event, pre = _first_touchdown(traj)
    # the landing speed is only 3.2e-5 m/s: 1e-9 s is a height error of 3e-14 m
    assert abs(_spinning_foot(t_star, theta10, omega)[5]) == pytest.approx(3.2e-5, rel=0.01)
    assert event.t == pytest.approx(t_star, abs=1e-9)
    expected = _spinning_foot(event.t, theta10, omega)  # the closed form where the simulator landed
    assert abs(expected[1]) < 1e-13
    np.testing.assert_allclose(pre, expected, rtol=0, atol=1e-11)
    assert event.detail["grazing"] == "touchdown"
    assert grazing_resolved(traj) == 1


class _TimedGuard(ZeroTorque):
    """u = 0 with one terminal guard of its own, g(t) = (t - t0)^k (tau - (t - t0)) (or its negative),
    in both forms: a Python `Guard` and a compiled law whose guard value (out[4]) is the same."""

    def __init__(self, t0: float, tau: float, power: int, sign: float):
        object.__setattr__(self, "lp", np.array([t0, tau, float(power), sign]))

    def value(self, t: float) -> float:
        t0, tau, power, sign = self.lp
        s = t - t0
        return sign * s ** power * (tau - s)

    def guards(self, mode):
        from twolink.sim.events import GUARD_LAW, Guard

        return [Guard("timed", lambda t, state: self.value(t), -1.0, code=GUARD_LAW)]

    def compiled_law(self, mode):
        return _timed_law(), self.lp


_LAW = []


def _timed_law():
    """The compiled law of `_TimedGuard` (numba, built once per test session)."""
    if not _LAW:
        import numba

        from twolink.sim.controller import law_signature

        @numba.njit(law_signature())
        def law(pa, lp, t, state, out):
            for i in range(4):
                out[i] = np.nan
            s = t - lp[0]
            out[4] = lp[3] * s ** lp[2] * (lp[1] - s)
            out[5] = 0.0
            return 0.0

        _LAW.append(law)
    return _LAW[0]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("power", [1, 2])
def test_a_guard_zero_at_the_start_that_leaves_away_fires_where_it_returns(method, power):
    """g(t) = t^k (tau - t), k = 1 or 2 (leaving zero at first or second order, like the foot
    thrown up or at rest with an upward acceleration), from the start of a phase: the event is at
    tau (inside the first step, which ends with g < 0), not at the start."""
    tau = 1e-4
    start = np.array([0.0, 1.0, 0.3, 2.0, 0.0, 0.0, 0.0, 0.0])  # high in the air: no contact event
    traj = simulate(P, _TimedGuard(0.0, tau, power, 1.0), start, SimulationOptions(t_final=0.01, method=method))
    assert traj.outcome == "timed"
    end = traj.events[-1]
    assert end.kind == "timed" and end.t == pytest.approx(tau, rel=1e-12)
    assert end.detail["grazing"] == "timed" and grazing_resolved(traj) == 1


@pytest.mark.parametrize("method", METHODS)
def test_a_guard_zero_at_the_start_that_leaves_toward_its_crossing_fires_at_the_start(method):
    """g(t) = -t (1000 s - t): zero at the start and falling at once (like the foot at rest accelerating
    into the ground): the event stays at the start, as in solve_ivp, so nothing crosses unseen."""
    start = np.array([0.0, 1.0, 0.3, 2.0, 0.0, 0.0, 0.0, 0.0])
    traj = simulate(P, _TimedGuard(0.0, 1e3, 1, -1.0), start, SimulationOptions(t_final=0.01, method=method))
    assert traj.outcome == "timed" and traj.events[-1].t == 0.0
    assert "grazing" not in traj.events[-1].detail and grazing_resolved(traj) == 0


HOP_MAP = Path(__file__).resolve().parent.parent / "experiments" / "hop-map.yaml"


@pytest.mark.parametrize("amplitude, phase, guard", [(0.52, 3.125, "touchdown"), (0.585, 2.325, "slip_stop")])
def test_chattering_points_of_the_hop_map_band_now_hop(amplitude, phase, guard):
    """Two of hop-map's four ``chattering`` points, run as the map runs a point (its reproduce
    command's overrides), now hop like their neighbours in the band.

    (0.52, 3.125): the landing impact leaves the foot at rest with a small upward acceleration
    (flight: no ground force can hold it); it flies ~22 µs and lands again, sliding. (0.585, 2.325):
    a slide toward -x starts from rest at a cone exit and lifts off 0.16 ms later, before its slip
    velocity returns to zero.
    """
    spec = load_spec(HOP_MAP, ["kind=simulate", "grid=null", "expect=[]",
                               f"controller.orbit.amplitude={amplitude}", f"controller.orbit.phase={phase}"])
    setup = build(spec)
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    metrics, outcome = simulate_metrics(spec, setup, traj)
    assert traj.outcome == "completed", traj.message
    assert outcome == "hopped"
    assert metrics["grazing_resolved"] == 1
    (marked,) = [i for i, e in enumerate(traj.events) if "grazing" in e.detail]
    assert traj.events[marked].detail["grazing"] == guard
    assert 0.0 < traj.events[marked].t - traj.events[marked - 1].t < 2e-4


def test_the_report_events_table_says_what_a_grazing_start_was():
    """The events table names the guard whose zero at the phase start was no event."""
    from twolink.outputs.report import _event_details

    text = _event_details({"direction": 1, "grazing": "touchdown"})
    assert text.startswith("slides +x, grazing start: the touchdown guard was zero where the phase began")


@pytest.mark.parametrize("t_old, h", [(0.0, 1e-3), (1.0, 1e-6), (4e4, 1e-9), (1e5, 1e-9)])
def test_the_start_probe_lies_inside_the_first_half_of_the_step(t_old: float, h: float) -> None:
    """A step shorter than the probe interval (a late time and a tiny step) is probed at its middle,
    not beyond its end, where the dense output would be extrapolated and the bracket reversed."""
    from twolink.sim.events import start_probe_time

    t = t_old + h
    tp = start_probe_time(t_old, t)
    assert t_old < tp <= t_old + 0.5 * (t - t_old)
