"""An independent search for the flight planner's least-effort plan (test material, not a test).

Everything the planner computes is recomputed here by other means: the take-off momentum and
COM from the point kinematics, psi_g by adaptive quadrature, the dynamic phase by a 200-node
Gauss-Legendre rule (the planner uses 160), theta1 along the plan by trapezoids of Eq. 5 (the
planner: cumulative Simpson), the effort by quadrature of theta2_d''^2 (the planner: the exact
polynomial integral), and the roots on a grid ten times finer than the planner's. Only the
family of leg motions (`_theta2_polynomial`) is shared: it defines the problem.
"""

from __future__ import annotations

import math
import numpy as np
from numpy.polynomial import Polynomial
from scipy.integrate import quad
from scipy.optimize import brentq

from helpers import point_kinematics
from twolink.control.leg_motion import theta2_polynomial as _family

TWO_PI = 2 * math.pi


def _theta2_polynomial(*args) -> Polynomial:
    """The planner's family of leg motions as a Polynomial in s (it returns power coefficients)."""
    return Polynomial(_family(*args))


def takeoff_quantities(p, s0):
    """(p_theta1, com, vcom, T) at take-off, from the point kinematics."""
    rs, vs = point_kinematics(p, s0)
    ms = np.array([p.m1, p.m2, p.m3])
    com = sum(m * r for m, r in zip(ms, rs)) / ms.sum()
    vcom = sum(m * v for m, v in zip(ms, vs)) / ms.sum()
    L = sum(m * ((r - com)[0] * (v - vcom)[1] - (r - com)[1] * (v - vcom)[0]) for m, r, v in zip(ms, rs, vs))
    return float(L), com, vcom, 2.0 * vcom[1] / p.g


def eq5_denominator(p, th2):
    return p.c2 + p.c3 - 2.0 * p.c4 * np.cos(th2)


def geometric_phase_by_quadrature(p):
    return quad(lambda th: (p.c4 * math.cos(th) - p.c3) / eq5_denominator(p, th), 0.0, TWO_PI,
                epsabs=1e-13, epsrel=1e-13)[0]


NODES, WEIGHTS = np.polynomial.legendre.leggauss(200)
S = 0.5 * (NODES + 1.0)


def dynamic_phase(p, L, T, th2_at_nodes):
    """int_0^T c1 L / den(theta2) dt, Gauss-Legendre with 200 nodes (rows: one per plan)."""
    return 0.5 * T * np.sum(WEIGHTS * p.c1 * L / eq5_denominator(p, th2_at_nodes), axis=-1)


def clears(p, poly, T, L, th1_0, com, vcom, margin, samples=2001):
    """Predicted heights along the plan (theta1 from Eq. 5 by trapezoids, COM ballistic) above
    margin: joint and tip always, the foot above margin (4 s (1 - s))^3."""
    s = np.linspace(0.0, 1.0, samples)
    tau = s * T
    th2 = poly(s)
    dth2 = poly.deriv()(s) / T
    den = eq5_denominator(p, th2)
    rate = (p.c1 * L + (p.c4 * np.cos(th2) - p.c3) * dth2) / den
    th1 = th1_0 + np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(tau))])
    # heights relative to the foot, then shifted so the COM follows its parabola
    yj = p.l1 * np.cos(th1)
    yt = yj - p.l2 * np.cos(th1 + th2)
    ycom_rel = (p.m2 * yj + p.m3 * yt) / p.total_mass
    ycom = com[1] + vcom[1] * tau - 0.5 * p.g * tau**2
    foot = ycom - ycom_rel
    ok = (np.all(foot - margin * (4 * s * (1 - s)) ** 3 >= -2e-6)
          and np.all(foot + yj >= margin - 2e-6) and np.all(foot + yt >= margin - 2e-6))
    return ok


def effort_by_quadrature(poly, T):
    acc = poly.deriv(2)(S) / T**2
    return 0.5 * T * float(np.sum(WEIGHTS * acc**2))


def brute_force_plan(p, s0, n_max=3, margin=0.01, grid=np.linspace(-600, 600, 12001), extra=()):
    """Every feasible root (n, j, c, effort) for the planner's one-bump family, found on a grid ten
    times finer than the planner's; the expected choice is the least effort of the first (n, j)
    in the planner's documented order (smallest |n| first, then +n, then j nearest mid-U)."""
    L, com, vcom, T = takeoff_quantities(p, s0)
    psi = geometric_phase_by_quadrature(p)
    lo = p.c1 * L * T / (p.c2 + p.c3 + 2 * p.c4)
    hi = p.c1 * L * T / (p.c2 + p.c3 - 2 * p.c4)
    lo, hi = min(lo, hi), max(lo, hi)
    th1_0, th2_0, w2_0 = s0[2], s0[3], s0[7]
    cands = sorted(((n, j) for n in range(-n_max, n_max + 1) for j in range(-20, 21)
                    if lo < n * psi + TWO_PI * j < hi),
                   key=lambda nj: (abs(nj[0]), -nj[0], abs(nj[0] * psi + TWO_PI * nj[1] - 0.5 * (lo + hi))))
    found = []
    for n, j in cands:
        target = n * psi + TWO_PI * j
        base = _theta2_polynomial(th2_0, w2_0, n, T, np.zeros(1 + len(extra)))
        bump = _theta2_polynomial(th2_0, w2_0, n, T, np.r_[1.0, np.zeros(len(extra))]) - base
        fixed = _theta2_polynomial(th2_0, w2_0, n, T, np.r_[0.0, extra]) if len(extra) else base
        D = dynamic_phase(p, L, T, fixed(S)[None, :] + grid[:, None] * bump(S)[None, :]) - target
        roots = []
        for i in np.nonzero(np.sign(D[:-1]) * np.sign(D[1:]) <= 0)[0]:
            f = lambda c: float(dynamic_phase(p, L, T, fixed(S) + c * bump(S))) - target
            roots.append(brentq(f, grid[i], grid[i + 1], xtol=1e-12))
        for c in roots:
            poly = fixed + c * bump
            if clears(p, poly, T, L, th1_0, com, vcom, margin):
                found.append((n, j, c, effort_by_quadrature(poly, T)))
    return found, (lo, hi), psi, T
