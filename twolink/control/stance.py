"""Stance control (Section 2.1): zero-dynamics feedback alpha(x) and the regulator.

The pinned robot (the Acrobot) has state x = (theta1, theta2, dtheta1, dtheta2) and
dynamics M_t(theta) theta'' + h_t(theta, theta') = (0, u), the angular rows of the full
model with the foot fixed. For the output 2 theta1 + theta2 - phi,

    d^2/dt^2 (2 theta1 + theta2) = c M_t^{-1} ((0, u) - h_t) = beta(x) u - beta(x) alpha(x),

with c = (2, 1), beta = c M_t^{-1} e_2 (the paper's decoupling term, up to the sign of
its bracket convention) and alpha = c M_t^{-1} h_t / beta. The paper's feedback
u = alpha(x) + v therefore gives d^2/dt^2(2 theta1 + theta2) = beta(x) v, zero for v = 0.

The regulator is v = k (x - w(t)) with w an orbit of Eqs. 1-4 and k placing the
eigenvalues of the Jacobian linearization A + b k about the equilibrium.

References
----------
.. [1] Paper Section 2.1; A. Isidori, Nonlinear Control Systems (regulator theory).
.. [2] Ackermann's formula: K. Ogata, Modern Control Engineering, Sec. 10-2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..model.dynamics import mass_matrix_and_bias
from ..model.parameters import RobotParameters
from ..model.state import Mode
from ..sim.events import GUARD_LAW, Guard
from ..sim.controller import ControllerFailure
from .laws import SINGULAR_FLOOR, decoupling_and_alpha_kernel, regulator_law
from .zero_dynamics import Equilibrium, Orbit


def pinned_terms(p: RobotParameters, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M_t (2x2) and h_t (2,) of the pinned model at x = (theta1, theta2, dtheta1, dtheta2)."""
    state = np.zeros(8)
    state[2:4] = x[0:2]
    state[6:8] = x[2:4]
    M, h = mass_matrix_and_bias(p, state)
    return M[2:4, 2:4], h[2:4]


def decoupling_and_alpha(p: RobotParameters, x: np.ndarray) -> tuple[float, float]:
    """(beta(x), alpha(x)) of the zero-dynamics feedback on the pinned model.

    beta = c M_t^{-1} e_2 with c = (2, 1); alpha = c M_t^{-1} h_t / beta, so that
    u = alpha(x) + v gives d^2/dt^2(2 theta1 + theta2) = beta(x) v (Section 2.1).
    """
    state = np.zeros(8)
    state[2:4] = x[0:2]
    state[6:8] = x[2:4]
    return decoupling_and_alpha_kernel(p.array, state)


def alpha(p: RobotParameters, x: np.ndarray) -> float:
    """Zero-dynamics torque alpha(x) [N m]: keeps d^2/dt^2(2 theta1 + theta2) = 0 on the pinned model."""
    return decoupling_and_alpha(p, x)[1]


def linearizing_torque(p: RobotParameters, x: np.ndarray, v: float) -> float:
    """Torque giving d^2/dt^2(2 theta1 + theta2) = v exactly on the pinned model: alpha + v / beta."""
    beta, a = decoupling_and_alpha(p, x)
    return a + v / beta


def pinned_dynamics(p: RobotParameters, x: np.ndarray, u: float) -> np.ndarray:
    """dx/dt of the pinned model for torque u."""
    Mt, ht = pinned_terms(p, x)
    acc = np.linalg.solve(Mt, np.array([0.0, u]) - ht)
    return np.array([x[2], x[3], acc[0], acc[1]])


def jacobian_linearization(
    p: RobotParameters, eq: Equilibrium, step: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of the pinned model under u = alpha(x) + v about the equilibrium (central differences).

    The closed loop f(x, v) = pinned_dynamics(x, alpha(x) + v) is differentiated with
    central differences of step ``step`` (truncation error O(step^2), about 1e-12 here).
    """
    xe = np.array([eq.theta1, eq.theta2, 0.0, 0.0])

    def f(x: np.ndarray, v: float) -> np.ndarray:
        return pinned_dynamics(p, x, alpha(p, x) + v)

    A = np.empty((4, 4))
    for j in range(4):
        d = np.zeros(4)
        d[j] = step
        A[:, j] = (f(xe + d, 0.0) - f(xe - d, 0.0)) / (2 * step)
    b = (f(xe, step) - f(xe, -step)) / (2 * step)
    return A, b


def controllability_matrix(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[b, A b, A^2 b, ..., A^{n-1} b]."""
    cols = [b]
    for _ in range(A.shape[0] - 1):
        cols.append(A @ cols[-1])
    return np.column_stack(cols)


def ackermann_gain(A: np.ndarray, b: np.ndarray, poles: Sequence[complex]) -> np.ndarray:
    """Row vector k with eig(A + b k) = poles, by Ackermann's formula.

    Exact for repeated poles (unlike `scipy.signal.place_poles`, which refuses a pole of
    multiplicity greater than the number of inputs). Raises `np.linalg.LinAlgError`
    when (A, b) is not controllable.
    """
    n = A.shape[0]
    C = controllability_matrix(A, b)
    if np.linalg.matrix_rank(C) < n:
        raise np.linalg.LinAlgError("(A, b) is not controllable")
    coeffs = np.real(np.poly(np.asarray(poles, dtype=complex)))
    pA = np.zeros_like(A)
    for c in coeffs:
        pA = pA @ A + c * np.eye(n)
    en = np.zeros(n)
    en[-1] = 1.0
    K = np.linalg.solve(C.T, en) @ pA  # e_n^T C^{-1} p(A)
    return -K


@dataclass(frozen=True)
class RegulatorDesign:
    """Linearization, gain and diagnostics of the stance regulator about an equilibrium."""

    equilibrium: Equilibrium
    A: np.ndarray
    b: np.ndarray
    k: np.ndarray
    poles: tuple[complex, ...]
    controllability_condition: float

    @property
    def closed_loop(self) -> np.ndarray:
        return self.A + np.outer(self.b, self.k)


def design_regulator(p: RobotParameters, eq: Equilibrium, poles: Sequence[complex]) -> RegulatorDesign:
    """Linearize about ``eq`` and place the closed-loop poles (default the paper's four at -5 1/s)."""
    A, b = jacobian_linearization(p, eq)
    C = controllability_matrix(A, b)
    k = ackermann_gain(A, b, poles)
    return RegulatorDesign(eq, A, b, k, tuple(complex(z) for z in poles), float(np.linalg.cond(C)))


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angle difference wrapped to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def pinned_state(state: np.ndarray) -> np.ndarray:
    """(theta1, theta2, dtheta1, dtheta2) of the full 8-state."""
    return state[[2, 3, 6, 7]]


class StanceRegulator:
    """u = alpha(x) + k (x - w(t) - 2 pi m), evaluated on the pinned model in every mode (Section 2.1).

    The angle errors are followed continuously while the law acts. When it takes over
    (`take_over`: the start of a run, a landing, the end of a rest) the whole turns
    m = (m1, m2, 0, 0) are fixed so that both angle errors start in [-pi, pi), e.g. m2 = -n
    after a flight that turned theta2 by -2 pi n; they stay fixed until the law takes over
    again or is replaced. Its `reference` is w(t) + 2 pi m, so the state minus the reference
    is the error it acts on. (An error wrapped to [-pi, pi) at every instant would jump by
    2 pi where it passes +-pi, and the torque with it by 2 pi |k|, about 2000 N m with the
    paper's poles: a kick that throws the foot off the ground.)

    With ``entry_time`` > 0 the reference itself also starts where the law takes over: at
    (t0, x0) it becomes the `Approach` from x0 (angles less the turns 2 pi m) to the target,
    w(t) = target(t) + d(t) with d decaying critically damped with time constant
    ``entry_time``, so the error x - w - 2 pi m starts at 0 and the torque at alpha(x0): no
    jump of k (x - w) when the law takes over away from its target.

    Parameters
    ----------
    p : RobotParameters
    design : RegulatorDesign
        Gain k and the equilibrium it was designed about.
    target : Orbit, Equilibrium or Approach
        w(t): an orbit of Eqs. 1-4, the equilibrium itself, or an `Approach` to either.
    torque_limit : float or None
        Saturation |u| <= torque_limit [N m].
    singular_tol : float
        |beta(x)| falling to this ends the run with outcome ``controller_singular``: a located
        event (`guards`). The torque itself is refused only below `SINGULAR_FLOOR` times it, so
        that the integrator's trial stages past the crossing still get one and the event is
        located on an accepted step.
    t_ref0 : float
        Time [s] at which the reference's own clock is zero.
    entry_time : float
        0: w(t) is the target from the moment the law takes over. > 0 (an Orbit or Equilibrium
        target): w(t) starts at the state where it takes over and settles on the target with
        this time constant [s] (see above).
    """

    def __init__(
        self,
        p: RobotParameters,
        design: RegulatorDesign,
        target: Orbit | Equilibrium | Approach,
        torque_limit: float | None = None,
        singular_tol: float = 1e-6,
        t_ref0: float = 0.0,
        entry_time: float = 0.0,
    ) -> None:
        if not (entry_time >= 0.0 and math.isfinite(entry_time)):
            raise ValueError(f"entry_time must be a finite number >= 0 [s], got {entry_time!r}")
        if entry_time > 0.0 and isinstance(target, Approach):
            raise ValueError("entry_time needs an Orbit or Equilibrium target, not an Approach")
        self.p, self.design, self.target = p, design, target
        self.torque_limit, self.singular_tol, self.t_ref0 = torque_limit, singular_tol, t_ref0
        self.entry_time = float(entry_time)
        self._k = design.k
        #: 2 pi (m1, m2) [rad] taken off the angle errors; None until the law takes over.
        self.angle_offset: np.ndarray | None = None
        #: The reference from the state where the law took over (``entry_time`` > 0), else None.
        self.entry: Approach | None = None

    def take_over(self, t: float, state: np.ndarray) -> None:
        """Start acting at time t [s] from the full 8-``state``: fix the whole turns taken off the
        angle errors so that they start in [-pi, pi), and with ``entry_time`` > 0 start the
        reference at the state (see the class docstring)."""
        self.entry = None
        x = pinned_state(np.asarray(state, dtype=float))
        e = x[0:2] - self.w(t)[0:2]
        self.angle_offset = 2.0 * math.pi * np.floor((e + math.pi) / (2.0 * math.pi))
        if self.entry_time > 0.0:
            start = x.copy()
            start[0:2] -= self.angle_offset
            self.entry = Approach(self.target, t, start, self.entry_time, self.t_ref0)  # type: ignore[arg-type]

    def release(self) -> None:
        """Forget the turns fixed by `take_over` (the next call takes over at its own state)."""
        self.angle_offset = None
        self.entry = None

    def on_start(self, t: float, state: np.ndarray) -> None:
        """As a controller of its own: forget an earlier run's turns (the first torque takes over)."""
        self.release()

    def on_transition(self, t: float, state: np.ndarray, before: Mode | None, after: Mode) -> None:
        """As a controller of its own: take over at the start of a run (``before`` None)."""
        if before is None:
            self.take_over(t, state)

    def on_touchdown(self, t: float, state: np.ndarray) -> None:
        """As a controller of its own: take over again at a landing, from the post-impact ``state``
        (the flight may have turned the leg)."""
        self.take_over(t, state)

    def w(self, t: float) -> np.ndarray:
        """Reference (theta1, theta2, dtheta1, dtheta2) at time t."""
        if self.entry is not None:
            return self.entry.state(t)
        if isinstance(self.target, Approach):
            return self.target.state(t)
        return target_state(self.target, t, self.t_ref0)

    def __call__(self, t: float, state: np.ndarray, mode: Mode) -> float:
        x = pinned_state(state)
        beta, a = decoupling_and_alpha_kernel(self.p.array, np.ascontiguousarray(state, dtype=float))
        if abs(beta) < SINGULAR_FLOOR * self.singular_tol:
            raise ControllerFailure(
                "controller_singular",
                f"decoupling term {{H1,{{H0,2theta1+theta2}}}} = {beta:.3g} at t = {t:.6g} s, "
                f"theta1 = {x[0]:.4f}, theta2 = {x[1]:.4f} rad",
                "decoupling_near_zero",
            )
        if self.angle_offset is None:  # the first torque of a run is asked before its start is reported
            self.take_over(t, state)
        u = a + float(self._k @ (x - self.reference(t, mode)))
        if self.torque_limit is not None:
            u = min(max(u, -self.torque_limit), self.torque_limit)
        return u

    def reference(self, t: float, mode: Mode) -> np.ndarray:
        """w(t) + 2 pi m: the (theta1, theta2, dtheta1, dtheta2) the law drives the state to
        (w(t) itself before it has taken over)."""
        w = self.w(t)
        if self.angle_offset is not None:
            w[0:2] += self.angle_offset
        return w

    def compiled_law(self, mode: Mode) -> tuple | None:
        """(kernel, parameters) of this law for the compiled integrator (`twolink.control.laws`),
        with the turns fixed when it took over (`take_over` must have been called)."""
        if self.angle_offset is None:
            raise RuntimeError("StanceRegulator.compiled_law before take_over: its angle errors have no branch yet")
        t_ref0 = self.t_ref0
        a = self.entry if self.entry is not None else self.target
        if isinstance(a, Approach) and isinstance(a.target, Orbit):
            target = ("orbit_approach", a.target, [a.t0, *a.offset0, a.tau])
            t_ref0 = a.t_ref0
        elif isinstance(a, Approach):
            target = ("approach", [a.equilibrium.theta1, a.equilibrium.theta2, a.t0, *a.start, a.tau])
        else:
            target = a
        return regulator_law(self._k, self.torque_limit, self.singular_tol, t_ref0, target, self.angle_offset)

    def guards(self, mode: Mode) -> list[Guard]:
        """Located event: |beta| falling to singular_tol ends the run as ``controller_singular``."""
        def g(t: float, s: np.ndarray) -> float:
            return abs(decoupling_and_alpha_kernel(self.p.array, np.ascontiguousarray(s, dtype=float))[0]) - self.singular_tol

        def explain(t: float, s: np.ndarray) -> tuple[str, str, dict]:
            beta = float(decoupling_and_alpha_kernel(self.p.array, np.ascontiguousarray(s, dtype=float))[0])
            x = pinned_state(s)
            return (f"decoupling term {{H1,{{H0,2theta1+theta2}}}} = {beta:.4g} at t = {t:.6g} s, theta1 = "
                    f"{x[0]:.4f}, theta2 = {x[1]:.4f} rad: |beta| at or below singular_tol = {self.singular_tol:.4g} "
                    "(the feedback alpha(x) needs 1/beta)",
                    "decoupling_near_zero", {"beta": beta, "singular_tol": float(self.singular_tol)})

        return [Guard("controller_singular", g, -1.0, code=GUARD_LAW, explain=explain)]


def target_state(target: Equilibrium | Orbit, t: float, t_ref0: float = 0.0) -> np.ndarray:
    """(theta1, theta2, dtheta1, dtheta2) of an orbit of Eqs. 1-4 at t [s] on its clock t - t_ref0,
    or of the equilibrium point."""
    if isinstance(target, Orbit):
        return target.state(t - t_ref0)
    return np.array([target.theta1, target.theta2, 0.0, 0.0])


def critically_damped(e0: np.ndarray, de0: np.ndarray, r: float, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Free response (e, de/dt) of e'' + (2 / tau) e' + e / tau^2 = 0 from (e0, de0) after r [s] >= 0.

    e(r) = (e0 + (de0 + e0 / tau) r) exp(-r / tau): critically damped with time constant tau [s].
    """
    decay = math.exp(-r / tau)
    b = de0 + e0 / tau
    e = (e0 + b * r) * decay
    de = (b - (e0 + b * r) / tau) * decay
    return e, de


@dataclass(frozen=True)
class Approach:
    """A reference that leaves a given state and settles on a target: the equilibrium or an orbit.

    w(t) = target(t) + d(t): the offset d = (d_theta1, d_theta2, its rates) of the state at
    ``t0`` from the target there follows the critically damped free response
    d(t) = (d0 + (dd0 + d0 / tau) r) exp(-r / tau), r = t - t0 (`critically_damped`), so the
    reference starts exactly at that state (no torque jump from the regulator's error term)
    and reaches the target after a few ``tau``. The target is the equilibrium point (the
    soft recovery after a landing, ``recovery_time``) or an orbit of Eqs. 1-4 on its own clock
    t - ``t_ref0`` (the smooth start of an excitation, ``excitation_time``).
    """

    target: Equilibrium | Orbit
    t0: float
    start: np.ndarray  # (theta1, theta2, dtheta1, dtheta2) at t0 [rad, rad/s], angles within pi of the target
    tau: float
    t_ref0: float = 0.0  # the orbit's clock zero [s] (an Orbit target only)

    @property
    def equilibrium(self) -> Equilibrium:
        """The equilibrium of the target."""
        return self.target if isinstance(self.target, Equilibrium) else self.target.equilibrium

    def target_state(self, t: float) -> np.ndarray:
        """The target's (theta1, theta2, dtheta1, dtheta2) at time t [s] (`target_state`)."""
        return target_state(self.target, t, self.t_ref0)

    @cached_property
    def offset0(self) -> np.ndarray:
        """(d0, dd0): the start's offset from the target at t0 (angles [rad], rates [rad/s])."""
        return np.asarray(self.start, dtype=float) - self.target_state(self.t0)

    def state(self, t: float) -> np.ndarray:
        d0 = self.offset0
        e, de = critically_damped(d0[0:2], d0[2:4], max(t - self.t0, 0.0), self.tau)
        w = self.target_state(t)
        return np.array([w[0] + e[0], w[1] + e[1], w[2] + de[0], w[3] + de[1]])


def orbit_ground_force(p: RobotParameters, orbit: Orbit, samples: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Ground force (Fx, Fy) [N] needed along one period of ``orbit`` on the pinned model (Figure 4).

    On the orbit the regulator's v vanishes, so u = alpha(w(t)).
    """
    from ..model.contact import stance_dynamics

    ts = np.linspace(0.0, orbit.period, samples)
    W = orbit.state(ts)
    F = np.empty((samples, 2))
    for i in range(samples):
        s = np.array([0.0, 0.0, W[0, i], W[1, i], 0.0, 0.0, W[2, i], W[3, i]])
        F[i] = stance_dynamics(p, s, alpha(p, W[:, i]))[1]
    return ts, F


