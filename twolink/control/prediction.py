"""The flight a leg-motion plan predicts (Eq. 5): angles, mass heights, ground clearance and the exact tracking torque.

Given theta2_d (`twolink.control.leg_motion`), theta1 follows from the conservation of p_theta1
(Eq. 5, integrated by cumulative Simpson) and the centre of mass moves ballistically, so the
heights of the foot, joint and tip over the flight, the clearance constraints a plan must meet
(`clearance_margins`, with their Jacobian in the bump coefficients for the optimiser,
`ClearanceWithJacobian`) and the torque of exact tracking (`predicted_torque`) are known before
the flight starts.
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import Polynomial
from numpy.polynomial.polynomial import polyder, polyval

from ..model.dynamics import eq5_rates
from ..model.kinematics import positions
from ..model.parameters import RobotParameters
from .leg_motion import as_power_coefficients

__all__ = ["ClearanceWithJacobian", "clearance_margins", "interior_minima", "interior_minima_index",
           "predicted_motion", "predicted_torque"]

def _predicted_angles(
    p: RobotParameters, poly: np.ndarray, T: float, p_theta1: float, theta1_0: float, samples: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(tau, theta1, theta2, dtheta1, dtheta2) along a plan: theta2 from it, theta1 from Eq. 5."""
    coef = as_power_coefficients(poly)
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
    a2 = polyval(tau / T, polyder(as_power_coefficients(poly), 2)) / T**2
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


def interior_minima_index(h: np.ndarray) -> np.ndarray:
    """Indices of the interior local minima of a sampled curve, as `interior_minima` finds them."""
    return np.flatnonzero((h[1:-1] <= h[:-2]) & (h[1:-1] < h[2:])) + 1


class ClearanceWithJacobian:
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
            idx = interior_minima_index(G[i])
            idx = idx[np.argsort(G[i, idx])[:m]]
            vals[i * m:i * m + idx.size] = G[i, idx]
            rows[i * m:i * m + idx.size] = J[i, idx]
        return vals, rows
