"""The flight planner (Section 2.2, Eqs. 5-6): from the take-off state to a `FlightPlan` that cancels the drift.

At take-off the planner takes T and p_theta1 from the state, lists the solutions (n, j) of
Eq. 6 (`twolink.control.holonomy`), and for each, smallest |n| first, solves the leg motion
theta2_d of the family of `twolink.control.leg_motion` for the dynamic phase n psi_g + 2 pi j,
keeps the motions whose predicted flight clears the ground (`twolink.control.prediction`) and
takes the one of least effort (`twolink.control.effort`). The tracker that follows the plan is
`twolink.control.tracker.ComputedTorque`.

References
----------
.. [1] Paper Section 2.2, Eqs. 5 and 6.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
from numpy.polynomial import Polynomial

from ..model.dynamics import angular_momentum_com, geometric_phase, geometric_phase_quadrature
from ..model.kinematics import positions, velocities
from ..model.parameters import RobotParameters
from ..sim.controller import ControllerFailure
from ..sim.roots import brentq
from .effort import effort, minimise_effort
from .holonomy import TWO_PI, DynamicPhaseAlongBump, drift_cancellations, dynamic_phase_bounds, time_of_flight
from .leg_motion import TrackedPolynomial, bump, theta2_polynomial
from .prediction import clearance_margins, predicted_torque

__all__ = ["FlightPlan", "plan_flight"]


@dataclass(frozen=True)
class FlightPlan:
    """The planned flight: when it started, how long it lasts and theta2_d(t).

    All angles in rad, times in s, p_theta1 in kg m^2/s. ``coefficients`` are the bump
    coefficients c_k of `twolink.control.leg_motion`; ``power_coefficients`` are theta2_d's
    coefficients in the power basis of s = (t - t_takeoff) / T, ascending:
    theta2_d = sum_i power_coefficients[i] s^i.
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
    power_coefficients: np.ndarray = field(repr=False, compare=False, default=None)  # type: ignore[assignment]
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

    @property
    def poly(self) -> Polynomial:
        """theta2_d as a `numpy.polynomial.Polynomial` in s (for inspection; the planner uses arrays)."""
        return Polynomial(self.power_coefficients)

    def theta2_d(self, t: float) -> tuple[float, float, float]:
        """(theta2_d, dtheta2_d, ddtheta2_d) at time t.

        Outside [t_takeoff, t_landing] the plan continues with its end rate and zero
        acceleration, for plotting and inspection. The tracker does not branch on t: it follows
        `polynomial` until the planned landing and `extension` after it, switched by the hop
        controller as a scheduled law change.
        """
        s = (t - self.t_takeoff) / self.T
        if s > 1.0:
            return self.extension.theta2_d(t)
        if s < 0.0:
            value, slope = self.polynomial.in_s(0.0)
            rate = slope / self.T
            return value + rate * s * self.T, rate, 0.0
        return self.polynomial.theta2_d(t)

    @cached_property
    def polynomial(self) -> TrackedPolynomial:
        """The plan's polynomial for every t: what the tracker follows until the planned landing."""
        return TrackedPolynomial(self.t_takeoff, self.T, np.asarray(self.power_coefficients, dtype=float))

    @cached_property
    def extension(self) -> TrackedPolynomial:
        """The plan continued after the planned landing: theta2_d(1) + theta2_d'(1) (s - 1), a line in s.

        Its power coefficients are (theta2_d(1) - theta2_d'(1), theta2_d'(1)) (' = d/ds): the plan's
        end value and rate, zero acceleration. What the tracker follows after the switch.
        """
        value, slope = self.polynomial.in_s(1.0)
        return TrackedPolynomial(self.t_takeoff, self.T, np.array([value - slope, slope]))

    @property
    def effort(self) -> float:
        """int theta2_d''^2 dt over the flight [rad^2/s^3]."""
        return effort(self.power_coefficients, self.T)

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


@lru_cache(maxsize=32)
def _psi_g_quadrature(p: RobotParameters) -> float:
    """`geometric_phase_quadrature`, once per robot (it depends on the parameters only)."""
    return geometric_phase_quadrature(p)


#: The scan of the first bump coefficient for sign changes of the Eq. 6 residual.
_SCAN = np.linspace(-600.0, 600.0, 1201)


def plan_flight(
    p: RobotParameters, t: float, state: np.ndarray, n_max: int = 3, coefficients: int = 1,
    min_clearance: float = 0.01, ddtheta2_0: float | None = None, max_torque: float | None = None,
) -> FlightPlan:
    """Plan the flight from the take-off state (Eqs. 5-6): choose n, then solve for theta2_d.

    For each solution (n, j) of Eq. 6, smallest |n| first, the bump coefficient c with
    D(c) = n psi_g + 2 pi j is found by scanning c and refining each sign change with
    Brent's method. Of the roots whose predicted motion clears the ground by ``min_clearance`` [m]
    (`clearance_margins`: the joint and tip always, the foot with a bound that tapers to
    take-off and landing), the one of least effort int theta2_d''^2 dt is taken: the
    gentlest leg motion that cancels the drift. With ``coefficients`` > 1 further bumps
    s^k b(s) are added (b as in the module docstring) and `minimise_effort` lowers the effort
    further under the same constraints, by SLSQP from the best feasible root and from a grid of
    starts over the region of lower effort. ``ddtheta2_0`` [rad/s^2], when given, is matched by
    theta2_d''(0) so the torque does not jump at take-off (then b = s^3 (1 - s)^2). With
    ``max_torque`` [N m] a plan whose exact tracking (`predicted_torque`) needs more is refused.

    The scan evaluates D on the whole grid of c in one array expression per n (theta2_d at
    the quadrature nodes is affine in c), shared by every j of that n.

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
    order0 = 2 if ddtheta2_0 is None else 3
    bump0 = bump(0, order0)
    scans: dict[int, tuple[DynamicPhaseAlongBump, np.ndarray]] = {}  # n -> (D(c), D on the scan)
    tried = []
    torque_bound = False  # some plan cleared the ground but needed more than max_torque
    for cand in candidates:
        target = cand.dynamic_phase(psi_g)

        def make_poly(c: np.ndarray, n: int = cand.n) -> np.ndarray:
            return theta2_polynomial(th2_0, w2_0, n, T, c, ddtheta2_0)

        if cand.n not in scans:
            phase = DynamicPhaseAlongBump(p, p_theta1, T, make_poly(np.r_[0.0, extra]), bump0)
            scans[cand.n] = (phase, phase(_SCAN))
        phase, scanned = scans[cand.n]

        def residual(c: float) -> float:
            return float(phase(c)) - target

        vals = scanned - target
        roots = [
            np.r_[brentq(residual, _SCAN[i], _SCAN[i + 1], xtol=1e-13, rtol=1e-14), extra]
            for i in np.nonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) <= 0)[0]
        ]
        feasible = []  # (effort, clearance, c), least effort first
        best_clearance = -np.inf
        efforts = [effort(make_poly(c), T) for c in roots]
        for i in sorted(range(len(roots)), key=efforts.__getitem__):
            cons, clearance = clearance_margins(p, make_poly(roots[i]), T, p_theta1, th1_0, com0, vcom0, min_clearance)
            best_clearance = max(best_clearance, float(cons.min()))
            if cons.min() >= 0.0:
                feasible.append((efforts[i], clearance, roots[i]))
                if coefficients == 1 and max_torque is None:
                    break  # the least effort plan that clears the ground is the plan
        if coefficients > 1 and roots:
            seeds = [c for _, _, c in sorted(feasible, key=lambda f: f[0])[:3]] or roots[:3]
            # a better plan has less effort than the best feasible root; without one, search where the roots are
            bound = min(f[0] for f in feasible) if feasible else max(efforts)
            feasible += minimise_effort(p, make_poly, order0, coefficients, target, min_clearance, T,
                                         p_theta1, th1_0, com0, vcom0, bound, seeds)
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
            _psi_g_quadrature(p), best_peak,
        )
    limit = f" within {max_torque:g} N m" if max_torque is not None else ""
    raise ControllerFailure(
        "no_drift_cancellation",
        f"no theta2_d{limit} keeps the masses above {min_clearance:g} m ({'; '.join(tried)}); "
        f"U = ({U[0]:.4f}, {U[1]:.4f}) rad, T = {T:.4f} s",
        "torque_limit" if torque_bound else "no_clear_leg_motion",
    )
