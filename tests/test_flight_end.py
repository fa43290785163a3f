"""The end of a planned flight: the switch from the plan's polynomial to its extension is a law change.

theta2_d(s) is the plan's polynomial on [0, 1] and continues after the planned landing (s = 1) with
the end value and rate and zero acceleration. theta2_d''(1) is not 0, so the computed torque jumps
there; the planned landing is also where the robot lands (the real touchdown ~1e-10 s later). As a
branch on s inside the torque law, the jump sat inside the integrator's last steps (repeated step
rejections) and rounding of t picked the branch for stages at s = 1 differently in the compiled
and the reference path. Now the hop controller schedules the switch (``next_law_change``), so the
integrator ends its interval exactly there and neither side of it sees the other's law.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate
from numpy.polynomial import Polynomial

from twolink.control.leg_motion import TrackedPolynomial
from twolink.model.contact import flight_joint_response
from twolink.experiment.build import build
from twolink.experiment.kinds.sweep import sweep_points
from twolink.experiment.loader import load_spec
from twolink.model.state import Mode
from twolink.sim.compiled import LAW_OUT_SIZE
from twolink.sim.hybrid import simulate

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"
#: Point 7 of hop-amplitudes: its tracker's torque ramps to about -390 N m before the planned landing.
POINT = 7


@pytest.fixture(scope="module")
def point7():
    path = EXPERIMENTS / "hop-amplitudes.yaml"
    return sweep_points(load_spec(path), str(path))[POINT]


def _run(spec, method: str, counting: dict | None = None):
    """(setup, trajectory); with ``counting``, the flight torque calls (times) and accepted RK45 steps (end times)."""
    setup = build(spec)
    ctl = setup.controller
    if counting is not None:
        base = type(ctl)
        calls, steps = counting.setdefault("calls", []), counting.setdefault("steps", [])

        class Counted(base):  # every right-hand-side evaluation asks the controller for one torque
            def __call__(self, t, state, mode):
                if mode is Mode.FLIGHT:
                    calls.append(t)
                return base.__call__(self, t, state, mode)

        ctl.__class__ = Counted
    traj = simulate(setup.params, ctl, setup.initial_state, replace(setup.options, method=method))
    return setup, traj


def test_the_last_steps_before_touchdown_are_not_rejected_at_the_plan_end(point7, monkeypatch):
    """From the last output sample before the touchdown to the touchdown the reference RK45 took 20 steps
    with 254 evaluations (12.7 per step: rejections as the step closed in on the torque jump); a
    Dormand-Prince step costs 6 evaluations when it is accepted at once."""
    counting: dict = {}

    class CountedRK45(scipy.integrate.RK45):
        def _step_impl(self):
            ok, message = super()._step_impl()
            if ok:
                counting["steps"].append(self.t)
            return ok, message

    monkeypatch.setattr(scipy.integrate, "RK45", CountedRK45)
    counting["steps"] = []
    setup, traj = _run(point7, "RK45", counting)
    touchdown = next(e.t for e in traj.events if e.kind == "touchdown")
    plan = setup.controller.plans[0]
    assert 0.0 < touchdown - plan.t_landing < 1e-6  # the robot lands at the planned landing
    dt = 1.0 / setup.options.sample_rate
    t_sample = np.floor(touchdown / dt) * dt
    assert t_sample < plan.t_landing
    evals = sum(1 for t in counting["calls"] if t_sample < t <= touchdown)
    steps = sum(1 for t in counting["steps"] if t_sample < t <= touchdown)
    assert steps >= 1
    assert evals / steps <= 7.0, (evals, steps)
    assert evals <= 60, (evals, steps)


def _torque(hop, t, state):
    return hop(t, state, Mode.FLIGHT)


def _compiled_torque(hop, t, state):
    kernel, lp = hop.compiled_law(Mode.FLIGHT)
    return kernel(hop.p.array, lp, float(t), np.ascontiguousarray(state, dtype=float), np.empty(LAW_OUT_SIZE))


def _expected(hop, t, state, theta, rate, acc):
    """u = (theta2_d'' - alpha1 e' - alpha2 e - f) / g, written out from the flight's joint response."""
    f, g = flight_joint_response(hop.p, state)
    tr = hop.tracker
    u = (acc - tr.alpha1 * (state[7] - rate) - tr.alpha2 * (state[3] - theta) - f) / g
    return u if tr.torque_limit is None else float(np.clip(u, -tr.torque_limit, tr.torque_limit))


def test_torque_switches_from_the_polynomial_to_the_extension_at_the_law_change(point7):
    """Before the switch every t (also s = 1 + 1 ulp) gets the plan's polynomial, with its nonzero
    acceleration at s = 1; after it the line with the end value and rate, in both the Python and the
    compiled law. Written out from numpy's Polynomial, not from the code under test."""
    setup, traj = _run(point7, "compiled")
    hop = setup.controller
    plan = hop.plans[0]
    poly = Polynomial(plan.power_coefficients)
    T, t_end = plan.T, plan.t_landing
    th1, r1, a1 = poly(1.0), poly.deriv()(1.0) / T, poly.deriv(2)(1.0) / T**2
    assert abs(a1) > 1.0  # the plan's acceleration at its end is not zero: the torque jumps
    state = next(e.state for e in traj.events if e.kind == "touchdown")  # the robot near the planned landing
    t_after = np.nextafter(t_end, np.inf)
    s_after = (t_after - plan.t_takeoff) / T
    assert s_after > 1.0

    hop._plan, hop._plan_ended = plan, False  # the controller in its flight phase
    try:
        assert hop.next_law_change() == t_end
        for t in (t_end, t_after):
            s = (t - plan.t_takeoff) / T
            want = _expected(hop, t, state, poly(s), poly.deriv()(s) / T, poly.deriv(2)(s) / T**2)
            assert _torque(hop, t, state) == pytest.approx(want, rel=1e-9, abs=1e-9)
            assert _compiled_torque(hop, t, state) == pytest.approx(want, rel=1e-9, abs=1e-9)
        polynomial_side = _torque(hop, t_end, state)

        hop.on_law_change(t_end, state)
        assert hop.next_law_change() is None
        assert hop.flight_reference.theta2_d(t_end)[2] == 0.0
        for t in (t_end, t_after, t_end + 0.01):
            want = _expected(hop, t, state, th1 + r1 * (t - t_end), r1, 0.0)
            assert _torque(hop, t, state) == pytest.approx(want, rel=1e-9, abs=1e-9)
            assert _compiled_torque(hop, t, state) == pytest.approx(want, rel=1e-9, abs=1e-9)
        extension_side = _torque(hop, t_end, state)
        # the jump is the plan's end acceleration over g
        _, g = flight_joint_response(hop.p, state)
        assert polynomial_side - extension_side == pytest.approx(a1 / g, rel=1e-9)
    finally:
        hop._plan, hop._plan_ended = None, False


def test_the_extension_is_the_plans_continuation_for_plotting(point7):
    """FlightPlan.theta2_d (plots, metrics) still continues the plan with its end rate; the extension the
    tracker switches to gives the same values after the landing, and the polynomial before it."""
    setup, _ = _run(point7, "compiled")
    plan = setup.controller.plans[0]
    assert isinstance(plan.extension, TrackedPolynomial) and plan.extension.power_coefficients.size == 2
    for s in (1.0 + 1e-9, 1.001, 1.05, 1.3):
        t = plan.t_takeoff + s * plan.T
        np.testing.assert_allclose(plan.extension.theta2_d(t), plan.theta2_d(t), rtol=0, atol=1e-12)
    for s in (0.0, 0.3, 0.999, 1.0):
        t = plan.t_takeoff + s * plan.T
        np.testing.assert_allclose(plan.polynomial.theta2_d(t), plan.theta2_d(t), rtol=0, atol=1e-12)


def test_law_change_in_flight_is_scheduled_at_every_planned_landing_of_a_gait():
    """Every hop of a gait that lands after its planned landing switches there (gait.yaml: five of eight
    land 2e-11 to 6e-11 s late); one that lands before it (by up to 3e-11 s) never switches."""
    spec = load_spec(EXPERIMENTS / "gait.yaml")
    setup = build(spec)
    hop = setup.controller
    asked: list[float] = []
    base = type(hop)

    class Recording(base):
        def on_law_change(self, t, state):
            asked.append(t)
            base.on_law_change(self, t, state)

    hop.__class__ = Recording
    traj = simulate(setup.params, hop, setup.initial_state, setup.options)
    assert traj.outcome == "completed" and len(hop.plans) == spec.controller.gait.hops
    late = 0
    for plan, landing in zip(hop.plans, hop.landings):
        assert abs(landing - plan.t_landing) < 1e-6
        assert (plan.t_landing in asked) == (plan.t_landing < landing), (plan.t_landing, landing)
        late += plan.t_landing < landing
    assert late >= 2
    assert set(hop.law_changes) <= set(asked)  # the rests' ends are law changes as before
