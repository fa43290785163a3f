"""The flight planner as it was before its vectorisation (numpy.polynomial objects), kept as a reference.

`tests/test_planner.py` checks that `twolink.control.flight.plan_flight` chooses the same plan
as this implementation on the committed experiments' take-off states. Copied from
twolink/control/flight.py at commit ec581f6, the tracker left out; not used by twolink. The
definitions that are still the planner's own (`time_of_flight`, `dynamic_phase_bounds`,
`DriftCancellation` from `twolink.control.holonomy`, `interior_minima` from
`twolink.control.prediction`) are imported from it rather than copied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.polynomial import Polynomial
from scipy.integrate import cumulative_simpson
from scipy.optimize import brentq

from twolink.control.holonomy import DriftCancellation, dynamic_phase_bounds, time_of_flight
from twolink.control.prediction import interior_minima
from twolink.model.contact import flight_joint_response
from twolink.model.dynamics import angular_momentum_com, eq5_rates, geometric_phase, geometric_phase_quadrature
from twolink.model.kinematics import positions, velocities
from twolink.model.parameters import RobotParameters
from twolink.sim.controller import ControllerFailure

TWO_PI = 2.0 * math.pi
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(160)


def drift_cancellations(psi_g: float, U: tuple[float, float], n_max: int) -> list[DriftCancellation]:
    """All (n, j) with |n| <= n_max and n psi_g + 2 pi j in the open set U (Eq. 6), smallest |n| first.

    For each n the values j are ordered by distance of the target from the middle of U. The
    planner's own list keeps the first `MAX_J_PER_N` of each n; this one keeps them all, so the
    comparison in `tests/test_planner.py` also checks that the cap drops nothing at the committed
    experiments' take-offs. It refuses a U wider than a test case needs (the planner's list
    was unbounded there).
    """
    lo, hi = U
    mid = 0.5 * (lo + hi)
    out: list[DriftCancellation] = []
    for n in sorted(range(-n_max, n_max + 1), key=lambda k: (abs(k), -k)):
        base = n * psi_g
        j_lo = math.floor((lo - base) / TWO_PI) + 1
        j_hi = math.ceil((hi - base) / TWO_PI) - 1
        assert j_hi - j_lo < 1000, f"U = {U} is too wide for the reference"
        js = [j for j in range(j_lo, j_hi + 1) if lo < base + TWO_PI * j < hi]
        js.sort(key=lambda j: abs(base + TWO_PI * j - mid))
        out.extend(DriftCancellation(n, j) for j in js)
    return out


def _hermite(theta0: float, omega0: float, theta_end: float, omega_end: float, T: float) -> Polynomial:
    """Cubic in s = tau/T with the given values and tau-rates at s = 0 and s = 1."""
    h00 = Polynomial([1, 0, -3, 2])
    h10 = Polynomial([0, 1, -2, 1])
    h01 = Polynomial([0, 0, 3, -2])
    h11 = Polynomial([0, 0, -1, 1])
    return theta0 * h00 + T * omega0 * h10 + theta_end * h01 + T * omega_end * h11


def _quartic(theta0: float, omega0: float, acc0: float, theta_end: float, omega_end: float, T: float) -> Polynomial:
    """Quartic in s = tau/T with value, tau-rate and tau-acceleration at s = 0, value and rate at s = 1."""
    a0, a1, a2 = theta0, T * omega0, 0.5 * T * T * acc0
    r1 = theta_end - a0 - a1 - a2
    r2 = T * omega_end - a1 - 2.0 * a2
    a4 = r2 - 3.0 * r1
    return Polynomial([a0, a1, a2, r1 - a4, a4])


def _bump(k: int, order0: int = 2) -> Polynomial:
    """s^order0 (1 - s)^2 s^k: zero value and slope at both ends (and curvature at 0 for order0 = 3)."""
    return Polynomial([0] * order0 + [1]) * Polynomial([1, -1]) ** 2 * Polynomial([0, 1]) ** k


@dataclass(frozen=True)
class FlightPlan:
    """The planned flight: when it started, how long it lasts and theta2_d(t).

    All angles in rad, times in s, p_theta1 in kg m^2/s.
    """

    t_takeoff: float
    T: float
    p_theta1: float
    psi_g: float
    U: tuple[float, float]
    n: int
    j: int
    theta1_0: float
    theta2_0: float
    dtheta2_0: float
    coefficients: tuple[float, ...]
    com0: tuple[float, float]
    vcom0: tuple[float, float]
    predicted_clearance: float
    poly: Polynomial = field(repr=False, compare=False, default=None)  # type: ignore[assignment]
    psi_g_quadrature: float = float("nan")
    predicted_max_torque: float = float("nan")

    @property
    def t_landing(self) -> float:
        return self.t_takeoff + self.T

    @property
    def leg_rotation(self) -> float:
        """Planned change of theta2 [rad] (-2 pi n)."""
        return -TWO_PI * self.n

    @property
    def delta_theta1(self) -> float:
        """Planned change of theta1 [rad] (2 pi j)."""
        return TWO_PI * self.j

    def theta2_d(self, t: float) -> tuple[float, float, float]:
        """(theta2_d, dtheta2_d, ddtheta2_d) at time t.

        Outside [t_takeoff, t_landing] the plan continues with its end rate and zero
        acceleration (a late touchdown is then tracked sensibly).
        """
        s = (t - self.t_takeoff) / self.T
        d1, d2 = self._derivatives
        if s < 0.0 or s > 1.0:
            edge = 0.0 if s < 0.0 else 1.0
            rate = float(d1(edge)) / self.T
            return float(self.poly(edge)) + rate * (s - edge) * self.T, rate, 0.0
        return float(self.poly(s)), float(d1(s)) / self.T, float(d2(s)) / self.T**2

    @cached_property
    def _derivatives(self) -> tuple[Polynomial, Polynomial]:
        """First and second derivatives of the plan in s (theta2_d runs in the flight's hot path)."""
        d1 = self.poly.deriv()
        return d1, d1.deriv()

    @property
    def effort(self) -> float:
        """int theta2_d''^2 dt over the flight [rad^2/s^3]."""
        return effort(self.poly, self.T)

    def as_dict(self) -> dict:
        return {
            "effort": self.effort,
            "t_takeoff": self.t_takeoff, "time_of_flight": self.T, "t_landing": self.t_landing,
            "p_theta1": self.p_theta1, "geometric_phase": self.psi_g,
            "geometric_phase_quadrature": self.psi_g_quadrature, "U": list(self.U),
            "predicted_max_torque": self.predicted_max_torque,
            "n": self.n, "j": self.j, "leg_rotation": self.leg_rotation,
            "delta_theta1": self.delta_theta1, "coefficients": list(self.coefficients),
            "predicted_clearance": self.predicted_clearance,
        }


def _theta2_polynomial(
    theta2_0: float, dtheta2_0: float, n: int, T: float, coeffs: np.ndarray, ddtheta2_0: float | None = None
) -> Polynomial:
    """theta2_d as a polynomial in s = tau / T (see the module docstring)."""
    end = theta2_0 - TWO_PI * n
    if ddtheta2_0 is None:
        poly, order0 = _hermite(theta2_0, dtheta2_0, end, dtheta2_0, T), 2
    else:
        poly, order0 = _quartic(theta2_0, dtheta2_0, ddtheta2_0, end, dtheta2_0, T), 3
    for k, c in enumerate(coeffs):
        poly = poly + c * _bump(k, order0)
    return poly


def _dynamic_phase(p: RobotParameters, p_theta1: float, T: float, poly: Polynomial) -> float:
    """D = int_0^T c1 p / (c2 + c3 - 2 c4 cos theta2_d) dt by Gauss-Legendre quadrature."""
    s = 0.5 * (_GL_NODES + 1.0)
    den = p.c2 + p.c3 - 2.0 * p.c4 * np.cos(poly(s))
    return 0.5 * T * float(np.sum(_GL_WEIGHTS * p.c1 * p_theta1 / den))


def _predicted_angles(
    p: RobotParameters, poly: Polynomial, T: float, p_theta1: float, theta1_0: float, samples: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(tau, theta1, theta2, dtheta1, dtheta2) along a plan: theta2 from it, theta1 from Eq. 5."""
    s = np.linspace(0.0, 1.0, samples)
    tau = s * T
    th2 = poly(s)
    dth2 = poly.deriv()(s) / T
    rate = eq5_rates(p, p_theta1, th2, dth2)
    th1 = theta1_0 + cumulative_simpson(rate, x=tau, initial=0.0)
    return tau, th1, th2, rate, dth2


def predicted_motion(
    p: RobotParameters, plan_poly: Polynomial, plan_T: float, p_theta1: float, theta1_0: float,
    com0: tuple[float, float], vcom0: tuple[float, float], samples: int = 401,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau, theta1, heights (3, N)) predicted along a theta2 plan: Eq. 5 and the ballistic COM."""
    tau, th1, th2, _, _ = _predicted_angles(p, plan_poly, plan_T, p_theta1, theta1_0, samples)
    zeros = np.zeros_like(tau)
    r = positions(p, np.array([zeros, zeros, th1, th2]))
    y_com = com0[1] + vcom0[1] * tau - 0.5 * p.g * tau**2
    hts = np.array([y_com + (m[1] - r.com[1]) for m in (r.foot, r.joint, r.tip)])
    return tau, th1, hts


def predicted_torque(
    p: RobotParameters, poly: Polynomial, T: float, p_theta1: float, theta1_0: float, samples: int = 201,
) -> np.ndarray:
    """Joint torque [N m] that tracks the plan exactly, along the predicted flight (inverse dynamics).

    theta2'' = f(x) + g(x) u in flight (`flight_joint_response`) at the predicted angles and
    rates (theta1 from Eq. 5); the centre of mass's motion does not enter.
    """
    tau, th1, th2, rate, dth2 = _predicted_angles(p, poly, T, p_theta1, theta1_0, samples)
    ddth2 = poly.deriv(2)(tau / T) / T**2
    u = np.empty(samples)
    state = np.zeros(8)
    for i in range(samples):
        state[2], state[3], state[6], state[7] = th1[i], th2[i], rate[i], dth2[i]
        f0, g = flight_joint_response(p, state)
        u[i] = (ddth2[i] - f0) / g
    return u


#: Samples of the predicted flight used for clearance checks.
_CLEARANCE_SAMPLES = 401
#: Slack on the foot's predicted height near take-off and landing, where it is at the ground [m]
#: (the prediction integrates Eq. 5 by cumulative Simpson, accurate to ~1e-10 m here).
_FOOT_SLACK = 1e-8


def clearance_margins(
    p: RobotParameters, poly: Polynomial, T: float, p_theta1: float, theta1_0: float,
    com0: tuple[float, float], vcom0: tuple[float, float], margin: float,
) -> tuple[np.ndarray, float]:
    """(constraint vector >= 0 when the plan clears the ground by ``margin``, clearance [m]).

    The joint and the tip must stay ``margin`` above the ground for the whole flight. The
    foot is on the ground at take-off and landing and leaves it with zero vertical velocity
    and acceleration (height ~ s^3), so it must stay above margin * (4 s (1 - s))^3: the full
    margin mid-flight, tapering to zero where it leaves and meets the ground. The clearance
    is the lowest of the joint's and tip's heights and of the foot's interior local minima
    (its near-touches, not its end points).
    """
    tau, _, hts = predicted_motion(p, poly, T, p_theta1, theta1_0, com0, vcom0, samples=_CLEARANCE_SAMPLES)
    s = tau / T
    foot, joint, tip = hts
    cons = np.concatenate([foot - margin * (4.0 * s * (1.0 - s)) ** 3 + _FOOT_SLACK, joint - margin, tip - margin])
    lows = interior_minima(foot)
    clearance = float(min(joint.min(), tip.min(), lows.min() if lows.size else np.inf))
    return cons, clearance


def effort(poly: Polynomial, T: float) -> float:
    """Integral of theta2_d''(t)^2 over the flight [rad^2/s^3], exact for the polynomial in s = t/T."""
    acc = poly.deriv(2)
    sq = (acc * acc).integ()
    return float(sq(1.0) - sq(0.0)) / T**3


def _minimise_effort(
    p: RobotParameters, make_poly, c0: np.ndarray, target: float, margin: float, T: float,
    p_theta1: float, theta1_0: float, com0: tuple[float, float], vcom0: tuple[float, float],
) -> tuple[float, float, np.ndarray] | None:
    """Least-effort bump coefficients with D(c) = target and every predicted height >= margin (SLSQP).

    Returns (effort, clearance, c), or None when the solver ends off the constraints.
    """
    from scipy.optimize import minimize

    def margins(c: np.ndarray) -> tuple[np.ndarray, float]:
        return clearance_margins(p, make_poly(c), T, p_theta1, theta1_0, com0, vcom0, margin)

    res = minimize(
        lambda c: effort(make_poly(c), T), c0, method="SLSQP",
        constraints=[
            {"type": "eq", "fun": lambda c: _dynamic_phase(p, p_theta1, T, make_poly(c)) - target},
            {"type": "ineq", "fun": lambda c: margins(c)[0]},
        ],
        options={"maxiter": 200, "ftol": 1e-12},
    )
    c = res.x
    cons, clearance = margins(c)
    if abs(_dynamic_phase(p, p_theta1, T, make_poly(c)) - target) > 1e-9 or cons.min() < -1e-9:
        return None
    return effort(make_poly(c), T), clearance, c


def plan_flight(
    p: RobotParameters, t: float, state: np.ndarray, n_max: int = 3, coefficients: int = 1,
    min_clearance: float = 0.01, ddtheta2_0: float | None = None, max_torque: float | None = None,
) -> FlightPlan:
    """Plan the flight from the take-off state (Eqs. 5-6): choose n, then solve for theta2_d.

    For each solution (n, j) of Eq. 6, smallest |n| first, the bump coefficient c with
    D(c) = n psi_g + 2 pi j is found by scanning c and refining each sign change with
    brentq. Of the roots whose predicted motion clears the ground by ``min_clearance`` [m]
    (`clearance_margins`: the joint and tip always, the foot with a bound that tapers to
    take-off and landing), the one of least effort int theta2_d''^2 dt is taken: the
    gentlest leg motion that cancels the drift. With ``coefficients`` > 1 further bumps
    s^k b(s) are added (b as in the module docstring) and SLSQP lowers the effort further
    under the same constraints. ``ddtheta2_0`` [rad/s^2], when given, is matched by
    theta2_d''(0) so the torque does not jump at take-off (then b = s^3 (1 - s)^2). With
    ``max_torque`` [N m] a plan whose exact tracking (`predicted_torque`) needs more is refused.

    Raises `ControllerFailure` with outcome ``no_drift_cancellation`` when the centre of
    mass is not rising, when Eq. 6 has no solution with |n| <= n_max, or when no plan
    of the family reaches the needed dynamic phase with the masses above the ground.
    """
    r = positions(p, state)
    v = velocities(p, state)
    vy = float(v.com[1])
    if vy <= 0.0:
        raise ControllerFailure(
            "no_drift_cancellation",
            f"take-off at t = {t:.6g} s with the centre of mass not rising (v_y = {vy:.3g} m/s)",
            "com_not_rising",
        )
    T = time_of_flight(p, vy)
    p_theta1 = float(angular_momentum_com(p, state))
    psi_g = geometric_phase(p)
    U = dynamic_phase_bounds(p, p_theta1, T)
    candidates = drift_cancellations(psi_g, U, n_max)
    if not candidates:
        raise ControllerFailure(
            "no_drift_cancellation",
            f"Eq. 6 has no solution with |n| <= {n_max}: U = ({U[0]:.4f}, {U[1]:.4f}) rad, "
            f"psi_g = {psi_g:.4f} rad, p_theta1 = {p_theta1:.4g} kg m^2/s, T = {T:.4f} s",
            "eq6_no_solution",
        )
    th1_0, th2_0, w2_0 = float(state[2]), float(state[3]), float(state[7])
    com0 = (float(r.com[0]), float(r.com[1]))
    vcom0 = (float(v.com[0]), vy)
    extra = np.zeros(coefficients - 1)
    tried = []
    torque_bound = False  # some plan cleared the ground but needed more than max_torque
    for cand in candidates:
        target = cand.dynamic_phase(psi_g)

        def make_poly(c: np.ndarray, n: int = cand.n) -> Polynomial:
            return _theta2_polynomial(th2_0, w2_0, n, T, c, ddtheta2_0)

        def residual(c: float) -> float:
            return _dynamic_phase(p, p_theta1, T, make_poly(np.r_[c, extra])) - target

        grid = np.linspace(-600.0, 600.0, 1201)
        vals = np.array([residual(c) for c in grid])
        roots = [
            np.r_[brentq(residual, grid[i], grid[i + 1], xtol=1e-13, rtol=1e-14), extra]
            for i in np.nonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) <= 0)[0]
        ]
        feasible = []  # (effort, clearance, c)
        best_clearance = -np.inf
        for c in roots:
            poly = make_poly(c)
            cons, clearance = clearance_margins(p, poly, T, p_theta1, th1_0, com0, vcom0, min_clearance)
            best_clearance = max(best_clearance, float(cons.min()))
            if cons.min() >= 0.0:
                feasible.append((effort(poly, T), clearance, c))
        if coefficients > 1:
            for c0 in [c for _, _, c in sorted(feasible, key=lambda f: f[0])[:3]] or roots[:3]:
                opt = _minimise_effort(p, make_poly, c0, target, min_clearance, T, p_theta1, th1_0, com0, vcom0)
                if opt is not None:
                    feasible.append(opt)
        tried.append(f"n={cand.n}, j={cand.j}: {len(roots)} roots"
                     + (f", the best misses the clearance bound by {-best_clearance:.3g} m"
                        if roots and best_clearance < 0 else ""))
        def peak(c: np.ndarray) -> float:
            return float(np.max(np.abs(predicted_torque(p, make_poly(c), T, p_theta1, th1_0))))

        if max_torque is not None and feasible:
            rated = [(fe, peak(fe[2])) for fe in feasible]
            within = [(fe, pk) for fe, pk in rated if pk <= max_torque]
            if not within:
                torque_bound = True
                tried[-1] += f", but each clearing plan needs over {max_torque:g} N m"
                continue
            (_, clearance, c), best_peak = min(within, key=lambda fp: fp[0][0])
        elif feasible:
            _, clearance, c = min(feasible, key=lambda fe: fe[0])
            best_peak = peak(c)
        else:
            continue
        return FlightPlan(
            t, T, p_theta1, psi_g, U, cand.n, cand.j, th1_0, th2_0, w2_0,
            tuple(float(x) for x in c), com0, vcom0, clearance, make_poly(c),
            geometric_phase_quadrature(p), best_peak,
        )
    limit = f" within {max_torque:g} N m" if max_torque is not None else ""
    raise ControllerFailure(
        "no_drift_cancellation",
        f"no theta2_d{limit} keeps the masses above {min_clearance:g} m ({'; '.join(tried)}); "
        f"U = ({U[0]:.4f}, {U[1]:.4f}) rad, T = {T:.4f} s",
        "torque_limit" if torque_bound else "no_clear_leg_motion",
    )
