"""Lagrangian dynamics of the free two-link robot (closed form, compiled with numba; SI units).

Equations of motion in generalized coordinates q = (x, y, theta1, theta2):

    M(q) q'' + h(q, q') = S u + J_foot^T F,

with S = (0, 0, 0, 1) (the joint torque u acts on theta2), J_foot = [I_2, 0] and
F = (Fx, Fy) the ground reaction force on the foot. ``h`` collects the Coriolis,
centrifugal and gravity terms.

References
----------
.. [1] Paper Section 2; coordinate conventions in ``shared/notes/model.md``.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .jit import jit
from .kinematics import positions, velocities
from .parameters import G, L1, L2, M1, M2, M3, RobotParameters


@jit
def mass_matrix_and_bias_kernel(pa: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`mass_matrix_and_bias` on the parameter array ``pa`` = `RobotParameters.array` (compiled)."""
    th1, th2, w1, w2 = state[2], state[3], state[6], state[7]
    s1, c1 = math.sin(th1), math.cos(th1)
    s12, c12 = math.sin(th1 + th2), math.cos(th1 + th2)
    cos2 = math.cos(th2)
    m1, m2, m3, l1, l2, g = pa[M1], pa[M2], pa[M3], pa[L1], pa[L2], pa[G]
    mt = m1 + m2 + m3
    w12 = w1 + w2

    # d(position)/d(theta) columns: joint j2 = [[-l1 c1, 0], [-l1 s1, 0]],
    # tip j3 = [[-l1 c1 + l2 c12, l2 c12], [-l1 s1 + l2 s12, l2 s12]].
    j3x1, j3x2 = -l1 * c1 + l2 * c12, l2 * c12
    j3y1, j3y2 = -l1 * s1 + l2 * s12, l2 * s12

    M = np.empty((4, 4))
    M[0, 0] = mt
    M[1, 1] = mt
    M[0, 1] = 0.0
    M[1, 0] = 0.0
    M[0, 2] = -m2 * l1 * c1 + m3 * j3x1
    M[2, 0] = M[0, 2]
    M[0, 3] = m3 * j3x2
    M[3, 0] = M[0, 3]
    M[1, 2] = -m2 * l1 * s1 + m3 * j3y1
    M[2, 1] = M[1, 2]
    M[1, 3] = m3 * j3y2
    M[3, 1] = M[1, 3]
    M[2, 2] = m2 * l1**2 + m3 * (l1**2 + l2**2 - 2.0 * l1 * l2 * cos2)
    M[2, 3] = m3 * (l2**2 - l1 * l2 * cos2)
    M[3, 2] = M[2, 3]
    M[3, 3] = m3 * l2**2

    # Velocity-product accelerations plus gravity, per mass.
    a2x, a2y = l1 * s1 * w1**2, -l1 * c1 * w1**2 + g
    a3x = l1 * s1 * w1**2 - l2 * s12 * w12**2
    a3y = -l1 * c1 * w1**2 + l2 * c12 * w12**2 + g
    h = np.empty(4)
    h[0] = m2 * a2x + m3 * a3x
    h[1] = m1 * g + m2 * a2y + m3 * a3y
    h[2] = m2 * (-l1 * c1 * a2x - l1 * s1 * a2y) + m3 * (j3x1 * a3x + j3y1 * a3y)
    h[3] = m3 * (j3x2 * a3x + j3y2 * a3y)
    return M, h


def mass_matrix_and_bias(p: RobotParameters, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mass matrix M (4x4) and bias vector h (4,) at ``state`` (8-vector).

    Built from the Jacobians of the point masses: M = sum m_i J_i^T J_i and
    h = sum m_i J_i^T (dJ_i/dt q' + g e_y). Compiled: `mass_matrix_and_bias_kernel`.
    """
    return mass_matrix_and_bias_kernel(p.array, np.ascontiguousarray(state, dtype=float))


def mass_matrix(p: RobotParameters, q: np.ndarray) -> np.ndarray:
    """Mass matrix M(q) (4x4) [kg, kg m, kg m^2]."""
    state = np.zeros(8)
    state[:4] = q[:4]
    return mass_matrix_and_bias(p, state)[0]


def kinetic_energy(p: RobotParameters, state: np.ndarray) -> float:
    """Kinetic energy [J] of the three point masses."""
    v = velocities(p, state)
    return 0.5 * float(
        p.m1 * v.foot @ v.foot + p.m2 * v.joint @ v.joint + p.m3 * v.tip @ v.tip
    )


def potential_energy(p: RobotParameters, state: np.ndarray) -> float:
    """Gravitational potential energy [J], zero at ground level."""
    r = positions(p, state)
    return p.g * float(p.m1 * r.foot[1] + p.m2 * r.joint[1] + p.m3 * r.tip[1])


def energy(p: RobotParameters, state: np.ndarray) -> float:
    """Total mechanical energy [J]."""
    return kinetic_energy(p, state) + potential_energy(p, state)


def angular_momentum_com(p: RobotParameters, state: np.ndarray) -> np.ndarray | float:
    """Angular momentum about the centre of mass [kg m^2/s], counter-clockwise positive.

    In flight this is the paper's conserved p_theta1. ``state`` may be (8,) or (8, N).
    """
    r = positions(p, state)
    v = velocities(p, state)

    def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return a[0] * b[1] - a[1] * b[0]

    L = 0.0
    for m, ri, vi in ((p.m1, r.foot, v.foot), (p.m2, r.joint, v.joint), (p.m3, r.tip, v.tip)):
        L = L + m * cross(ri - r.com, vi - v.com)
    return L


def flight_inertia(p: RobotParameters, theta2: float | np.ndarray) -> float | np.ndarray:
    """Rotational inertia about the centre of mass for fixed theta2 [kg m^2].

    I(theta2) = (c2 + c3 - 2 c4 cos theta2) / c1, the denominator of Eq. 5 over c1.
    """
    return (p.c2 + p.c3 - 2.0 * p.c4 * np.cos(theta2)) / p.c1


def eq5_rates(
    p: RobotParameters, p_theta1: float, theta2: float | np.ndarray, dtheta2: float | np.ndarray
) -> float | np.ndarray:
    """Eq. 5: dtheta1/dt in flight given the momentum ``p_theta1`` and theta2, dtheta2/dt.

    dtheta1 = c1 p / (c2 + c3 - 2 c4 cos th2) dt + (c4 cos th2 - c3)/(c2 + c3 - 2 c4 cos th2) dth2.
    """
    den = p.c2 + p.c3 - 2.0 * p.c4 * np.cos(theta2)
    return (p.c1 * p_theta1 + (p.c4 * np.cos(theta2) - p.c3) * dtheta2) / den


def geometric_phase(p: RobotParameters) -> float:
    """Geometric phase psi_g [rad]: change of theta1 over one turn theta2 -> theta2 + 2 pi (Eq. 5).

    Closed form of the integral of the second term of Eq. 5, using
    int_0^{2pi} d theta / (a - b cos theta) = 2 pi / sqrt(a^2 - b^2):

        psi_g = -pi + pi (c2 - c3) / sqrt((c2 + c3)^2 - 4 c4^2).
    """
    a = p.c2 + p.c3
    b = 2.0 * p.c4
    return -math.pi + math.pi * (p.c2 - p.c3) / math.sqrt(a * a - b * b)


def geometric_phase_quadrature(p: RobotParameters, tol: float = 1e-14, max_nodes: int = 1 << 20) -> float:
    """psi_g by numerical quadrature of the second term of Eq. 5 over theta2 in [0, 2 pi] [rad].

    An independent check of `geometric_phase` (the flight planner records both). The
    integrand is periodic and analytic in theta2, so the trapezoidal rule on N equal steps
    converges geometrically (Trefethen & Weideman, SIAM Review 56, 2014); N is doubled from 64
    until two estimates agree to ``tol`` (relative). Where ``max_nodes`` nodes do not get there
    (a nearly singular robot, c2 + c3 close to 2 c4) the last estimate is returned with a
    `RuntimeWarning`.
    """
    n = 64
    theta2 = np.arange(n) * (2.0 * math.pi / n)
    total = float(np.sum(_eq5_geometric_integrand(p, theta2)))
    estimate = 2.0 * math.pi * total / n
    while n < max_nodes:
        theta2 = (np.arange(n) + 0.5) * (2.0 * math.pi / n)  # the midpoints: the nodes of 2n steps
        total += float(np.sum(_eq5_geometric_integrand(p, theta2)))
        n *= 2
        previous, estimate = estimate, 2.0 * math.pi * total / n
        if abs(estimate - previous) <= tol * max(1.0, abs(estimate)):
            return estimate
    warnings.warn(f"geometric_phase_quadrature did not converge to {tol:g} with {n} nodes", RuntimeWarning,
                  stacklevel=2)
    return estimate


def _eq5_geometric_integrand(p: RobotParameters, theta2: np.ndarray) -> np.ndarray:
    """dtheta1/dtheta2 of Eq. 5's second term: (c4 cos theta2 - c3) / (c2 + c3 - 2 c4 cos theta2)."""
    cos = np.cos(theta2)
    return (p.c4 * cos - p.c3) / (p.c2 + p.c3 - 2.0 * p.c4 * cos)
