"""Guard functions of the hybrid simulator, one small pure function per event kind.

Each guard is ``g(t, state) -> float``, a terminal event with a direction, located as
`scipy.integrate.solve_ivp` locates events: only where its sign changes between two
accepted steps, to root-finding precision on the step's dense output (interpolation error
of the Runge-Kutta method, well below the tolerances). It cannot see a guard that touches
zero and returns within one step (a grazing contact, or a force that dips out of the
friction cone and back inside one step); lower ``max_step`` if such brief excursions
matter.

One rule differs from solve_ivp's, in both integrators (`start_probe_time`,
`leaves_zero_away`): a guard that is *exactly* zero at the start of a step. solve_ivp
counts that zero as a crossing when the guard is across by the step's end, and its root
finder returns the start itself, so the event fires where the phase began, on the state
the previous event left. That happens where a phase starts on its own guard: the touchdown
guard (foot height) after an impact whose contact mode is flight (the foot left the ground
tangentially, dy = 0 with an upward acceleration), the slip_stop guard (slip velocity) of a
slide that starts from rest. If the guard comes back within the first step, the event at
the start changes nothing and the same transition is taken again, at the same instant,
without end (the run used to end ``chattering``: nine mode changes within 1 µs). Here the
guard is probed just inside the step (at `start_probe_time`, on the dense output): when it
has moved to the side it crosses *from* (it leaves zero away from its crossing), the zero at
the start is no event, and the crossing is searched from the probe on, so the event found
is the guard's return (the foot's touchdown after its brief flight, the slip's stop), or an
earlier event of another guard. The simulator marks the event that ends such a phase
(detail ``grazing``: the guard's kind) and counts them (metric ``grazing_resolved``).

What this rule can and cannot find: it acts only on a guard that is exactly zero at the
step's start (a transition sets it so: y = 0 and dy = 0 after an impact, dx = 0 where a slip
starts); a guard a rounding error away from zero is an ordinary guard. The side it leaves to
is read from the dense output one probe interval into the step (2.2e-14 s per second of
|t| + |h|), where the interpolant is exact at the start and has the method's order inside:
a guard whose leading term there is below the interpolation error (an acceleration from rest
that is itself zero to the tolerances) may be read on the wrong side, and then fires at the
start as before. A guard that leaves to its crossed side (the foot accelerating into the
ground from rest, when no contact mode is consistent) fires at the start, as in solve_ivp; if
the transition then repeats itself, the run still ends ``chattering``. Like every guard, it
cannot see a return to zero within one step that leaves the guard's sign at the step's end
unchanged.

The repeated events this rule removes all fell at one instant, with zero impulse: no Zeno
accumulation (impacts converging to a time) was involved. With the paper's plastic impact (the
foot's velocity is zero after it) a Zeno sequence of impacts would need every flight between
them to start from a foot at rest accelerating upward (no ground force can hold it), so its limit
would be a contact whose normal force is zero. With a coefficient of restitution the foot bounces
and a genuine accumulation exists (the bouncing ball); `twolink.sim.zeno` detects it and the
simulator continues from its limit. Its late bounces, whose flights are shorter than the first
integration step, start on their own touchdown guard (y = 0, moving up) and so end with an event
marked ``grazing``, like the cases above.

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

from ..model.jit import jit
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

#: Where a guard exactly zero at a step's start is probed: this many machine epsilons of
#: |t| + |h| into the step (SUNDIALS' root tolerance, 100 uround (|t| + |h|); SUNDIALS' root
#: finders treat a guard zero at t0 alike, probing it at max(that, h / 10) and, where it is still
#: zero, ignoring it until it leaves zero, so they never report an event at t0).
START_PROBE_EPS = 100.0
_EPS = 2.220446049250313e-16  # float64 machine epsilon


@jit
def start_probe_time(t_old: float, t: float) -> float:
    """Time [s] just inside the step [t_old, t] where a guard exactly zero at t_old is probed.

    `START_PROBE_EPS` epsilons of |t_old| + |h| into the step, and never past its middle: a step
    shorter than that (|t| of 4e4 s or more at the Zeno horizon) is probed at its midpoint, inside
    the dense output and ahead of the bracket's end.
    """
    h = t - t_old
    return t_old + min(START_PROBE_EPS * _EPS * (abs(t_old) + abs(h)), 0.5 * h)


@jit
def leaves_zero_away(g_probe: float, direction: float) -> bool:
    """True when a guard, zero at a step's start and ``g_probe`` at the probe, has moved to the
    side it crosses from (positive for a falling guard, ``direction`` < 0): its zero at the
    start is then no crossing (see the module docstring). A guard without a direction never does.
    """
    return g_probe * direction < 0.0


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
