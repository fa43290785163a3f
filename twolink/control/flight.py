"""Flight control (Section 2.2): drift cancellation by holonomy and computed-torque tracking.

In flight the angular momentum about the centre of mass, the paper's p_theta1, is
conserved, and Eq. 5 splits the change of theta1 into a dynamic phase (depends on how
theta2 moves in time) and a geometric phase (depends only on the change of theta2).
Rotating theta2 by -2 pi n adds -n psi_g; the drift is cancelled when the dynamic phase
D equals n psi_g modulo 2 pi (Eq. 6), and then theta1 changes by a multiple of 2 pi.

The planned joint motion on [0, T], s = tau / T, T = 2 v_y / g:

    theta2_d(s) = base(s) + sum_k c_k s^k b(s),

with, when the take-off acceleration is not matched, base the Hermite cubic through
(theta2_0, dtheta2_0) and (theta2_0 - 2 pi n, dtheta2_0) and bumps b = s^2 (1 - s)^2; when it
is matched (the hop controller's default, so that the torque is continuous at take-off),
base is the quartic that also has theta2_d''(0) = ddtheta2_0 and b = s^3 (1 - s)^2.

Boundary conditions imposed: theta2 and its rate (and, optionally, its acceleration) at
take-off are matched, and at the landing time theta2 = theta2(take-off) - 2 pi n with the
take-off rate again. With
theta1 changing by a multiple of 2 pi, Eq. 5 then gives theta1's rate back too, so the
robot lands in its take-off configuration *and* with its take-off angular rates; its
centre of mass is back at the take-off height exactly at T.

References
----------
.. [1] Paper Section 2.2, Eqs. 5 and 6.
.. [2] J. E. Marsden, R. Montgomery, T. Ratiu, "Reduction, symmetry and phases in
       mechanics" (geometric and dynamic phases).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
from numpy.polynomial import Polynomial
from numpy.polynomial.polynomial import polyder, polyval

from ..model.contact import flight_joint_response
from ..model.dynamics import angular_momentum_com, eq5_rates, geometric_phase, geometric_phase_quadrature
from ..model.kinematics import positions, velocities
from ..model.parameters import RobotParameters
from ..sim.controller import ControllerFailure
from ..sim.roots import brentq

TWO_PI = 2.0 * math.pi
_GL_POINTS = 160


@lru_cache(maxsize=None)
def _gauss_legendre() -> tuple[np.ndarray, np.ndarray]:
    """(nodes on s in [0, 1], weights on [-1, 1]) of the 160-point Gauss-Legendre rule (computed on first use)."""
    nodes, weights = np.polynomial.legendre.leggauss(_GL_POINTS)
    return 0.5 * (nodes + 1.0), weights


def time_of_flight(p: RobotParameters, vy_com: float) -> float:
    """T = 2 v_y / g [s]: the centre of mass back at its take-off height (Section 2.2)."""
    return 2.0 * vy_com / p.g


def dynamic_phase_bounds(p: RobotParameters, p_theta1: float, T: float) -> tuple[float, float]:
    """(p_min, p_max): bounds of the dynamic phase, cos theta2 replaced by -1 and +1 in Eq. 5, times T."""
    lo = p.c1 * p_theta1 * T / (p.c2 + p.c3 + 2.0 * p.c4)
    hi = p.c1 * p_theta1 * T / (p.c2 + p.c3 - 2.0 * p.c4)
    return (min(lo, hi), max(lo, hi))


@dataclass(frozen=True)
class DriftCancellation:
    """A solution of Eq. 6: rotate theta2 by -2 pi n; the dynamic phase must equal ``target``."""

    n: int
    j: int  # theta1 changes by 2 pi j

    def dynamic_phase(self, psi_g: float) -> float:
        """D = n psi_g + 2 pi j, the dynamic phase that cancels the drift."""
        return self.n * psi_g + TWO_PI * self.j


#: At most this many j per n in `drift_cancellations`: those whose target is nearest the middle of U.
#: U's width is about 0.2 p_theta1 T rad at the paper's robot, so a take-off has one or two today; a
#: violent one (p_theta1 T ~ 1e9) would otherwise list ~1e8 per n.
MAX_J_PER_N = 4


def drift_cancellations(
    psi_g: float, U: tuple[float, float], n_max: int, max_j: int = MAX_J_PER_N,
) -> list[DriftCancellation]:
    """The (n, j) with |n| <= n_max and n psi_g + 2 pi j in the open set U (Eq. 6), smallest |n| first.

    For each n the values j are ordered by distance of the target from the middle of U, and only
    the first ``max_j`` are kept: the j are taken outward from the one nearest the middle, so the
    work does not grow with U's width.
    """
    lo, hi = U
    mid = 0.5 * (lo + hi)
    out: list[DriftCancellation] = []
    for n in sorted(range(-n_max, n_max + 1), key=lambda k: (abs(k), -k)):
        base = n * psi_g
        j_lo = math.floor((lo - base) / TWO_PI) + 1
        j_hi = math.ceil((hi - base) / TWO_PI) - 1
        # the max_j nearest the middle lie within max_j of the nearest one; a contiguous window of
        # the j range, sorted stably as the whole range would be, gives the whole range's first max_j
        j_mid = round((mid - base) / TWO_PI)
        window = range(max(j_lo, j_mid - max_j), min(j_hi, j_mid + max_j) + 1)
        js = [j for j in window if lo < base + TWO_PI * j < hi]
        js.sort(key=lambda j: abs(base + TWO_PI * j - mid))
        out.extend(DriftCancellation(n, j) for j in js[:max_j])
    return out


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


def _bump(k: int, order0: int = 2) -> np.ndarray:
    """s^order0 (1 - s)^2 s^k = s^m - 2 s^(m+1) + s^(m+2), m = order0 + k: zero value and slope at both ends."""
    b = np.zeros(order0 + k + 3)
    b[order0 + k:] = (1.0, -2.0, 1.0)
    return b


def _coefficients(poly: np.ndarray | Polynomial) -> np.ndarray:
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

    A planned flight has two phases: the plan's polynomial up to the planned landing t_takeoff + T
    (`FlightPlan.polynomial`) and, after it, its extension (`FlightPlan.extension`), the line with
    the plan's end value and rate (a late touchdown is then tracked sensibly). theta2_d'' jumps
    between them, so the switch is not a branch on s, which rounding would decide differently for
    the integrator's stages at s = 1 (and in the compiled and the reference path): the hop
    controller schedules it as a law change (`HopController.next_law_change`), and the integrator
    ends its interval exactly there.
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


@dataclass(frozen=True)
class FlightPlan:
    """The planned flight: when it started, how long it lasts and theta2_d(t).

    All angles in rad, times in s, p_theta1 in kg m^2/s. ``coefficients`` are the bump
    coefficients c_k of the module docstring; ``power_coefficients`` are theta2_d's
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
        c0, c1, _ = self._reversed
        if s < 0.0:
            rate = _horner(c1, 0.0) / self.T
            return _horner(c0, 0.0) + rate * s * self.T, rate, 0.0
        return self.polynomial.theta2_d(t)

    @cached_property
    def _reversed(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """theta2_d and its first two s-derivatives, highest power first."""
        return self.polynomial._reversed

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
        c0, c1, _ = self._reversed
        value, slope = _horner(c0, 1.0), _horner(c1, 1.0)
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


def _theta2_polynomial(
    theta2_0: float, dtheta2_0: float, n: int, T: float, coeffs: np.ndarray, ddtheta2_0: float | None = None
) -> np.ndarray:
    """theta2_d's power coefficients in s = tau / T (see the module docstring)."""
    end = theta2_0 - TWO_PI * n
    if ddtheta2_0 is None:
        base, order0 = _hermite(theta2_0, dtheta2_0, end, dtheta2_0, T), 2
    else:
        base, order0 = _quartic(theta2_0, dtheta2_0, ddtheta2_0, end, dtheta2_0, T), 3
    a = np.zeros(max(base.size, order0 + len(coeffs) + 2))
    a[:base.size] = base
    for k, c in enumerate(coeffs):
        b = _bump(k, order0)
        a[:b.size] += c * b
    return a


def _dynamic_phase(p: RobotParameters, p_theta1: float, T: float, poly: np.ndarray) -> float:
    """D = int_0^T c1 p / (c2 + c3 - 2 c4 cos theta2_d) dt by Gauss-Legendre quadrature (Eq. 6)."""
    nodes, weights = _gauss_legendre()
    den = p.c2 + p.c3 - 2.0 * p.c4 * np.cos(polyval(nodes, poly))
    return 0.5 * T * float(np.sum(weights * p.c1 * p_theta1 / den))


class _DynamicPhaseAlongBump:
    """D(c) of Eq. 6 as a function of the first bump coefficient c, the others held, at one take-off and n.

    theta2_d at the Gauss-Legendre nodes is affine in c, fixed + c bump, and both node vectors
    are evaluated once; D is then one array expression, for a scalar c or a whole grid of them.
    """

    def __init__(self, p: RobotParameters, p_theta1: float, T: float, at_zero: np.ndarray, bump: np.ndarray):
        nodes, weights = _gauss_legendre()
        self.fixed = polyval(nodes, at_zero)
        self.bump = polyval(nodes, bump)
        self.numerator = weights * p.c1 * p_theta1
        self.a, self.b, self.half_T = p.c2 + p.c3, 2.0 * p.c4, 0.5 * T

    def __call__(self, c: float | np.ndarray) -> float | np.ndarray:
        x = np.multiply.outer(c, self.bump)  # in place below: the scan's array is 1201 x 160
        x += self.fixed
        np.cos(x, out=x)
        x *= -self.b
        x += self.a  # c2 + c3 - 2 c4 cos theta2_d
        np.divide(self.numerator, x, out=x)
        return self.half_T * x.sum(axis=-1)


def _predicted_angles(
    p: RobotParameters, poly: np.ndarray, T: float, p_theta1: float, theta1_0: float, samples: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(tau, theta1, theta2, dtheta1, dtheta2) along a plan: theta2 from it, theta1 from Eq. 5."""
    coef = _coefficients(poly)
    s = np.linspace(0.0, 1.0, samples)
    tau = s * T
    th2 = polyval(s, coef)
    dth2 = polyval(s, polyder(coef)) / T
    rate = eq5_rates(p, p_theta1, th2, dth2)
    th1 = theta1_0 + _cumulative_simpson(rate, T / (samples - 1))
    return tau, th1, th2, rate, dth2


def _cumulative_simpson(f: np.ndarray, h: float) -> np.ndarray:
    """Cumulative integral of samples f at spacing h from 0, by Simpson's rule on each pair of intervals.

    The interval from x_i to x_i+1 is integrated with the parabola through the samples of its pair
    (as `scipy.integrate.cumulative_simpson` does, without its generality); an odd sample count
    is needed, otherwise scipy's is used.
    """
    if f.size % 2 == 0 or f.size < 3:
        from scipy.integrate import cumulative_simpson  # rare; imported here (0.3 s) to keep `build` light

        return cumulative_simpson(f, dx=h, initial=0.0)
    f0, f1, f2 = f[:-2:2], f[1:-1:2], f[2::2]
    pieces = np.empty(f.size)
    pieces[0] = 0.0
    pieces[1::2] = h / 12.0 * (5.0 * f0 + 8.0 * f1 - f2)
    pieces[2::2] = h / 12.0 * (-f0 + 8.0 * f1 + 5.0 * f2)
    return np.cumsum(pieces)


def predicted_motion(
    p: RobotParameters, plan_poly: np.ndarray | Polynomial, plan_T: float, p_theta1: float, theta1_0: float,
    com0: tuple[float, float], vcom0: tuple[float, float], samples: int = 401,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau, theta1, heights (3, N)) predicted along a theta2 plan: Eq. 5 and the ballistic COM.

    ``plan_poly`` is theta2_d's power coefficients in s (or a `Polynomial`).
    """
    tau, th1, th2, _, _ = _predicted_angles(p, plan_poly, plan_T, p_theta1, theta1_0, samples)
    zeros = np.zeros_like(tau)
    r = positions(p, np.array([zeros, zeros, th1, th2]))
    y_com = com0[1] + vcom0[1] * tau - 0.5 * p.g * tau**2
    hts = np.array([y_com + (m[1] - r.com[1]) for m in (r.foot, r.joint, r.tip)])
    return tau, th1, hts


def predicted_torque(
    p: RobotParameters, poly: np.ndarray | Polynomial, T: float, p_theta1: float, theta1_0: float,
    samples: int = 201,
) -> np.ndarray:
    """Joint torque [N m] that tracks the plan exactly, along the predicted flight (inverse dynamics).

    Relative to the centre of mass (whose ballistic motion does not enter) the flight is the
    Lagrangian of Eq. 5, L = (den theta1'^2 + 2 (c3 - c4 cos theta2) theta1' theta2' + c3 theta2'^2) / (2 c1)
    with den = c2 + c3 - 2 c4 cos theta2. Its theta2 equation gives the torque

        u = ((c3 - c4 cos theta2) theta1'' + c3 theta2'' - c4 sin theta2 theta1'^2) / c1,

    and the conservation of p_theta1 (the theta1 equation) gives theta1''. Evaluated at the
    predicted angles and rates (theta1 from Eq. 5) for all samples at once; it equals the
    inverse of `flight_joint_response` (a test checks this).
    """
    tau, _, th2, w1, w2 = _predicted_angles(p, poly, T, p_theta1, theta1_0, samples)
    a2 = polyval(tau / T, polyder(_coefficients(poly), 2)) / T**2
    cos2, sin2 = np.cos(th2), np.sin(th2)
    den = p.c2 + p.c3 - 2.0 * p.c4 * cos2
    coupling = p.c3 - p.c4 * cos2
    a1 = -(2.0 * p.c4 * sin2 * w1 * w2 + coupling * a2 + p.c4 * sin2 * w2**2) / den
    return (coupling * a1 + p.c3 * a2 - p.c4 * sin2 * w1**2) / p.c1


#: Samples of the predicted flight used for clearance checks.
_CLEARANCE_SAMPLES = 401
#: Slack on the foot's predicted height near take-off and landing, where it is at the ground [m]
#: (the prediction integrates Eq. 5 by cumulative Simpson, accurate to ~1e-10 m here).
_FOOT_SLACK = 1e-8
_CLEARANCE_S = np.linspace(0.0, 1.0, _CLEARANCE_SAMPLES)
_FOOT_TAPER = (4.0 * _CLEARANCE_S * (1.0 - _CLEARANCE_S)) ** 3


def interior_minima(h: np.ndarray) -> np.ndarray:
    """Values of the interior local minima of a sampled curve (its end points excluded)."""
    inner = (h[1:-1] <= h[:-2]) & (h[1:-1] < h[2:])
    return h[1:-1][inner]


def clearance_margins(
    p: RobotParameters, poly: np.ndarray | Polynomial, T: float, p_theta1: float, theta1_0: float,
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
    foot, joint, tip = hts
    cons = np.concatenate([foot - margin * _FOOT_TAPER + _FOOT_SLACK, joint - margin, tip - margin])
    lows = interior_minima(foot)
    clearance = float(min(joint.min(), tip.min(), lows.min() if lows.size else np.inf))
    return cons, clearance


def effort(poly: np.ndarray | Polynomial, T: float) -> float:
    """Integral of theta2_d''(t)^2 over the flight [rad^2/s^3], exact for the polynomial in s = t/T.

    With theta2_d'' = sum_i d_i s^i / T^2: int_0^T theta2_d''^2 dt = sum_ij d_i d_j / (i + j + 1) / T^3.
    """
    d = polyder(_coefficients(poly), 2)
    i = np.arange(d.size)
    return float(d @ (1.0 / (i[:, None] + i[None, :] + 1.0)) @ d) / T**3


@lru_cache(maxsize=32)
def _psi_g_quadrature(p: RobotParameters) -> float:
    """`geometric_phase_quadrature`, once per robot (it depends on the parameters only)."""
    return geometric_phase_quadrature(p)


class _EffortQuadratic:
    """effort(base + B c, T) = c^T H c + 2 g^T c + e0 [rad^2/s^3], exactly: theta2_d'' is affine in c.

    ``base`` holds theta2_d's power coefficients at c = 0 and the columns of ``B`` the bumps'. With
    d0, dB their second s-derivatives and Q_ij = 1 / (i + j + 1) / T^3 (as in `effort`):
    H = dB^T Q dB (positive definite, the bumps being independent), g = dB^T Q d0, e0 = d0^T Q d0.
    """

    def __init__(self, base: np.ndarray, B: np.ndarray, T: float):
        d0, dB = polyder(base, 2), polyder(B, 2, axis=0)
        i = np.arange(d0.size)
        gram = 1.0 / (i[:, None] + i[None, :] + 1.0) / T**3
        self.H = dB.T @ gram @ dB
        self.g = dB.T @ gram @ d0
        self.e0 = float(d0 @ gram @ d0)

    def __call__(self, c: np.ndarray) -> np.ndarray:
        """Effort at c, or at each row of a (..., k) array of them."""
        return np.einsum("...i,ij,...j->...", c, self.H, c) + 2.0 * (c @ self.g) + self.e0

    def gradient(self, c: np.ndarray) -> np.ndarray:
        return 2.0 * (self.H @ c + self.g)


class _DynamicPhaseWithGradient:
    """D(c) of Eq. 6 and its gradient: theta2_d at the Gauss-Legendre nodes is fixed + Phi^T c.

    D = T/2 sum_i w_i c1 p / (a - b cos theta_i), a = c2 + c3, b = 2 c4, so
    dD/dc = -T/2 sum_i w_i c1 p b sin theta_i / (a - b cos theta_i)^2 Phi_i.
    """

    def __init__(self, p: RobotParameters, p_theta1: float, T: float, base: np.ndarray, B: np.ndarray):
        nodes, weights = _gauss_legendre()
        self.fixed = polyval(nodes, base)
        self.Phi = polyval(nodes, B)  # (k, nodes)
        self.numerator = weights * p.c1 * p_theta1
        self.a, self.b, self.half_T = p.c2 + p.c3, 2.0 * p.c4, 0.5 * T

    def __call__(self, c: np.ndarray) -> float:
        den = self.a - self.b * np.cos(self.fixed + c @ self.Phi)
        return self.half_T * float(np.sum(self.numerator / den))

    def gradient(self, c: np.ndarray) -> np.ndarray:
        th = self.fixed + c @ self.Phi
        den = self.a - self.b * np.cos(th)
        return -self.half_T * self.Phi @ (self.numerator * self.b * np.sin(th) / den**2)

    def along_first(self, e: np.ndarray, x: np.ndarray) -> np.ndarray:
        """D at c = (x_j, e_g) for rows e_g of ``e`` (G, k - 1) and each x_j of ``x`` (G, X): (G, X)."""
        th = (self.fixed + e @ self.Phi[1:])[:, None, :] + x[:, :, None] * self.Phi[0]
        np.cos(th, out=th)
        th *= -self.b
        th += self.a
        np.divide(self.numerator, th, out=th)
        return self.half_T * th.sum(axis=-1)


def _interior_minima_index(h: np.ndarray) -> np.ndarray:
    """Indices of the interior local minima of a sampled curve, as `interior_minima` finds them."""
    return np.flatnonzero((h[1:-1] <= h[:-2]) & (h[1:-1] < h[2:])) + 1


class _ClearanceWithJacobian:
    """`clearance_margins`' three constraint curves (foot, joint, tip) and their Jacobians in c.

    theta1 comes from Eq. 5 by cumulative Simpson, so d theta1 / dc is the cumulative Simpson
    integral of d rate / d theta2 Phi + d rate / d theta2' Phi'; the heights relative to the foot
    are y_joint = l1 cos theta1, y_tip = y_joint - l2 cos(theta1 + theta2), and the foot is the
    ballistic COM height minus the COM's height relative to the foot.
    """

    #: Interior minima of each curve handed to the optimiser (the lowest; fewer are padded).
    PER_CURVE = 4

    def __init__(self, p: RobotParameters, base: np.ndarray, B: np.ndarray, T: float, p_theta1: float,
                 theta1_0: float, com0: tuple[float, float], vcom0: tuple[float, float], margin: float):
        s = _CLEARANCE_S
        tau = s * T
        self.p, self.T, self.p_theta1, self.theta1_0 = p, T, p_theta1, theta1_0
        self.th2_0, self.dth2_0 = polyval(s, base), polyval(s, polyder(base)) / T
        self.Phi, self.dPhi = polyval(s, B), polyval(s, polyder(B, axis=0)) / T  # (k, N)
        self.y_com = com0[1] + vcom0[1] * tau - 0.5 * p.g * tau**2
        self.floor = np.array([margin * _FOOT_TAPER - _FOOT_SLACK, np.full(s.size, margin), np.full(s.size, margin)])
        self.h = T / (s.size - 1)

    def curves(self, c: np.ndarray, jacobian: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """(3, N) heights minus their bounds (>= 0 when clear) and, optionally, their (3, N, k) Jacobian."""
        p = self.p
        th2 = self.th2_0 + c @ self.Phi
        dth2 = self.dth2_0 + c @ self.dPhi
        cos2, sin2 = np.cos(th2), np.sin(th2)
        den = p.c2 + p.c3 - 2.0 * p.c4 * cos2
        rate = (p.c1 * self.p_theta1 + (p.c4 * cos2 - p.c3) * dth2) / den
        th1 = self.theta1_0 + _cumulative_simpson(rate, self.h)
        s1, s12 = np.sin(th1), np.sin(th1 + th2)
        yj = p.l1 * np.cos(th1)
        yt = yj - p.l2 * np.cos(th1 + th2)
        m2, m3 = p.m2 / p.total_mass, p.m3 / p.total_mass
        foot = self.y_com - (m2 * yj + m3 * yt)
        G = np.array([foot, foot + yj, foot + yt]) - self.floor
        if not jacobian:
            return G, None
        d_rate = ((-p.c4 * sin2 * dth2 - 2.0 * p.c4 * sin2 * rate) / den) * self.Phi \
            + ((p.c4 * cos2 - p.c3) / den) * self.dPhi  # (k, N)
        d_th1 = np.array([_cumulative_simpson(row, self.h) for row in d_rate])
        d_th2 = self.Phi
        dyj = -p.l1 * s1 * d_th1
        dyt = dyj + p.l2 * s12 * (d_th1 + d_th2)
        d_foot = -(m2 * dyj + m3 * dyt)
        J = np.array([d_foot, d_foot + dyj, d_foot + dyt]).transpose(0, 2, 1)  # (3, N, k)
        return G, J

    def reduced(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The curves' lowest interior minima (PER_CURVE each, padded with an inactive 1 m) and their Jacobian."""
        G, J = self.curves(c, jacobian=True)
        m = self.PER_CURVE
        vals, rows = np.ones(3 * m), np.zeros((3 * m, c.size))
        for i in range(3):
            idx = _interior_minima_index(G[i])
            idx = idx[np.argsort(G[i, idx])[:m]]
            vals[i * m:i * m + idx.size] = G[i, idx]
            rows[i * m:i * m + idx.size] = J[i, idx]
        return vals, rows


#: The multi-start grid over the extra coefficients: points per (whitened) axis, by the number of
#: coefficients, and points along the first coefficient at each of them.
_GRID_PER_AXIS = {2: 41, 3: 13, 4: 7}
_GRID_ALONG_FIRST = 161
#: Distinct grid starts polished by SLSQP.
_STARTS = 4


def _grid_starts(E: _EffortQuadratic, D: _DynamicPhaseWithGradient, clear: _ClearanceWithJacobian,
                 target: float, bound: float) -> list[np.ndarray]:
    """Starts for SLSQP: solutions of D(c) = target of least effort on a grid over the region effort < bound.

    The region is an ellipsoid (the effort is a positive-definite quadratic). Over its shadow on the
    extra coefficients (c_1, ...) -- again an ellipsoid, of the Schur complement S -- a grid is laid
    in coordinates u with (e - e_c)^T S (e - e_c) = |u|^2; at each grid point the first coefficient
    is scanned over the chord of the region and the sign changes of D - target are located by linear
    interpolation. The lowest-effort ones that clear the ground, at least two grid steps apart in the
    effort's own metric, are returned (at most `_STARTS`).
    """
    H, g, k = E.H, E.g, E.g.size
    h00, h0e, g0 = H[0, 0], H[0, 1:], g[0]
    S = H[1:, 1:] - np.outer(h0e, h0e) / h00
    q = g[1:] - h0e * g0 / h00
    e_c = -np.linalg.solve(S, q)
    rho = bound - (E.e0 - g0 * g0 / h00 + q @ e_c)
    if not rho > 0.0:
        return []
    n = _GRID_PER_AXIS[k]
    r = math.sqrt(rho)
    axis = np.linspace(-r, r, n)
    u = np.stack(np.meshgrid(*[axis] * (k - 1), indexing="ij"), axis=-1).reshape(-1, k - 1)
    u = u[np.einsum("ij,ij->i", u, u) < rho]
    e = e_c + np.linalg.solve(np.linalg.cholesky(S).T, u.T).T
    x_mid = -(e @ h0e + g0) / h00
    half = np.sqrt(np.maximum(rho - np.einsum("ij,ij->i", u, u), 0.0) / h00)
    x = x_mid[:, None] + half[:, None] * np.linspace(-1.0, 1.0, _GRID_ALONG_FIRST)
    d = D.along_first(e, x) - target
    gi, xi = np.nonzero((np.sign(d[:, :-1]) * np.sign(d[:, 1:]) <= 0) & (d[:, :-1] != d[:, 1:]))
    d0, d1 = d[gi, xi], d[gi, xi + 1]
    roots = x[gi, xi] - d0 * (x[gi, xi + 1] - x[gi, xi]) / (d1 - d0)
    cands = np.column_stack([roots, e[gi]])
    efforts = E(cands)
    order = np.argsort(efforts)
    whiten = np.linalg.cholesky(E.H).T  # c^T H c = |whiten c|^2
    spacing = 2.0 * (2.0 * r / (n - 1))
    starts: list[np.ndarray] = []
    for i in order[:100]:
        if efforts[i] >= bound or len(starts) == _STARTS:
            break
        c = cands[i]
        if any(np.linalg.norm(whiten @ (c - s)) < spacing for s in starts):
            continue
        G = clear.curves(c)[0]  # off D = target by the interpolation: its end points are not checked
        if all(curve[_interior_minima_index(curve)].min(initial=np.inf) >= 0.0 for curve in G):
            starts.append(c)
    return starts


def _minimise_effort(
    p: RobotParameters, make_poly, order0: int, k: int, target: float, margin: float, T: float,
    p_theta1: float, theta1_0: float, com0: tuple[float, float], vcom0: tuple[float, float],
    bound: float, seeds: list[np.ndarray],
) -> list[tuple[float, float, np.ndarray]]:
    """Least-effort k bump coefficients with D(c) = target and every predicted height >= margin.

    The effort is a positive-definite quadratic in c (`_EffortQuadratic`), so a plan better than
    ``bound`` [rad^2/s^3] (the best known) lies in an ellipsoid; SLSQP is started from the
    ``seeds`` and from `_grid_starts` over that ellipsoid, with the exact gradients of the effort and
    of D (Eq. 6) and, for the clearance, the lowest interior minima of the predicted heights'
    margins with their Jacobians (`_ClearanceWithJacobian`). Each optimum then has D met to
    rounding by Newton steps in c_0 and is kept when the planner's own checks (`_dynamic_phase`,
    `clearance_margins` on every sample) accept it.

    Returns the distinct accepted optima as (effort, clearance, c), possibly none.
    """
    from scipy.optimize import minimize

    base = make_poly(np.zeros(k))
    B = np.zeros((base.size, k))
    for i in range(k):
        b = _bump(i, order0)
        B[:b.size, i] = b
    E = _EffortQuadratic(base, B, T)
    D = _DynamicPhaseWithGradient(p, p_theta1, T, base, B)
    clear = _ClearanceWithJacobian(p, base, B, T, p_theta1, theta1_0, com0, vcom0, margin)
    memo: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def reduced(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = c.tobytes()
        if key not in memo:
            memo.clear()
            memo[key] = clear.reduced(c)
        return memo[key]

    constraints = [
        {"type": "eq", "fun": lambda c: D(c) - target, "jac": lambda c: D.gradient(c)[None, :]},
        {"type": "ineq", "fun": lambda c: reduced(c)[0], "jac": lambda c: reduced(c)[1]},
    ]
    scale = 1.0 / max(bound, 1e-300)
    out = []
    for c0 in list(seeds) + _grid_starts(E, D, clear, target, bound):
        res = minimize(lambda c: scale * E(c), np.asarray(c0, float), jac=lambda c: scale * E.gradient(c),
                       method="SLSQP", constraints=constraints, options={"maxiter": 100, "ftol": 1e-12})
        c = np.array(res.x, dtype=float)
        for _ in range(3):  # D = target to rounding, along c_0
            slope = D.gradient(c)[0]
            if slope == 0.0:
                break
            c[0] -= (D(c) - target) / slope
        poly = make_poly(c)
        cons, clearance = clearance_margins(p, poly, T, p_theta1, theta1_0, com0, vcom0, margin)
        accepted = abs(_dynamic_phase(p, p_theta1, T, poly) - target) <= 1e-9 and cons.min() >= -1e-9
        if accepted and not any(np.allclose(c, other, rtol=1e-7, atol=1e-9) for _, _, other in out):
            out.append((effort(poly, T), clearance, c))
    return out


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
    s^k b(s) are added (b as in the module docstring) and `_minimise_effort` lowers the effort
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
    bump0 = _bump(0, order0)
    scans: dict[int, tuple[_DynamicPhaseAlongBump, np.ndarray]] = {}  # n -> (D(c), D on the scan)
    tried = []
    torque_bound = False  # some plan cleared the ground but needed more than max_torque
    for cand in candidates:
        target = cand.dynamic_phase(psi_g)

        def make_poly(c: np.ndarray, n: int = cand.n) -> np.ndarray:
            return _theta2_polynomial(th2_0, w2_0, n, T, c, ddtheta2_0)

        if cand.n not in scans:
            phase = _DynamicPhaseAlongBump(p, p_theta1, T, make_poly(np.r_[0.0, extra]), bump0)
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
            feasible += _minimise_effort(p, make_poly, order0, coefficients, target, min_clearance, T,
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


@dataclass(frozen=True)
class ComputedTorque:
    """Computed-torque tracking of theta2_d in flight: e'' + alpha1 e' + alpha2 e = 0 (Section 2.2).

    The flight dynamics are affine in u, theta2'' = f(x) + g(x) u; the torque
    u = (theta2_d'' - alpha1 e' - alpha2 e - f) / g linearizes the joint's error dynamics.
    Defaults alpha1 = 10, alpha2 = 25 put both error poles at -5 1/s.
    """

    alpha1: float = 10.0
    alpha2: float = 25.0
    torque_limit: float | None = None

    def torque(self, p: RobotParameters, plan: FlightPlan | TrackedPolynomial, t: float, state: np.ndarray) -> float:
        """Joint torque [N m] tracking ``plan.theta2_d(t)``, saturated at ``torque_limit`` when one is set.

        The hop controller passes the phase in force (`FlightPlan.polynomial` or `FlightPlan.extension`).
        """
        f, g = flight_joint_response(p, state)
        th, dth, ddth = plan.theta2_d(t)
        e, de = state[3] - th, state[7] - dth
        u = (ddth - self.alpha1 * de - self.alpha2 * e - f) / g
        if self.torque_limit is not None:
            u = min(max(u, -self.torque_limit), self.torque_limit)
        return u
