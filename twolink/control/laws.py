"""Compiled form of the torque laws, for the compiled integrator (`twolink.sim.compiled`).

One numba function, `law_kernel()`, evaluates every law of this package from a parameter
array whose first entry names the law; the controllers build that array
(``compiled_law(mode)``) from the same objects their Python ``__call__`` uses, and the
equations are the ones of their Python form:

* constant torque: u = torque (`twolink.control.base`);
* stance regulator (Section 2.1): u = alpha(x) + k (x - w(t) - 2 pi m), m the whole turns
  fixed when the law took over (`twolink.control.stance.StanceRegulator`; its reference is
  w(t) + 2 pi m), w(t) an orbit of
  Eqs. 1-4 in Jacobi elliptic functions (`twolink.control.elliptic`), the equilibrium, or
  an `Approach` to either (critically damped offsets, `_critically_damped`); saturation and
  the ``controller_singular`` guard |beta| - singular_tol;
* computed-torque tracker (Section 2.2): u = (theta2_d'' - alpha1 e' - alpha2 e - f) / g,
  theta2_d from power-basis coefficients in s = (t - t_takeoff) / T, for every s: the plan's
  polynomial before the planned landing, its extension (a line) after it
  (`twolink.control.leg_motion.TrackedPolynomial`; the hop controller switches at a law change).

The Python controllers stay the reference: `tests/test_compiled.py` checks that both forms
give the same torque and reference.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.contact import flight_joint_response_kernel
from ..model.dynamics import mass_matrix_and_bias_kernel
from ..model.jit import jit
from ..sim.controller import law_signature
from .elliptic import ellipj
from .zero_dynamics import Equilibrium, Orbit

# Law ids (lp[0]).
CONSTANT, REGULATOR, TRACKER = 0, 1, 2
# Regulator targets (lp[1]).
TARGET_EQUILIBRIUM, TARGET_ORBIT, TARGET_APPROACH, TARGET_ORBIT_APPROACH = 0, 1, 2, 3
#: The stance regulator gives no torque where |beta| < SINGULAR_FLOOR singular_tol (both forms); its
#: guard |beta| - singular_tol ends the run first, on an accepted step.
SINGULAR_FLOOR = 0.5
#: Start of the angle offsets 2 pi (m1, m2) in a regulator's array, and of its target parameters.
REGULATOR_OFFSET, REGULATOR_TARGET = 9, 11
#: Start of the polynomial blocks in a tracker's array.
TRACKER_POLY = 6


@jit
def decoupling_and_alpha_kernel(pa: np.ndarray, state: np.ndarray) -> tuple[float, float]:
    """`twolink.control.stance.decoupling_and_alpha` on the parameter array and the full 8-state (compiled).

    M_t and h_t depend only on (theta1, theta2, dtheta1, dtheta2), so the 8-state is used as is.
    """
    M, h = mass_matrix_and_bias_kernel(pa, state)
    det = M[2, 2] * M[3, 3] - M[2, 3] * M[3, 2]
    # c M^{-1} = (2, 1) adj(M) / det
    r0 = (2.0 * M[3, 3] - M[3, 2]) / det
    r1 = (-2.0 * M[2, 3] + M[2, 2]) / det
    beta = r1
    return beta, (r0 * h[2] + r1 * h[3]) / beta


@jit
def _polyval(lp, start, n, x):
    """numpy's polyval (Horner from the highest power) of the block lp[start:start + n]."""
    acc = lp[start + n - 1] + x * 0.0
    for i in range(n - 2, -1, -1):
        acc = lp[i + start] + acc * x
    return acc


@jit
def _critically_damped(e0, de0, r, tau):
    """`twolink.control.stance.critically_damped` for one offset: (e, de) = (e0 + (de0 + e0/tau) r) exp(-r/tau)
    and its rate, after r [s] >= 0 (compiled)."""
    decay = math.exp(-r / tau)
    b = de0 + e0 / tau
    e = (e0 + b * r) * decay
    de = (b - (e0 + b * r) / tau) * decay
    return e, de


@jit
def _regulator_reference(lp, t, out):
    """w(t) into out[0:4].

    Target parameters from lp[REGULATOR_TARGET] on, by kind: equilibrium (theta1_e, theta2_e);
    orbit (theta1_e, phi, k, k^2, omega0, K, phase), on the clock t - lp[8]; approach to the
    equilibrium (theta1_e, theta2_e, t0, theta1_0, theta2_0, dtheta1_0, dtheta2_0, tau);
    approach to an orbit (the orbit's seven, then t0, d0 (2), dd0 (2), tau): the orbit plus the
    offsets d0, dd0 it had at t0, decaying.
    """
    kind = int(lp[1])
    b = REGULATOR_TARGET
    if kind == TARGET_EQUILIBRIUM:
        out[0] = lp[b]
        out[1] = lp[b + 1]
        out[2] = 0.0
        out[3] = 0.0
    elif kind == TARGET_APPROACH:
        # Approach.state: critically damped offsets from the equilibrium
        th1e, th2e, t0, tau = lp[b], lp[b + 1], lp[b + 2], lp[b + 7]
        r = max(t - t0, 0.0)
        for i in range(2):
            eq = th1e if i == 0 else th2e
            e, de = _critically_damped(lp[b + 3 + i] - eq, lp[b + 5 + i], r, tau)
            out[i] = eq + e
            out[2 + i] = de
    else:
        # Orbit.state: theta1 = theta1_e + 2 asin(k sn(u | k^2)), dtheta1 = 2 k omega0 cn(u | k^2)
        th1e, phi, k, m, omega0, K, phase = lp[b], lp[b + 1], lp[b + 2], lp[b + 3], lp[b + 4], lp[b + 5], lp[b + 6]
        u = omega0 * (t - lp[8]) + K + phase / (2 * math.pi) * 4 * K
        sn, cn, _, _ = ellipj(u, m)
        th1 = th1e + 2.0 * math.asin(k * sn)
        w1 = 2.0 * k * omega0 * cn
        out[0] = th1
        out[1] = phi - 2.0 * th1
        out[2] = w1
        out[3] = -2.0 * w1
        if kind == TARGET_ORBIT_APPROACH:
            # Approach.state of an orbit: the orbit plus its offsets at t0, critically damped
            t0, tau = lp[b + 7], lp[b + 12]
            r = max(t - t0, 0.0)
            for i in range(2):
                e, de = _critically_damped(lp[b + 8 + i], lp[b + 10 + i], r, tau)
                out[i] = out[i] + e
                out[2 + i] = out[2 + i] + de


@jit
def _regulator(pa, lp, t, state, out):
    beta, a = decoupling_and_alpha_kernel(pa, state)
    out[4] = abs(beta) - lp[7]
    _regulator_reference(lp, t, out)
    out[0] += lp[REGULATOR_OFFSET]  # the reference on the branch the law took over on
    out[1] += lp[REGULATOR_OFFSET + 1]
    if abs(beta) < SINGULAR_FLOOR * lp[7]:  # StanceRegulator.__call__ refuses here; the guard is at lp[7]
        out[5] = 1.0
        return np.nan
    e0 = state[2] - out[0]
    e1 = state[3] - out[1]
    e2 = state[6] - out[2]
    e3 = state[7] - out[3]
    u = a + (lp[2] * e0 + lp[3] * e1 + lp[4] * e2 + lp[5] * e3)
    lim = lp[6]
    return min(max(u, -lim), lim)


@jit
def _tracker(pa, lp, t, state, out):
    alpha1, alpha2, lim, t0, T = lp[1], lp[2], lp[3], lp[4], lp[5]
    b0 = TRACKER_POLY
    n0 = int(lp[b0])
    b1 = b0 + 1 + n0
    n1 = int(lp[b1])
    b2 = b1 + 1 + n1
    n2 = int(lp[b2])
    s = (t - t0) / T
    # the polynomial for every s: the switch to the plan's extension is a scheduled law change
    th = _polyval(lp, b0 + 1, n0, s)
    dth = _polyval(lp, b1 + 1, n1, s) / T
    ddth = _polyval(lp, b2 + 1, n2, s) / T**2
    out[0] = np.nan
    out[1] = th
    out[2] = np.nan
    out[3] = dth
    f, g = flight_joint_response_kernel(pa, state)
    e = state[3] - th
    de = state[7] - dth
    u = (ddth - alpha1 * de - alpha2 * e - f) / g
    return min(max(u, -lim), lim)


@jit(signature=law_signature)
def _torque_law(pa: np.ndarray, lp: np.ndarray, t: float, state: np.ndarray, out: np.ndarray) -> float:
    """u = law(pa, lp, t, state, out): the law named by lp[0] (see the module docstring)."""
    out[0] = np.nan
    out[1] = np.nan
    out[2] = np.nan
    out[3] = np.nan
    out[4] = np.inf
    out[5] = 0.0
    kind = int(lp[0])
    if kind == CONSTANT:
        return lp[1]
    if kind == REGULATOR:
        return _regulator(pa, lp, t, state, out)
    if kind == TRACKER:
        return _tracker(pa, lp, t, state, out)
    out[5] = 1.0
    return np.nan


def law_kernel():
    """The compiled torque law, a numba function of signature `law_signature` (compiled, or loaded from
    the on-disk cache, on first use)."""
    return _torque_law.dispatcher


def _limit(torque_limit: float | None) -> float:
    return np.inf if torque_limit is None else float(torque_limit)


def constant_law(torque: float) -> tuple:
    """(kernel, parameters) of u = torque."""
    return law_kernel(), np.array([CONSTANT, float(torque)])


def regulator_law(k: np.ndarray, torque_limit: float | None, singular_tol: float, t_ref0: float, target,
                  angle_offset: np.ndarray) -> tuple:
    """(kernel, parameters) of the stance regulator with gain k, reference ``target`` and angle
    offsets ``angle_offset`` = 2 pi (m1, m2) [rad] taken off the angle errors.

    ``target``: an `Orbit`, an `Equilibrium`, ``("approach", [theta1_e, theta2_e, t0,
    theta1_0, theta2_0, dtheta1_0, dtheta2_0, tau])`` for a `twolink.control.stance.Approach`
    to the equilibrium, or ``("orbit_approach", orbit, [t0, d0_1, d0_2, dd0_1, dd0_2, tau])``
    for one to an orbit (its clock t - t_ref0; d0, dd0 the offsets from it at t0).
    """
    head = [REGULATOR, 0.0, *np.asarray(k, dtype=float), _limit(torque_limit), float(singular_tol), float(t_ref0),
            *np.asarray(angle_offset, dtype=float)]
    if isinstance(target, Orbit):
        head[1] = TARGET_ORBIT
        tail = _orbit_parameters(target)
    elif isinstance(target, tuple) and target[0] == "orbit_approach":
        head[1] = TARGET_ORBIT_APPROACH
        tail = _orbit_parameters(target[1]) + list(target[2])
    elif isinstance(target, tuple) and target[0] == "approach":
        head[1] = TARGET_APPROACH
        tail = list(target[1])
    elif isinstance(target, Equilibrium):
        head[1] = TARGET_EQUILIBRIUM
        tail = [target.theta1, target.theta2]
    else:
        return None
    return law_kernel(), np.array(head + [float(v) for v in tail])


def _orbit_parameters(orbit: Orbit) -> list[float]:
    """(theta1_e, phi, k, k^2, omega0, K, phase) of an orbit, as `_regulator_reference` reads them."""
    eq = orbit.equilibrium
    return [eq.theta1, orbit.phi, orbit.k, orbit.k**2, eq.omega0, orbit.quarter, orbit.phase]


def tracker_law(alpha1: float, alpha2: float, torque_limit: float | None, t_takeoff: float, T: float,
                coefficients: np.ndarray) -> tuple:
    """(kernel, parameters) of computed-torque tracking of theta2_d(s) = sum_i c_i s^i, s = (t - t_takeoff)/T."""
    from numpy.polynomial import Polynomial

    poly = Polynomial(np.asarray(coefficients, dtype=float))
    d1 = poly.deriv()
    d2 = d1.deriv()
    arr = [TRACKER, float(alpha1), float(alpha2), _limit(torque_limit), float(t_takeoff), float(T)]
    for c in (poly.coef, d1.coef, d2.coef):
        arr += [float(len(c)), *map(float, c)]
    return law_kernel(), np.array(arr)


def plan_law(tracker, phase) -> tuple:
    """(kernel, parameters) of the computed-torque tracker ``tracker`` following ``phase`` for every s.

    ``phase``: a `twolink.control.leg_motion.TrackedPolynomial`, one phase of a flight
    (`FlightPlan.polynomial` or `FlightPlan.extension`), whose polynomial holds for every s, as
    in its Python form. A `FlightPlan` itself is refused: its ``theta2_d`` switches to the
    extension after s = 1, a branch the compiled law does not have.
    """
    if hasattr(phase, "extension"):
        raise TypeError("plan_law takes one phase of a flight (FlightPlan.polynomial or .extension), "
                        "not the FlightPlan")
    return tracker_law(tracker.alpha1, tracker.alpha2, tracker.torque_limit, phase.t_takeoff, phase.T,
                       np.asarray(phase.power_coefficients, dtype=float))


def warm_up() -> None:
    """Compile (or load from the on-disk cache) the numba code of both integrators and this law.

    A process that starts workers (a batch, a test session) can call this once first, so
    that the workers load the cached machine code instead of each compiling it.
    """
    from ..model.contact import flight_dynamics, flight_joint_response, slide_dynamics, stance_dynamics
    from ..model.dynamics import mass_matrix_and_bias
    from ..model.kinematics import heights
    from ..model.parameters import RobotParameters
    from ..sim.hybrid import SimulationOptions, simulate

    class ZeroTorque:  # as twolink.control.base.ZeroTorque: base imports laws, so importing it back would
        # close an import circle (even inside a function; tests/test_layering.py forbids it)
        def __call__(self, t, state, mode):
            return 0.0

        def compiled_law(self, mode):
            return constant_law(0.0)

    p = RobotParameters()
    drop = np.array([0.0, 0.3, 0.81, 1.02, 0.0, 0.0, 0.0, 0.0])  # flies, lands, slides, sticks, falls
    for method in ("compiled", "RK45"):
        simulate(p, ZeroTorque(), drop, SimulationOptions(t_final=1.0, method=method))
    heights(p, drop)
    mass_matrix_and_bias(p, drop)
    stance_dynamics(p, drop, 0.0)
    slide_dynamics(p, drop, 0.0, 1)
    flight_dynamics(p, drop, 0.0)
    flight_joint_response(p, drop)
    decoupling_and_alpha_kernel(p.array, drop)
