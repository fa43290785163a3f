"""The leg-motion family theta2_d(t) of a flight (Section 2.2): its polynomials, boundary conditions and tracked phases.

The planned joint motion on [0, T], s = tau / T, T = 2 v_y / g:

    theta2_d(s) = base(s) + sum_k c_k s^k b(s),

with, when the take-off acceleration is not matched, base the Hermite cubic through
(theta2_0, dtheta2_0) and (theta2_0 - 2 pi n, dtheta2_0) and bumps b = s^2 (1 - s)^2; when it
is matched (the hop controller's default, so that the torque is continuous at take-off),
base is the quartic that also has theta2_d''(0) = ddtheta2_0 and b = s^3 (1 - s)^2.

Boundary conditions imposed: theta2 and its rate (and, optionally, its acceleration) at
take-off are matched, and at the landing time theta2 = theta2(take-off) - 2 pi n with the
take-off rate again. With theta1 changing by a multiple of 2 pi (Eq. 6,
`twolink.control.holonomy`), Eq. 5 then gives theta1's rate back too, so the robot lands in
its take-off configuration *and* with its take-off angular rates; its centre of mass is back
at the take-off height exactly at T. The planner (`twolink.control.flight`) chooses n and the
coefficients c_k.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.polynomial import Polynomial
from numpy.polynomial.polynomial import polyder

from .holonomy import TWO_PI

__all__ = ["TrackedPolynomial", "as_power_coefficients", "bump", "theta2_polynomial"]

#: Power-basis coefficients (ascending in s) of the cubic Hermite basis on [0, 1].
_H00 = np.array([1.0, 0.0, -3.0, 2.0])
_H10 = np.array([0.0, 1.0, -2.0, 1.0])
_H01 = np.array([0.0, 0.0, 3.0, -2.0])
_H11 = np.array([0.0, 0.0, -1.0, 1.0])


def _hermite(theta0: float, omega0: float, theta_end: float, omega_end: float, T: float) -> np.ndarray:
    """Cubic in s = tau/T with the given values and tau-rates at s = 0 and s = 1 (power coefficients)."""
    return theta0 * _H00 + T * omega0 * _H10 + theta_end * _H01 + T * omega_end * _H11


def _quartic(theta0: float, omega0: float, acc0: float, theta_end: float, omega_end: float, T: float) -> np.ndarray:
    """Quartic in s = tau/T with value, tau-rate and tau-acceleration at s = 0, value and rate at s = 1."""
    a0, a1, a2 = theta0, T * omega0, 0.5 * T * T * acc0
    r1 = theta_end - a0 - a1 - a2
    r2 = T * omega_end - a1 - 2.0 * a2
    a4 = r2 - 3.0 * r1
    return np.array([a0, a1, a2, r1 - a4, a4])


def bump(k: int, order0: int = 2) -> np.ndarray:
    """s^order0 (1 - s)^2 s^k = s^m - 2 s^(m+1) + s^(m+2), m = order0 + k: zero value and slope at both ends."""
    b = np.zeros(order0 + k + 3)
    b[order0 + k:] = (1.0, -2.0, 1.0)
    return b


def as_power_coefficients(poly: np.ndarray | Polynomial) -> np.ndarray:
    """Power-basis coefficients of a plan given as an array or a `numpy.polynomial.Polynomial`."""
    return np.asarray(poly.coef if isinstance(poly, Polynomial) else poly, dtype=float)


def _horner(reversed_coefficients: tuple[float, ...], s: float) -> float:
    """A polynomial at a scalar s by Horner's rule (the order `numpy.polynomial.polynomial.polyval` uses)."""
    acc = reversed_coefficients[0]
    for a in reversed_coefficients[1:]:
        acc = a + acc * s
    return acc


@dataclass(frozen=True)
class TrackedPolynomial:
    """theta2_d(t) = sum_i a_i s^i, s = (t - t_takeoff) / T, for every t: what the tracker follows in one
    phase of a flight (angles in rad, times in s).

    A planned flight (`twolink.control.flight.FlightPlan`) has two phases: the plan's polynomial up
    to the planned landing t_takeoff + T (`FlightPlan.polynomial`) and, after it, its extension
    (`FlightPlan.extension`), the line with the plan's end value and rate (a late touchdown is then
    tracked sensibly). theta2_d'' jumps between them, so the switch is not a branch on s, which
    rounding would decide differently for the integrator's stages at s = 1 (and in the compiled and
    the reference path): the hop controller schedules it as a law change
    (`HopController.next_law_change`), and the integrator ends its interval exactly there.
    """

    t_takeoff: float
    T: float
    power_coefficients: np.ndarray = field(repr=False, compare=False)

    @cached_property
    def _reversed(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """theta2_d and its first two s-derivatives, highest power first."""
        a = self.power_coefficients
        return tuple(tuple(float(x) for x in d[::-1]) for d in (a, polyder(a), polyder(a, 2)))

    def theta2_d(self, t: float) -> tuple[float, float, float]:
        """(theta2_d [rad], dtheta2_d [rad/s], ddtheta2_d [rad/s^2]) at time t [s], for every t (no branch)."""
        s = (t - self.t_takeoff) / self.T
        c0, c1, c2 = self._reversed
        return _horner(c0, s), _horner(c1, s) / self.T, _horner(c2, s) / self.T**2

    def in_s(self, s: float) -> tuple[float, float]:
        """(theta2_d [rad], d theta2_d / ds [rad]) at s = (t - t_takeoff) / T."""
        c0, c1, _ = self._reversed
        return _horner(c0, s), _horner(c1, s)


def theta2_polynomial(
    theta2_0: float, dtheta2_0: float, n: int, T: float, coeffs: np.ndarray, ddtheta2_0: float | None = None
) -> np.ndarray:
    """theta2_d's power coefficients in s = tau / T with bump coefficients ``coeffs`` (see the module docstring)."""
    end = theta2_0 - TWO_PI * n
    if ddtheta2_0 is None:
        base, order0 = _hermite(theta2_0, dtheta2_0, end, dtheta2_0, T), 2
    else:
        base, order0 = _quartic(theta2_0, dtheta2_0, ddtheta2_0, end, dtheta2_0, T), 3
    a = np.zeros(max(base.size, order0 + len(coeffs) + 2))
    a[:base.size] = base
    for k, c in enumerate(coeffs):
        b = bump(k, order0)
        a[:b.size] += c * b
    return a
