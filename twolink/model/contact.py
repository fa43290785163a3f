"""Contact modes of the foot: stance, slide and flight dynamics, and mode consistency.

The equations are compiled (numba): each ``*_kernel`` takes the parameter array
`RobotParameters.array` and is what the compiled integrator calls; the functions without
the suffix are the same equations for Python callers. Each function takes the 8-state ``(x, y, theta1, theta2, dx, dy, dtheta1, dtheta2)``
and the joint torque ``u`` [N m] and returns the state derivative together with the
ground reaction force ``(Fx, Fy)`` on the foot [N] (zero in flight).

References
----------
.. [1] Paper Sections 2.1 (stance is the Acrobot inside the friction cone) and 3
       (Coulomb friction with mu_s, mu_d).
"""

from __future__ import annotations


import numpy as np

from .dynamics import mass_matrix_and_bias_kernel
from .jit import jit
from .parameters import MU_D, RobotParameters
from .state import MODE_CODE, SLIDE_CODE, STANCE_CODE, Mode

_ZERO_FORCE = (0.0, 0.0)


@jit
def _solve2(a: float, b: float, c: float, d: float, r0: float, r1: float) -> tuple[float, float]:
    """Solve [[a, b], [c, d]] z = (r0, r1) by Cramer's rule."""
    det = a * d - b * c
    return (d * r0 - b * r1) / det, (a * r1 - c * r0) / det


@jit
def _solve3(
    a: float, b: float, c: float, d: float, e: float, f: float, g: float, h: float, i: float,
    r0: float, r1: float, r2: float,
) -> tuple[float, float, float]:
    """Solve the 3x3 system [[a, b, c], [d, e, f], [g, h, i]] z = (r0, r1, r2) by Cramer's rule."""
    co0, co1, co2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co0 + b * co1 + c * co2
    z0 = (r0 * co0 + b * (f * r2 - r1 * i) + c * (r1 * h - e * r2)) / det
    z1 = (a * (r1 * i - f * r2) + r0 * co1 + c * (d * r2 - r1 * g)) / det
    z2 = (a * (e * r2 - r1 * h) + b * (r1 * g - d * r2) + r0 * co2) / det
    return z0, z1, z2


@jit
def stance_dynamics_kernel(pa: np.ndarray, state: np.ndarray, u: float) -> tuple[np.ndarray, float, float]:
    """`stance_dynamics` on the parameter array: (dstate, Fx, Fy) (compiled)."""
    M, h = mass_matrix_and_bias_kernel(pa, state)
    a1, a2 = _solve2(M[2, 2], M[2, 3], M[3, 2], M[3, 3], -h[2], u - h[3])
    fx = M[0, 2] * a1 + M[0, 3] * a2 + h[0]
    fy = M[1, 2] * a1 + M[1, 3] * a2 + h[1]
    dstate = np.zeros(8)
    dstate[2] = state[6]
    dstate[3] = state[7]
    dstate[6] = a1
    dstate[7] = a2
    return dstate, fx, fy


@jit
def slide_dynamics_kernel(
    pa: np.ndarray, state: np.ndarray, u: float, direction: int
) -> tuple[np.ndarray, float, float]:
    """`slide_dynamics` on the parameter array: (dstate, Fx, Fy) (compiled)."""
    M, h = mass_matrix_and_bias_kernel(pa, state)
    k = -pa[MU_D] * direction
    # row x minus k * row y, then the two angular rows; unknowns (x'', th1'', th2'').
    ax, a1, a2 = _solve3(
        M[0, 0], M[0, 2] - k * M[1, 2], M[0, 3] - k * M[1, 3],
        M[2, 0], M[2, 2], M[2, 3],
        M[3, 0], M[3, 2], M[3, 3],
        -h[0] + k * h[1], -h[2], u - h[3],
    )
    fy = M[1, 0] * ax + M[1, 2] * a1 + M[1, 3] * a2 + h[1]
    dstate = np.zeros(8)
    dstate[0] = state[4]
    dstate[2] = state[6]
    dstate[3] = state[7]
    dstate[4] = ax
    dstate[6] = a1
    dstate[7] = a2
    return dstate, k * fy, fy


@jit
def _flight_schur(M: np.ndarray, h: np.ndarray) -> tuple:
    """(S00, S01, S10, S11, r0, r1, B00, B01, B10, B11, mt) of M = [[mt I, B], [B^T, D]]:
    the Schur complement S = D - B^T B / mt and the drift r = -h_t + B^T h_x / mt."""
    mt = M[0, 0]
    b00, b01, b10, b11 = M[0, 2], M[0, 3], M[1, 2], M[1, 3]
    s00 = M[2, 2] - (b00 * b00 + b10 * b10) / mt
    s01 = M[2, 3] - (b00 * b01 + b10 * b11) / mt
    s10 = M[3, 2] - (b01 * b00 + b11 * b10) / mt
    s11 = M[3, 3] - (b01 * b01 + b11 * b11) / mt
    r0 = -h[2] + (b00 * h[0] + b10 * h[1]) / mt
    r1 = -h[3] + (b01 * h[0] + b11 * h[1]) / mt
    return s00, s01, s10, s11, r0, r1, b00, b01, b10, b11, mt


@jit
def flight_dynamics_kernel(pa: np.ndarray, state: np.ndarray, u: float) -> tuple[np.ndarray, float, float]:
    """`flight_dynamics` on the parameter array: (dstate, 0, 0) (compiled)."""
    M, h = mass_matrix_and_bias_kernel(pa, state)
    s00, s01, s10, s11, r0, r1, b00, b01, b10, b11, mt = _flight_schur(M, h)
    a1, a2 = _solve2(s00, s01, s10, s11, r0, r1 + u)
    ax = -(b00 * a1 + b01 * a2 + h[0]) / mt
    ay = -(b10 * a1 + b11 * a2 + h[1]) / mt
    dstate = np.empty(8)
    for i in range(4):
        dstate[i] = state[4 + i]
    dstate[4] = ax
    dstate[5] = ay
    dstate[6] = a1
    dstate[7] = a2
    return dstate, 0.0, 0.0


@jit
def flight_joint_response_kernel(pa: np.ndarray, state: np.ndarray) -> tuple[float, float]:
    """`flight_joint_response` on the parameter array (compiled)."""
    M, h = mass_matrix_and_bias_kernel(pa, state)
    s00, s01, s10, s11, r0, r1, _, _, _, _, _ = _flight_schur(M, h)
    det = s00 * s11 - s01 * s10
    return (s00 * r1 - s10 * r0) / det, s00 / det


@jit
def mode_dynamics_kernel(
    pa: np.ndarray, state: np.ndarray, u: float, mode: int, direction: int
) -> tuple[np.ndarray, float, float]:
    """(dstate, Fx, Fy) in the mode with code ``mode`` (`twolink.model.state.MODE_CODE`) (compiled)."""
    if mode == STANCE_CODE:
        return stance_dynamics_kernel(pa, state, u)
    if mode == SLIDE_CODE:
        return slide_dynamics_kernel(pa, state, u, direction)
    return flight_dynamics_kernel(pa, state, u)


def stance_dynamics(
    p: RobotParameters, state: np.ndarray, u: float
) -> tuple[np.ndarray, tuple[float, float]]:
    """Foot pinned (the Acrobot): state derivative and the force (Fx, Fy) that keeps the foot still.

    The angular rows give M_tt theta'' = (0, u) - h_t; the translational rows then give
    F = M_xt theta'' + h_x, the force needed for zero foot acceleration.
    """
    d, fx, fy = stance_dynamics_kernel(p.array, np.ascontiguousarray(state, dtype=float), float(u))
    return d, (fx, fy)


def slide_dynamics(
    p: RobotParameters, state: np.ndarray, u: float, direction: int
) -> tuple[np.ndarray, tuple[float, float]]:
    """Foot on the ground sliding in ``direction`` (+1 toward +x, -1 toward -x).

    Constraint y'' = 0 with normal force Fy and dynamic friction Fx = -mu_d Fy direction.
    Eliminating Fy = M_y. q'' + h_y leaves a 3x3 system in (x'', theta1'', theta2'').
    """
    d, fx, fy = slide_dynamics_kernel(p.array, np.ascontiguousarray(state, dtype=float), float(u), int(direction))
    return d, (fx, fy)


def flight_dynamics(
    p: RobotParameters, state: np.ndarray, u: float
) -> tuple[np.ndarray, tuple[float, float]]:
    """Free flight: all four coordinates free, no ground force.

    Uses the block structure M = [[mt I, B], [B^T, D]]: the Schur complement
    D - B^T B / mt gives the angular accelerations, then x'' = -(B theta'' + h_x) / mt.
    """
    d, _, _ = flight_dynamics_kernel(p.array, np.ascontiguousarray(state, dtype=float), float(u))
    return d, _ZERO_FORCE


def flight_joint_response(p: RobotParameters, state: np.ndarray) -> tuple[float, float]:
    """(f, g) with theta2'' = f + g u in flight: the joint's drift and torque gain [rad/s^2, 1/(kg m^2)].

    One evaluation of the mass matrix instead of two calls of `flight_dynamics`; used by the
    computed-torque tracker, whose torque is (theta2_d'' - ... - f) / g.
    """
    return flight_joint_response_kernel(p.array, np.ascontiguousarray(state, dtype=float))


def mode_dynamics(
    p: RobotParameters, state: np.ndarray, u: float, mode: Mode, direction: int = 0
) -> tuple[np.ndarray, tuple[float, float]]:
    """Dispatch to the dynamics of ``mode`` (``direction`` is the slip sign in slide)."""
    d, fx, fy = mode_dynamics_kernel(
        p.array, np.ascontiguousarray(state, dtype=float), float(u), MODE_CODE[mode], int(direction)
    )
    return d, ((0.0, 0.0) if mode is Mode.FLIGHT else (fx, fy))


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

