"""Guard functions of the hybrid simulator, one small pure function per event kind.

Each guard is ``g(t, state) -> float``; the simulator hands them to
`scipy.integrate.solve_ivp` as terminal events with a direction. solve_ivp finds a
guard's zero only where its sign changes between two accepted steps, to
root-finding precision on the step's dense output (interpolation error of the
Runge-Kutta method, well below the tolerances). It cannot see a guard that touches
zero and returns within one step (a grazing contact, or a force that dips out of the
friction cone and back inside one step); lower ``max_step`` if such brief excursions
matter.

Event kinds by mode:

* stance: ``cone_exit`` (mu_s Fy - Fx or mu_s Fy + Fx falls through zero);
* slide: ``slip_stop`` (slip velocity reaches zero), ``liftoff`` (Fy falls to zero);
* flight: ``touchdown`` (foot height falls to zero);
* every mode: ``fell`` (the joint or the tip reaches the ground).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..model.kinematics import heights
from ..model.parameters import RobotParameters
from ..model.state import DX, Mode

ForceFn = Callable[[float, np.ndarray], tuple[float, float]]

# Guard codes: the compiled form of each guard (`twolink.sim.compiled` evaluates them).
GUARD_TOUCHDOWN = 0  #: foot height y
GUARD_CONE_PLUS = 1  #: mu_s Fy - Fx
GUARD_CONE_MINUS = 2  #: mu_s Fy + Fx
GUARD_SLIP_STOP = 3  #: direction * dx
GUARD_LIFTOFF = 4  #: Fy
GUARD_FELL_JOINT = 5  #: joint height
GUARD_FELL_TIP = 6  #: tip height
GUARD_LAW = 7  #: the compiled control law's own guard value (e.g. |beta| - singular_tol)


@dataclass(frozen=True)
class Guard:
    """A terminal event: its kind, the guard function and the crossing direction.

    ``code`` names the same guard for the compiled integrator (``GUARD_*``; None: the guard
    exists only in Python, and a phase with it runs on the reference integrator).
    ``explain``, for a guard that ends the run, gives ``(message, reason, detail)`` at the
    located state: the run's message and reason and the end event's detail (None: a
    generic ``<kind> at t = ...`` message and no reason).
    """

    kind: str
    fn: Callable[[float, np.ndarray], float]
    direction: float
    detail: dict | None = None
    code: int | None = None
    explain: Callable[[float, np.ndarray], tuple[str, str, dict]] | None = None

    def as_solve_ivp_event(self) -> Callable[[float, np.ndarray], float]:
        def event(t: float, y: np.ndarray) -> float:
            return self.fn(t, y)

        event.terminal = True  # type: ignore[attr-defined]
        event.direction = self.direction  # type: ignore[attr-defined]
        return event


def fall_guards(p: RobotParameters) -> list[Guard]:
    """The joint or the tip reaching the ground ends the run."""
    return [
        Guard("fell", lambda t, s: heights(p, s)[1], -1.0, {"mass": "joint"}, GUARD_FELL_JOINT),
        Guard("fell", lambda t, s: heights(p, s)[2], -1.0, {"mass": "tip"}, GUARD_FELL_TIP),
    ]


def stance_guards(p: RobotParameters, force: ForceFn) -> list[Guard]:
    """Leaving the static friction cone on either side (|Fx| = mu_s Fy)."""
    return [
        Guard("cone_exit", lambda t, s: p.mu_s * force(t, s)[1] - force(t, s)[0], -1.0, {"side": "+x"},
              GUARD_CONE_PLUS),
        Guard("cone_exit", lambda t, s: p.mu_s * force(t, s)[1] + force(t, s)[0], -1.0, {"side": "-x"},
              GUARD_CONE_MINUS),
    ]


def slide_guards(direction: int, force: ForceFn) -> list[Guard]:
    """Slip velocity reaching zero; the normal force reaching zero."""
    return [
        Guard("slip_stop", lambda t, s: direction * s[DX], -1.0, code=GUARD_SLIP_STOP),
        Guard("liftoff", lambda t, s: force(t, s)[1], -1.0, code=GUARD_LIFTOFF),
    ]


def flight_guards() -> list[Guard]:
    """The foot reaching the ground moving down."""
    return [Guard("touchdown", lambda t, s: s[1], -1.0, code=GUARD_TOUCHDOWN)]


def mode_guards(p: RobotParameters, mode: Mode, direction: int, force: ForceFn) -> list[Guard]:
    """All guards active in ``mode``."""
    if mode is Mode.STANCE:
        own = stance_guards(p, force)
    elif mode is Mode.SLIDE:
        own = slide_guards(direction, force)
    else:
        own = flight_guards()
    return own + fall_guards(p)
