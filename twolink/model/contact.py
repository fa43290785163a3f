"""Contact modes of the foot: stance, slide and flight dynamics, and mode consistency.

Each function takes the 8-state ``(x, y, theta1, theta2, dx, dy, dtheta1, dtheta2)``
and the joint torque ``u`` [N m] and returns the state derivative together with the
ground reaction force ``(Fx, Fy)`` on the foot [N] (zero in flight).

References
----------
.. [1] Paper Sections 2.1 (stance is the Acrobot inside the friction cone) and 3
       (Coulomb friction with mu_s, mu_d).
"""

from __future__ import annotations


import numpy as np

from .dynamics import mass_matrix_and_bias
from .parameters import RobotParameters
from .state import Mode

_ZERO_FORCE = (0.0, 0.0)


def _solve2(a: float, b: float, c: float, d: float, r0: float, r1: float) -> tuple[float, float]:
    """Solve [[a, b], [c, d]] z = (r0, r1) by Cramer's rule."""
    det = a * d - b * c
    return (d * r0 - b * r1) / det, (a * r1 - c * r0) / det


def _solve3(A: tuple, r: tuple) -> tuple[float, float, float]:
    """Solve the 3x3 system A z = r (A as nested tuples) by Cramer's rule."""
    (a, b, c), (d, e, f), (g, h, i) = A
    co0, co1, co2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co0 + b * co1 + c * co2
    r0, r1, r2 = r
    z0 = (r0 * co0 + b * (f * r2 - r1 * i) + c * (r1 * h - e * r2)) / det
    z1 = (a * (r1 * i - f * r2) + r0 * co1 + c * (d * r2 - r1 * g)) / det
    z2 = (a * (e * r2 - r1 * h) + b * (r1 * g - d * r2) + r0 * co2) / det
    return z0, z1, z2


def stance_dynamics(
    p: RobotParameters, state: np.ndarray, u: float
) -> tuple[np.ndarray, tuple[float, float]]:
    """Foot pinned (the Acrobot): state derivative and the force (Fx, Fy) that keeps the foot still.

    The angular rows give M_tt theta'' = (0, u) - h_t; the translational rows then give
    F = M_xt theta'' + h_x, the force needed for zero foot acceleration.
    """
    M, h = mass_matrix_and_bias(p, state)
    a1, a2 = _solve2(M[2, 2], M[2, 3], M[3, 2], M[3, 3], -h[2], u - h[3])
    fx = M[0, 2] * a1 + M[0, 3] * a2 + h[0]
    fy = M[1, 2] * a1 + M[1, 3] * a2 + h[1]
    dstate = np.zeros(8)
    dstate[2:4] = state[6:8]
    dstate[6] = a1
    dstate[7] = a2
    return dstate, (fx, fy)


def slide_dynamics(
    p: RobotParameters, state: np.ndarray, u: float, direction: int
) -> tuple[np.ndarray, tuple[float, float]]:
    """Foot on the ground sliding in ``direction`` (+1 toward +x, -1 toward -x).

    Constraint y'' = 0 with normal force Fy and dynamic friction Fx = -mu_d Fy direction.
    Eliminating Fy = M_y. q'' + h_y leaves a 3x3 system in (x'', theta1'', theta2'').
    """
    M, h = mass_matrix_and_bias(p, state)
    k = -p.mu_d * direction
    # row x minus k * row y, then the two angular rows; unknowns (x'', th1'', th2'').
    A = (
        (M[0, 0], M[0, 2] - k * M[1, 2], M[0, 3] - k * M[1, 3]),
        (M[2, 0], M[2, 2], M[2, 3]),
        (M[3, 0], M[3, 2], M[3, 3]),
    )
    ax, a1, a2 = _solve3(A, (-h[0] + k * h[1], -h[2], u - h[3]))
    fy = M[1, 0] * ax + M[1, 2] * a1 + M[1, 3] * a2 + h[1]
    dstate = np.zeros(8)
    dstate[0] = state[4]
    dstate[2:4] = state[6:8]
    dstate[4] = ax
    dstate[6] = a1
    dstate[7] = a2
    return dstate, (k * fy, fy)


def flight_dynamics(
    p: RobotParameters, state: np.ndarray, u: float
) -> tuple[np.ndarray, tuple[float, float]]:
    """Free flight: all four coordinates free, no ground force.

    Uses the block structure M = [[mt I, B], [B^T, D]]: the Schur complement
    D - B^T B / mt gives the angular accelerations, then x'' = -(B theta'' + h_x) / mt.
    """
    M, h = mass_matrix_and_bias(p, state)
    mt = M[0, 0]
    B = M[0:2, 2:4]
    S = M[2:4, 2:4] - (B.T @ B) / mt
    r = np.array([0.0, u]) - h[2:4] + (B.T @ h[0:2]) / mt
    a1, a2 = _solve2(S[0, 0], S[0, 1], S[1, 0], S[1, 1], r[0], r[1])
    ax = -(B[0, 0] * a1 + B[0, 1] * a2 + h[0]) / mt
    ay = -(B[1, 0] * a1 + B[1, 1] * a2 + h[1]) / mt
    dstate = np.empty(8)
    dstate[0:4] = state[4:8]
    dstate[4] = ax
    dstate[5] = ay
    dstate[6] = a1
    dstate[7] = a2
    return dstate, _ZERO_FORCE


def flight_joint_response(p: RobotParameters, state: np.ndarray) -> tuple[float, float]:
    """(f, g) with theta2'' = f + g u in flight: the joint's drift and torque gain [rad/s^2, 1/(kg m^2)].

    One evaluation of the mass matrix instead of two calls of `flight_dynamics`; used by the
    computed-torque tracker, whose torque is (theta2_d'' - ... - f) / g.
    """
    M, h = mass_matrix_and_bias(p, state)
    mt = M[0, 0]
    B = M[0:2, 2:4]
    S = M[2:4, 2:4] - (B.T @ B) / mt
    r = -h[2:4] + (B.T @ h[0:2]) / mt
    det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
    f = (S[0, 0] * r[1] - S[1, 0] * r[0]) / det
    return float(f), float(S[0, 0] / det)


def mode_dynamics(
    p: RobotParameters, state: np.ndarray, u: float, mode: Mode, direction: int = 0
) -> tuple[np.ndarray, tuple[float, float]]:
    """Dispatch to the dynamics of ``mode`` (``direction`` is the slip sign in slide)."""
    if mode is Mode.STANCE:
        return stance_dynamics(p, state, u)
    if mode is Mode.SLIDE:
        return slide_dynamics(p, state, u, direction)
    return flight_dynamics(p, state, u)


def cone_margin(p: RobotParameters, force: tuple[float, float]) -> float:
    """Static friction-cone margin mu_s Fy - |Fx| [N]; negative outside the cone."""
    return p.mu_s * force[1] - abs(force[0])


def consistent_ground_mode(
    p: RobotParameters, state: np.ndarray, u: float, slip_tol: float = 1e-9, allow_stance: bool = True
) -> tuple[Mode, int]:
    """Contact mode consistent with a foot on the ground (y = 0, dy = 0) at ``state``.

    Returns ``(mode, direction)``. A moving foot slides in its direction of motion if the
    normal force that needs is positive, and flies otherwise. A foot at rest

    1. sticks when the force that pins it lies in the static cone, |Fx| <= mu_s Fy
       (Coulomb: static friction holds anything up to mu_s Fy, so a force ratio between
       mu_d and mu_s sticks);
    2. else slides in a direction s whose slide dynamics are consistent: normal force
       Fy >= 0 and slip acceleration along s (s = -sign(Fx_stance) is tried first);
    3. else, when sticking was deferred (``allow_stance=False``) and the pinning force lies
       in the static cone, sticks after all: no slide is consistent, so sticking is the
       only consistent mode (a robot standing at rest in equilibrium stays standing);
    4. else flies (the free foot then accelerates upward or the contact problem has no
       consistent solution, which is reported by the caller's chatter guard).

    ``allow_stance=False`` is for a foot on the cone boundary (the simulator's
    ``cone_exit``), where the sticking margin is zero to rounding: a consistent slide is
    preferred to sticking there, but sticking is not ruled out when nothing else is consistent.
    """
    dx = state[4]
    if abs(dx) > slip_tol:
        s = 1 if dx > 0 else -1
        _, (_, fy) = slide_dynamics(p, state, u, s)
        return (Mode.SLIDE, s) if fy > 0.0 else (Mode.FLIGHT, 0)
    _, (fx, fy) = stance_dynamics(p, state, u)
    in_cone = fy >= 0.0 and abs(fx) <= p.mu_s * fy
    if allow_stance and in_cone:
        return Mode.STANCE, 0
    first = -1 if fx > 0 else 1
    # At the cone boundary with mu_d = mu_s the consistent slip acceleration is zero; allow rounding.
    acc_tol = 1e-9 * p.g
    for s in (first, -first):
        dstate, (_, fy_slide) = slide_dynamics(p, state, u, s)
        if fy_slide > 0.0 and s * dstate[4] >= -acc_tol:
            return Mode.SLIDE, s
    if in_cone:
        return Mode.STANCE, 0
    return Mode.FLIGHT, 0


__all__ = [
    "stance_dynamics",
    "slide_dynamics",
    "flight_dynamics",
    "flight_joint_response",
    "mode_dynamics",
    "cone_margin",
    "consistent_ground_mode",
]

