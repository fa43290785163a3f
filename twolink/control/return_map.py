"""The Poincaré return map of a hopping gait, its fixed point and its stability.

Section: the touchdown of a planned flight, just *before* the impact (the surface y = 0,
foot moving down, in the state without x, which the dynamics do not depend on). Its
coordinates are

    s = (theta1, theta2, dx, dy, dtheta1, dtheta2)   [rad, rad, m/s, m/s, rad/s, rad/s],

the angles taken modulo 2 pi near a reference (a gait adds 2 pi j to theta1 and -2 pi n
to theta2 per hop). Landing is where the hybrid closed loop forgets its past: the flight
ends there, and the stance law that follows (the ``continuous`` gait's rejoined orbit
phase, the ``rest`` gait's schedule) is set from the landing state alone, so
P: s_k -> s_{k+1} is a map of the section to itself. One evaluation simulates one cycle:
impact, stance (rest or rejoin, excitation, sliding), take-off, a flight planned anew,
and the next touchdown (`HopController` with ``start="landed"``, ``stop_after_hops``).

Structure of the map, worth knowing before reading its eigenvalues:

* The flight plan returns the robot to its take-off configuration and rates with the
  ballistic centre of mass back at its take-off height, so the landing foot velocity is
  (dx, -2 v) with v the centre of mass's rise speed relative to the foot at take-off: the
  image of P lies on a 5-dimensional surface of the 6-dimensional section and one
  eigenvalue of DP is 0 (to tracking and integration accuracy).
* ``rest`` gait: after the landing the regulator holds the robot near the equilibrium for
  ``rest_time`` seconds before exciting it again from the same orbit phase. Every
  deviation at the section is multiplied on the way by the regulator's transition matrix
  over the rest, which decays like a polynomial times exp(-5 t) for the paper's poles at
  -5 1/s, so P is contracting, and trivially so for a long rest (the spectral radius goes
  to 0 as the rest grows): the gait is the single hop repeated.
* ``continuous`` gait: the regulator rejoins the orbit at once, nothing damps a deviation
  on purpose, and stability is a real question.

The fixed point s* = P(s*) is found by Newton's method on P(s) - s (a finite-difference
Jacobian, Broyden updates, a line search that keeps the iterates where P is defined; or
`scipy.optimize.root`). DP(s*) is estimated by central finite differences at two
step sizes; the estimate is converged when the eigenvalues agree. The gait is stable when
the spectral radius is below 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..model.parameters import RobotParameters
from ..sim.trajectory import Trajectory
from .hop import HOPS_COMPLETED, HopController

if TYPE_CHECKING:  # the simulator is imported where P is evaluated, not by 'twolink validate'
    from ..sim.hybrid import SimulationOptions

TWO_PI = 2.0 * math.pi
#: Names and units of the section coordinates.
SECTION_COORDINATES = ("theta1", "theta2", "dx", "dy", "dtheta1", "dtheta2")
SECTION_UNITS = ("rad", "rad", "m/s", "m/s", "rad/s", "rad/s")
_STATE_INDEX = [2, 3, 4, 5, 6, 7]
#: `CycleFailure.outcome` of a cycle that did not land within ``options.t_final``.
CYCLE_TIME_EXCEEDED = "cycle_time_exceeded"

Map = Callable[[np.ndarray], np.ndarray]


def section_coordinates(state: np.ndarray, near: np.ndarray | None = None) -> np.ndarray:
    """s of an 8-state at the section; angles shifted by multiples of 2 pi to lie within pi of ``near``.

    ``near`` is a point of the section (6 coordinates; its theta1, theta2 [rad] are the
    reference), not an 8-state, whose first entries are the foot's position. Without
    ``near`` the angles are wrapped to [-pi, pi).
    """
    s = np.asarray(state, dtype=float)[_STATE_INDEX].copy()
    if near is not None and np.size(near) != len(SECTION_COORDINATES):
        raise ValueError(f"near must be section coordinates (6 entries), got {np.size(near)} entries")
    ref = np.zeros(2) if near is None else np.asarray(near, dtype=float)[0:2]
    s[0:2] = ref + (s[0:2] - ref + math.pi) % TWO_PI - math.pi
    return s


def section_state(s: np.ndarray, x: float = 0.0) -> np.ndarray:
    """The 8-state (x, y = 0, ...) of section coordinates s."""
    state = np.zeros(8)
    state[0] = x
    state[_STATE_INDEX] = np.asarray(s, dtype=float)
    return state


class CycleFailure(RuntimeError):
    """A cycle from a section state did not reach the next landing (the map is undefined there)."""

    def __init__(self, outcome: str, message: str, s: np.ndarray):
        super().__init__(f"{outcome}: {message}")
        self.outcome, self.message, self.s = outcome, message, np.asarray(s, dtype=float)


def one_cycle_controller(gait: HopController) -> HopController:
    """A copy of a gait controller that starts at a landing and stops at the next landing."""
    return HopController(
        gait.excite, gait.recover, gait.tracker, gait.n_max, gait.coefficients, gait.min_clearance,
        gait.match_takeoff_acceleration, gait.recovery_time, excitation_time=gait.excitation_time, hops=1,
        gait=gait.gait,
        rest_time=gait.rest_time, rejoin=gait.rejoin, start="landed", stop_after_hops=True,
    )


@dataclass
class LandingReturnMap:
    """P: the pre-impact landing state -> the next one, by simulating one gait cycle.

    Parameters
    ----------
    p : RobotParameters
    gait : HopController
        The gait (its ``gait``, ``rest_time``, ``rejoin``, planner and tracker settings).
    options : SimulationOptions
        Integration settings; ``t_final`` bounds one cycle's duration [s].
    """

    p: RobotParameters
    gait: HopController
    options: SimulationOptions
    evaluations: int = 0
    _controller: HopController = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._controller = one_cycle_controller(self.gait)

    def cycle(self, s: np.ndarray) -> tuple[np.ndarray, Trajectory, HopController]:
        """(P(s), the cycle's trajectory, its controller); raises `CycleFailure` when it does not land
        (outcome `CYCLE_TIME_EXCEEDED` when it is still on its way at ``options.t_final``)."""
        s = np.asarray(s, dtype=float)
        if not s[3] < 0.0:
            raise CycleFailure("not_a_landing", f"dy = {s[3]:.4g} m/s: the foot must be moving down", s)
        ctrl = self._controller  # (it forgets the previous cycle at the start: HopController.on_start)
        from ..sim.hybrid import simulate

        traj = simulate(self.p, ctrl, section_state(s), self.options)
        self.evaluations += 1
        if traj.outcome == "completed":  # t_final reached: still on its way to the next landing
            raise CycleFailure(CYCLE_TIME_EXCEEDED, f"the cycle did not land within {self.options.t_final:g} s, "
                               "the bound on one cycle's duration (return_map.cycle_time)", s)
        if traj.outcome != HOPS_COMPLETED:
            raise CycleFailure(traj.outcome, traj.message, s)
        return section_coordinates(traj.state[-1], near=s), traj, ctrl

    def __call__(self, s: np.ndarray) -> np.ndarray:
        return self.cycle(s)[0]


# --------------------------------------------------------------------------- generic analysis


def step_sizes(s: np.ndarray, h: float) -> np.ndarray:
    """Finite-difference steps h * max(1, |s_i|) per coordinate."""
    return h * np.maximum(1.0, np.abs(np.asarray(s, dtype=float)))


def fd_jacobian(P: Map, s: np.ndarray, h: float, central: bool = True, Ps: np.ndarray | None = None) -> np.ndarray:
    """DP(s) by finite differences with steps `step_sizes` (central: O(h^2), forward: O(h))."""
    s = np.asarray(s, dtype=float)
    steps = step_sizes(s, h)
    J = np.empty((s.size, s.size))
    base = None if central else (P(s) if Ps is None else Ps)
    for i, d in enumerate(steps):
        e = np.zeros_like(s)
        e[i] = d
        if central:
            J[:, i] = (P(s + e) - P(s - e)) / (2.0 * d)
        else:
            J[:, i] = (P(s + e) - base) / d
    return J


def sorted_eigenvalues(J: np.ndarray) -> np.ndarray:
    """Eigenvalues by decreasing modulus (ties by real part, then imaginary part)."""
    lam = np.linalg.eigvals(J)
    order = np.lexsort((-lam.imag, -lam.real, -np.round(np.abs(lam), 12)))
    return lam[order]


@dataclass(frozen=True)
class FixedPoint:
    """A fixed point of P found by the root finder (or the point where the search stopped)."""

    s: np.ndarray
    residual: float  #: max |P(s) - s| at the returned point (inf if P is undefined there)
    tolerance: float  #: the residual the search asked for
    converged: bool
    evaluations: int  #: evaluations of P
    iterations: int
    method: str
    message: str


def find_fixed_point(
    P: Map, s0: np.ndarray, tol: float = 1e-7, h: float = 1e-3, jac0: np.ndarray | None = None,
    central: bool = False, method: str = "newton", max_iterations: int = 30,
) -> FixedPoint:
    """s* with P(s*) = s*, a root of F(s) = P(s) - s in the section's coordinates.

    ``method="newton"``: Newton's method on F with a finite-difference Jacobian of P at s0
    (step ``h``, `fd_jacobian`) or ``jac0``, improved by Broyden's rank-one update after
    every step, and a backtracking line search: a step is halved until max |F| decreases,
    and a trial point whose cycle does not land (`CycleFailure`) counts as no decrease, so
    the search stays inside the map's domain (P is defined only where every cycle lands).
    After eight halvings the Jacobian is recomputed once; then the search gives up.
    ``method="hybr"``: `scipy.optimize.root` (MINPACK's hybrid method) with the same
    starting Jacobian; it has no notion of the domain, so a failing trial point ends it.

    Converged when max |P(s) - s| <= ``tol`` (rad, m/s, rad/s). P itself is computed to
    about 1e-7 at rtol 1e-9 (one cycle of the paper's gaits moves by up to 1e-7 when only the
    integrator's step sequence changes, e.g. with the foot's x), so ``tol`` and ``h`` must stay
    well above that.
    """
    s0 = np.asarray(s0, dtype=float)
    n = s0.size
    evaluations = [0]
    cache: dict[bytes, np.ndarray] = {}

    def Pc(s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        key = s.tobytes()
        if key not in cache:
            evaluations[0] += 1
            cache[key] = P(s)
        return cache[key]

    def F(s: np.ndarray) -> np.ndarray:
        return Pc(s) - s

    def result(s: np.ndarray, residual: float, iterations: int, message: str) -> FixedPoint:
        return FixedPoint(np.asarray(s, dtype=float), residual, tol, residual <= tol, evaluations[0],
                          iterations, method, message)

    try:
        r = F(s0)
        J = fd_jacobian(Pc, s0, h, central, Pc(s0)) if jac0 is None else np.asarray(jac0, dtype=float)
    except CycleFailure as failure:
        return result(s0, math.inf, 0, f"P is undefined at the start: {failure}")
    if method == "hybr":
        from scipy.optimize import root  # here, not at the top: `build` imports this module

        try:
            sol = root(F, s0, jac=lambda s: J - np.eye(n), method="hybr", options={"xtol": 1e-10})
            s = np.asarray(sol.x, dtype=float)
            return result(s, float(np.max(np.abs(F(s)))), int(sol.get("nfev", 0)), str(sol.message))
        except CycleFailure as failure:
            return result(failure.s, math.inf, 0, f"a trial point left the map's domain: {failure}")
    if method != "newton":
        raise ValueError(f"method must be 'newton' or 'hybr', got {method!r}")
    M = J - np.eye(n)  # the Jacobian of F
    s, norm = s0, float(np.max(np.abs(r)))
    refreshed = jac0 is None
    for it in range(1, max_iterations + 1):
        if norm <= tol:
            return result(s, norm, it - 1, "converged")
        step = -np.linalg.solve(M, r)
        lam, accepted, why = 1.0, False, ""
        for _ in range(9):
            trial = s + lam * step
            try:
                r_trial = F(trial)
            except CycleFailure as failure:
                why = f"the cycle from a trial point did not land ({failure.outcome})"
                lam *= 0.5
                continue
            if np.max(np.abs(r_trial)) < norm:
                accepted = True
                break
            why = "no decrease of |P(s) - s| along the Newton step"
            lam *= 0.5
        if not accepted:
            if refreshed:
                return result(s, norm, it, f"stopped: {why}")
            try:
                M, refreshed = fd_jacobian(Pc, s, h, central, Pc(s)) - np.eye(n), True
            except CycleFailure as failure:
                return result(s, norm, it, f"stopped: {why}; the map is undefined within a step h "
                                           f"of the last iterate ({failure.outcome})")
            continue
        ds, dr = trial - s, r_trial - r
        M = M + np.outer(dr - M @ ds, ds) / float(ds @ ds)  # Broyden's good update
        s, r, norm = trial, r_trial, float(np.max(np.abs(r_trial)))
        refreshed = False
    return result(s, norm, max_iterations, "converged" if norm <= tol else "stopped: too many iterations")


@dataclass(frozen=True)
class Stability:
    """Eigenvalues of DP(s*) at two finite-difference steps, and the verdict."""

    steps: tuple[float, float]
    jacobians: tuple[np.ndarray, np.ndarray]
    eigenvalues: tuple[np.ndarray, np.ndarray]  #: by decreasing modulus, one array per step
    eigenvalue_difference: float  #: max |lambda(h1) - lambda(h2)| (matched by modulus order)
    spectral_radius: float  #: max |lambda| at the smaller step
    stable: bool  #: spectral radius < 1

    @property
    def verdict(self) -> str:
        return "stable" if self.stable else "unstable"


def stability(P: Map, s_star: np.ndarray, steps: Sequence[float] = (1e-3, 3e-4), central: bool = True) -> Stability:
    """Eigenvalues of the finite-difference Jacobian of P at s* for two steps, and the verdict."""
    h1, h2 = float(steps[0]), float(steps[1])
    Ps = None if central else P(np.asarray(s_star, dtype=float))
    J1 = fd_jacobian(P, s_star, h1, central, Ps)
    J2 = fd_jacobian(P, s_star, h2, central, Ps)
    l1, l2 = sorted_eigenvalues(J1), sorted_eigenvalues(J2)
    diff = float(np.max(np.abs(l1 - l2)))
    rho = float(np.max(np.abs(l2)))
    return Stability((h1, h2), (J1, J2), (l1, l2), diff, rho, rho < 1.0)


@dataclass(frozen=True)
class Convergence:
    """Iterates of P from a perturbed start and their distance from the fixed point."""

    start: np.ndarray
    iterates: np.ndarray  #: (k + 1, dim), the start first
    errors: np.ndarray  #: max-norm distance of each iterate from s*
    ratios: np.ndarray  #: errors[i + 1] / errors[i]
    outcome: str  #: "converged", "diverged" or the outcome of a failing cycle

    @property
    def mean_rate(self) -> float:
        """Geometric mean of the error ratios (the observed contraction per hop)."""
        r = self.ratios[np.isfinite(self.ratios) & (self.ratios > 0)]
        return float(np.exp(np.mean(np.log(r)))) if r.size else float("nan")


def iterate_from(P: Map, s_star: np.ndarray, start: np.ndarray, hops: int, floor: float = 1e-9) -> Convergence:
    """Apply P ``hops`` times from ``start``; stop early when the error falls below ``floor``."""
    s_star = np.asarray(s_star, dtype=float)
    its = [np.asarray(start, dtype=float)]
    outcome = "converged"
    for _ in range(hops):
        try:
            its.append(P(its[-1]))
        except CycleFailure as failure:
            outcome = failure.outcome
            break
        if np.max(np.abs(its[-1] - s_star)) < floor:
            break
    X = np.array(its)
    err = np.max(np.abs(X - s_star), axis=1)
    ratios = err[1:] / err[:-1]
    if outcome == "converged" and err[-1] > err[0]:
        outcome = "diverged"
    return Convergence(X[0], X, err, ratios, outcome)
