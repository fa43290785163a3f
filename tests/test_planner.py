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
from twolink.control.effort import effort
from twolink.control.flight import FlightPlan, plan_flight
from twolink.control.prediction import predicted_torque
from twolink.experiment.build import build
from twolink.experiment.kinds.sweep import sweep_points
from twolink.experiment.loader import load_spec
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


def test_the_capped_eq6_list_is_the_whole_list_at_every_case(takeoff):
    """`drift_cancellations` keeps a few j per n; at these take-offs it drops none of the reference's."""
    from twolink.control.holonomy import drift_cancellations
    from twolink.model.dynamics import angular_momentum_com
    from twolink.model.kinematics import velocities

    args, _ = takeoff
    p, state, n_max = args[0], args[2], args[3]
    T = ref.time_of_flight(p, float(velocities(p, state).com[1]))
    U = ref.dynamic_phase_bounds(p, float(angular_momentum_com(p, state)), T)
    psi_g = ref.geometric_phase(p)
    assert drift_cancellations(psi_g, U, n_max) == ref.drift_cancellations(psi_g, U, n_max)


def test_the_reference_shares_the_unchanged_definitions():
    """The reference imports what the planner did not change, so the comparison cannot drift from it."""
    from twolink.control import holonomy, prediction

    for module, name in ((holonomy, "time_of_flight"), (holonomy, "dynamic_phase_bounds"),
                         (holonomy, "DriftCancellation"), (prediction, "interior_minima")):
        assert getattr(ref, name) is getattr(module, name), name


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


def test_multi_coefficient_pieces_are_the_effort_the_dynamic_phase_the_clearance_and_their_derivatives():
    """The pieces SLSQP is given with 2-4 coefficients equal the planner's own functions, and their
    gradients equal central differences of them (effort quadratic, D of Eq. 6, the three height margins)."""
    from twolink.control.effort import EffortQuadratic as _EffortQuadratic
    from twolink.control.holonomy import DynamicPhaseWithGradient as _DynamicPhaseWithGradient
    from twolink.control.holonomy import dynamic_phase as _dynamic_phase
    from twolink.control.leg_motion import bump as _bump
    from twolink.control.leg_motion import theta2_polynomial as _theta2_polynomial
    from twolink.control.prediction import ClearanceWithJacobian as _ClearanceWithJacobian
    from twolink.control.prediction import clearance_margins

    p = RobotParameters()
    rng = np.random.default_rng(5)
    T, p_theta1, theta1_0, com0, vcom0, margin = 0.36, 6.6, 1.1, (0.1, 0.6), (0.4, 1.8), 0.01
    for k, acc0 in ((2, None), (3, -2.6), (4, -2.6)):
        order0 = 2 if acc0 is None else 3
        make = lambda c: _theta2_polynomial(0.35, -5.0, 1, T, c, acc0)  # noqa: E731
        base = make(np.zeros(k))
        B = np.zeros((base.size, k))
        for i in range(k):
            B[:_bump(i, order0).size, i] = _bump(i, order0)
        E = _EffortQuadratic(base, B, T)
        D = _DynamicPhaseWithGradient(p, p_theta1, T, base, B)
        clear = _ClearanceWithJacobian(p, base, B, T, p_theta1, theta1_0, com0, vcom0, margin)
        c = rng.uniform(-60.0, 60.0, k)
        assert E(c) == pytest.approx(effort(make(c), T), rel=1e-11)
        assert D(c) == pytest.approx(_dynamic_phase(p, p_theta1, T, make(c)), rel=1e-12)
        G, J = clear.curves(c, jacobian=True)
        cons, _ = clearance_margins(p, make(c), T, p_theta1, theta1_0, com0, vcom0, margin)
        assert G.ravel() == pytest.approx(cons, abs=1e-12)
        h = 1e-5
        for i in range(k):
            dc = np.zeros(k)
            dc[i] = h
            assert E.gradient(c)[i] == pytest.approx((E(c + dc) - E(c - dc)) / (2 * h), rel=1e-7)
            assert D.gradient(c)[i] == pytest.approx((D(c + dc) - D(c - dc)) / (2 * h), rel=1e-6, abs=1e-9)
            numeric = (clear.curves(c + dc)[0] - clear.curves(c - dc)[0]) / (2 * h)
            assert J[:, :, i] == pytest.approx(numeric, rel=1e-5, abs=1e-8)


def test_more_bump_coefficients_never_need_more_effort():
    """The families are nested (zero extra coefficients give the smaller family), so the least effort
    cannot rise with the number of coefficients. At this take-off SLSQP started from the
    one-coefficient roots only gave 89281 rad^2/s^3 with four coefficients and 87425 with three."""
    args, kwargs = first_takeoff("hop-amplitudes.yaml", 0.52)
    efforts = []
    for k in (1, 2, 3, 4):
        plan = plan_flight(*args[:4], k, *args[5:], **kwargs)
        assert len(plan.coefficients) == k and plan.predicted_clearance > 0
        efforts.append(plan.effort)
    assert all(b <= a * (1 + 1e-9) for a, b in zip(efforts, efforts[1:]))
    assert efforts[-1] < efforts[0]


def test_the_planners_brent_is_scipys_brentq_to_the_last_bit():
    """The planner solves Eq. 6 with its own port of scipy's brentq (no scipy import on a run's
    path): on many brackets of smooth and steep functions, and with roots on a bracket's end, its
    roots and its refusal of a bracket without a sign change are scipy's."""
    from scipy.optimize import brentq

    from twolink.sim.roots import brentq as _brentq

    rng = np.random.default_rng(5)
    functions = [
        lambda c: math.cos(0.37 * c) * 40.0 - 0.3 * c + 1.7,
        lambda c: math.tanh(50.0 * (c - 0.123)) + 1e-3 * c,
        lambda c: (c - 1.0 / 3.0) ** 3,
        lambda c: math.exp(c) - 2.0,
    ]
    checked = 0
    for f in functions:
        grid = np.sort(rng.uniform(-20.0, 20.0, 400))
        for a, b in zip(grid[:-1], grid[1:]):
            if f(a) * f(b) <= 0.0:
                for xtol, rtol in ((1e-13, 1e-14), (1e-6, 1e-10), (2e-12, 4 * np.finfo(float).eps)):
                    assert _brentq(f, a, b, xtol, rtol) == brentq(f, a, b, xtol=xtol, rtol=rtol, disp=False)
                checked += 1
    assert checked >= 6
    g = lambda c: c - 3.0  # noqa: E731
    assert _brentq(g, 3.0, 4.0, 1e-13, 1e-14) == brentq(g, 3.0, 4.0) == 3.0
    assert _brentq(g, 2.0, 3.0, 1e-13, 1e-14) == 3.0
    with pytest.raises(ValueError):
        _brentq(g, 4.0, 5.0, 1e-13, 1e-14)
