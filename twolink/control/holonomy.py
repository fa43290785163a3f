"""Drift cancellation by holonomy (Section 2.2, Eqs. 5-6): the dynamic phase, its bounds and Eq. 6's solutions.

In flight the angular momentum about the centre of mass, the paper's p_theta1, is
conserved, and Eq. 5 splits the change of theta1 into a dynamic phase (depends on how
theta2 moves in time) and a geometric phase psi_g (depends only on the change of theta2;
`twolink.model.dynamics.geometric_phase`). Rotating theta2 by -2 pi n adds -n psi_g; the
drift is cancelled when the dynamic phase D equals n psi_g modulo 2 pi (Eq. 6), and then
theta1 changes by a multiple of 2 pi.

This module owns the time of flight, the bounds U = (p_min, p_max) of D, the solutions
(n, j) of Eq. 6, and D itself for a leg motion theta2_d (`twolink.control.leg_motion`) by
Gauss-Legendre quadrature, with its gradient in the motion's bump coefficients.

References
----------
.. [1] Paper Section 2.2, Eqs. 5 and 6.
.. [2] J. E. Marsden, R. Montgomery, T. Ratiu, "Reduction, symmetry and phases in
       mechanics" (geometric and dynamic phases).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.polynomial.polynomial import polyval

from ..model.parameters import RobotParameters

__all__ = [
    "TWO_PI", "MAX_J_PER_N", "DriftCancellation", "DynamicPhaseAlongBump", "DynamicPhaseWithGradient",
    "drift_cancellations", "dynamic_phase", "dynamic_phase_bounds", "time_of_flight",
]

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


def dynamic_phase(p: RobotParameters, p_theta1: float, T: float, poly: np.ndarray) -> float:
    """D = int_0^T c1 p / (c2 + c3 - 2 c4 cos theta2_d) dt by Gauss-Legendre quadrature (Eq. 6)."""
    nodes, weights = _gauss_legendre()
    den = p.c2 + p.c3 - 2.0 * p.c4 * np.cos(polyval(nodes, poly))
    return 0.5 * T * float(np.sum(weights * p.c1 * p_theta1 / den))


class DynamicPhaseAlongBump:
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


class DynamicPhaseWithGradient:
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
