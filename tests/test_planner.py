"""The vectorised flight planner (Eqs. 5-6): same plans as the polynomial-object reference, exact pieces.

The take-off states come from simulating the committed hop experiments up to their first
take-off; `planner_reference` is the implementation before vectorisation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.polynomial import Polynomial
from scipy.integrate import quad

import planner_reference as ref
import twolink.control.hop as hop
from twolink.control.flight import FlightPlan, effort, plan_flight, predicted_torque
from twolink.experiment.build import build
from twolink.experiment.loader import load_spec, sweep_points
from twolink.model.contact import flight_joint_response
from twolink.model.parameters import RobotParameters
from twolink.sim.controller import ControllerFailure
from twolink.sim.hybrid import simulate

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
#: hop.yaml, its soft-landing variant (same take-off) and sweep points covering every planner outcome:
#: Eq. 6 without solution (0.42), no root of the residual (0.48), plans (0.52, 0.56), roots that
#: all miss the clearance bound (0.58).
CASES = [("hop.yaml", None), ("hop-amplitudes.yaml", 0.42), ("hop-amplitudes.yaml", 0.48),
         ("hop-amplitudes.yaml", 0.52), ("hop-amplitudes.yaml", 0.56), ("hop-amplitudes.yaml", 0.58)]


class _TakeOff(Exception):
    pass


def first_takeoff(name: str, amplitude: float | None) -> tuple[tuple, dict]:
    """plan_flight's arguments at the experiment's first take-off, from a simulation stopped there."""
    spec = load_spec(EXPERIMENTS / name)
    if amplitude is not None:
        spec = next(s for s in sweep_points(spec, name) if s.controller.orbit.amplitude == amplitude)
    setup = build(spec)
    seen = []

    def record(*args, **kwargs):
        seen.append((args, kwargs))
        raise ControllerFailure("no_drift_cancellation", "stopped at take-off by the test", "test")

    real, hop.plan_flight = hop.plan_flight, record
    try:
        simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    finally:
        hop.plan_flight = real
    assert len(seen) == 1
    return seen[0]


@pytest.fixture(scope="module", params=CASES, ids=[f"{n}-{a}" for n, a in CASES])
def takeoff(request):
    return first_takeoff(*request.param)


def _outcome(planner, args, kwargs):
    try:
        return planner(*args, **kwargs)
    except ControllerFailure as e:
        return e


def test_same_plan_as_the_polynomial_reference(takeoff):
    args, kwargs = takeoff
    new, old = _outcome(plan_flight, args, kwargs), _outcome(ref.plan_flight, args, kwargs)
    if isinstance(old, ControllerFailure):
        assert isinstance(new, ControllerFailure)
        assert (new.outcome, new.reason, str(new)) == (old.outcome, old.reason, str(old))
        return
    assert isinstance(new, FlightPlan)
    a, b = new.as_dict(), old.as_dict()
    assert a.keys() == b.keys()
    for key in a:
        assert np.asarray(a[key], float) == pytest.approx(np.asarray(b[key], float), rel=1e-12, abs=1e-300), key
    assert (new.n, new.j) == (old.n, old.j)
    coef = old.poly.coef
    assert new.power_coefficients[: coef.size] == pytest.approx(coef, rel=1e-12, abs=1e-12 * np.abs(coef).max())
    assert not np.any(new.power_coefficients[coef.size:])
    for f in (-0.2, 0.0, 0.1, 0.5, 0.9, 1.0, 1.3):
        t = new.t_takeoff + f * new.T
        x, y = np.array(new.theta2_d(t)), np.array(old.theta2_d(t))
        assert x == pytest.approx(y, rel=1e-12, abs=1e-12 * np.abs(y).max())


def test_power_coefficients_are_theta2_d_and_meet_the_boundary_conditions():
    args, kwargs = first_takeoff("hop.yaml", None)
    plan = plan_flight(*args, **kwargs)
    state, acc0 = args[2], args[6]
    poly = Polynomial(plan.power_coefficients)
    for s in np.linspace(0.0, 1.0, 7):
        t = plan.t_takeoff + s * plan.T
        if (t - plan.t_takeoff) / plan.T > 1.0:  # rounding put t past the landing: the plan extrapolates there
            continue
        assert plan.theta2_d(t) == pytest.approx(
            (poly(s), poly.deriv()(s) / plan.T, poly.deriv(2)(s) / plan.T**2), rel=1e-13, abs=1e-10)
    assert plan.theta2_d(plan.t_takeoff) == pytest.approx((state[3], state[7], acc0), abs=1e-9)
    th, dth, _ = plan.theta2_d(plan.t_landing)
    assert (th, dth) == pytest.approx((state[3] - 2 * math.pi * plan.n, state[7]), abs=1e-9)


def test_effort_is_the_integral_of_the_squared_acceleration():
    rng = np.random.default_rng(3)
    for _ in range(5):
        coef, T = rng.normal(size=6) * 10, rng.uniform(0.1, 1.0)
        acc = Polynomial(coef).deriv(2)
        numeric = quad(lambda t: (acc(t / T) / T**2) ** 2, 0.0, T, epsabs=0, epsrel=1e-13)[0]
        assert effort(coef, T) == pytest.approx(numeric, rel=1e-11)


def test_predicted_torque_inverts_the_flight_joint_response():
    """The Eq. 5 Lagrangian's torque equals (theta2'' - f) / g of the full flight dynamics."""
    p = RobotParameters(m1=1.3, m2=4.0, m3=6.1, l1=0.4, l2=0.9)
    rng = np.random.default_rng(11)
    coef, T, p_theta1, theta1_0 = rng.normal(size=6), 0.37, 2.3, 0.4
    u = predicted_torque(p, coef, T, p_theta1, theta1_0, samples=21)
    tau, th1, th2, w1, w2 = ref._predicted_angles(p, Polynomial(coef), T, p_theta1, theta1_0, 21)
    acc = Polynomial(coef).deriv(2)(tau / T) / T**2
    for i in range(21):
        f, g = flight_joint_response(p, np.array([0.0, 0.0, th1[i], th2[i], 0.0, 0.0, w1[i], w2[i]]))
        assert u[i] == pytest.approx((acc[i] - f) / g, rel=1e-10, abs=1e-10)
