"""Hybrid, event-driven simulation of the two-link robot.

Each continuous phase is integrated by an adaptive Runge-Kutta method until a terminal guard
of `twolink.sim.events` fires; the transition logic here picks the next contact mode,
applies the impact map at touchdown and restarts the integration from the located event
state. Two integrators give the same result:

* ``method="compiled"`` (default): scipy's RK45 with solve_ivp's event location, compiled
  with numba (`twolink.sim.compiled`); right-hand side, torque law and guards are compiled,
  and the phase returns to Python only at events;
* ``method="RK45"`` / ``"DOP853"`` / ``"RK23"``: the reference, scipy's solver classes driven
  step by step exactly as `scipy.integrate.solve_ivp` drives them (events located by
  ``brentq`` on the step's dense output, output samples from the dense output).

Both locate events by solve_ivp's rule but one: a guard exactly zero at a step's start (a phase
that starts on its own guard: the foot leaving the ground tangentially after an impact, a slip
starting from rest) is no event there when it leaves zero away from its crossing; its crossing is
searched from just after the start (`twolink.sim.events`). The event that ends such a phase
carries detail ``grazing`` (the guard's kind). solve_ivp's rule took the zero as the event, at the
phase's start, and the same transition repeated there until the run ended ``chattering``.

With a coefficient of restitution (``robot.restitution`` > 0) a touchdown can bounce: the impact
leaves the foot moving up and the flight goes on (detail ``bounce``). Bounces that shrink
geometrically toward a time t_inf (a Zeno accumulation of impacts, the bouncing ball's) are
followed until the flights still to come add up to less than ``options.zeno_horizon``; the run
then continues from their limit on the ground, in the contact mode the contact logic finds there
(event ``zeno``), or ends ``chattering`` where no ground mode is consistent. `twolink.sim.zeno`
says what the detector can and cannot find.

A controller may schedule a change of its torque law (``next_law_change()``, e.g. the end of
a gait's rest): the torque, and so the right-hand side, jumps there, so both integrators end
the integration interval exactly at that time, the controller changes its law
(``on_law_change``) and the integration starts afresh there, in the same contact mode (no
event, no extra output row) or, where the new torque breaks the contact, through the event
that fires there (``cone_exit``, ``liftoff``, ``slip_stop``; detail ``law_change``).

Output samples are produced as the integration passes them, so memory grows with the
simulated time reached, not with ``t_final``; a work budget (right-hand-side evaluations,
steps, wall time) ends a run that would not finish with outcome ``budget_exceeded``; it also
bounds the simulations a controller starts while the run goes on (they are nested in it).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from contextvars import ContextVar
from dataclasses import dataclass

import numpy as np

from .controller import Controller, ControllerFailure
from ..model.contact import consistent_ground_mode, mode_dynamics
from ..model.impact import ImpactResult, impact_map
from ..model.kinematics import heights
from ..model.parameters import RobotParameters
from ..model.state import DX, DY, Y, Mode
from .events import GUARD_LAW, Guard, leaves_zero_away, mode_guards, start_probe_time
from .trajectory import Event, Trajectory
from .zeno import ZENO_FLIGHTS, ZENO_HORIZON, ZENO_RATIO_TOL, accumulation

#: Height below which a foot counts as on the ground at the start of a run [m].
GROUND_TOL = 1e-12
#: The reference integrators (scipy's solver classes, as `solve_ivp` names them).
REFERENCE_METHODS = ("RK45", "DOP853", "RK23")
METHODS = ("compiled", *REFERENCE_METHODS)


def _reference_solver(method: str) -> type:
    """scipy's solver class of a reference method (``compiled`` falls back to ``RK45``).

    Imported here, not at the top: a run on the compiled method never loads scipy.integrate.
    """
    import scipy.integrate

    return getattr(scipy.integrate, method if method in REFERENCE_METHODS else "RK45")
#: Steps of the compiled integrator between two returns to Python (progress, wall-time budget).
COMPILED_CHUNK_STEPS = 4000
_EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class SimulationOptions:
    """Integration settings (SI units).

    Attributes
    ----------
    t_final : float
        End time [s].
    rtol, atol : float
        Relative and absolute tolerances of the Runge-Kutta error control (as solve_ivp's;
        rtol below 100 eps is raised to 100 eps, as scipy does).
    max_step : float
        Largest integration step [s]; bounds how brief an excursion the guards can miss.
    sample_rate : float
        Output samples per second [Hz] (plus one sample each side of every event).
    method : str
        ``compiled`` (numba RK45, the default) or a reference scipy method (``RK45``,
        ``DOP853``, ``RK23``). ``compiled`` follows ``RK45`` step for step (events to 1e-8 s,
        states to 1e-7 on the committed experiments; `tests/test_compiled.py`); a phase
        whose controller has no compiled law (``compiled_law``) runs on ``RK45``.
    chatter_window, chatter_count : float, int
        More than ``chatter_count`` mode changes within ``chatter_window`` seconds end the
        run with outcome ``chattering`` instead of looping (the bounces of a geometric
        accumulation of impacts are not counted: `twolink.sim.zeno`).
    zeno_flights, zeno_ratio_tol, zeno_horizon : int, float, float
        An accumulation of impacts (`twolink.sim.zeno`): the last ``zeno_flights`` flights
        between bounces shrinking with ratios within ``zeno_ratio_tol`` of each other make it
        geometric; once its extrapolated remainder is below ``zeno_horizon`` [s], the run
        continues from its limit on the ground (event ``zeno``). ``zeno_horizon = 0`` never
        jumps: the bounces are followed down to where rounding can no longer separate them.
    max_rhs_evals : int
        Work budget: right-hand-side evaluations of the whole run (all phases, and the
        simulations its controller starts while it runs: see `simulate`). When the
        integration reaches it the run ends with outcome ``budget_exceeded`` at the time
        reached, keeping the trajectory so far. The default, 2e6, is ~40 times what a
        4 s hop needs and ~2 s of compiled integration.
    max_steps : int or None
        Work budget in accepted integration steps (None: no limit).
    max_wall_time : float or None
        Work budget in wall-clock seconds of the integration (None: no limit); checked after
        every step (reference methods) or every `COMPILED_CHUNK_STEPS` steps (compiled).
    """

    t_final: float
    rtol: float = 1e-9
    atol: float = 1e-10
    max_step: float = np.inf
    sample_rate: float = 200.0
    method: str = "compiled"
    chatter_window: float = 1e-6
    chatter_count: int = 8
    zeno_flights: int = ZENO_FLIGHTS
    zeno_ratio_tol: float = ZENO_RATIO_TOL
    zeno_horizon: float = ZENO_HORIZON
    max_rhs_evals: int = 2_000_000
    max_steps: int | None = None
    max_wall_time: float | None = None

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.zeno_flights < 3:
            raise ValueError(f"zeno_flights must be at least 3, got {self.zeno_flights}")
        if not (self.zeno_horizon >= 0.0 and self.zeno_ratio_tol >= 0.0):
            raise ValueError(f"zeno_horizon and zeno_ratio_tol must be >= 0, got {self.zeno_horizon!r}, "
                             f"{self.zeno_ratio_tol!r}")


class _Phase:
    """Right-hand side and contact force of one continuous phase, memoised per state."""

    def __init__(self, p: RobotParameters, controller: Controller, mode: Mode, direction: int):
        self.p, self.controller, self.mode, self.direction = p, controller, mode, direction
        self._key: tuple[float, bytes] | None = None
        self._value: tuple[np.ndarray, tuple[float, float], float] | None = None

    def evaluate(self, t: float, y: np.ndarray) -> tuple[np.ndarray, tuple[float, float], float]:
        key = (t, y.tobytes())
        if key != self._key:
            u = float(self.controller(t, y, self.mode))
            dy, force = mode_dynamics(self.p, y, u, self.mode, self.direction)
            self._key, self._value = key, (dy, force, u)
        return self._value  # type: ignore[return-value]

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        return self.evaluate(t, y)[0]

    def force(self, t: float, y: np.ndarray) -> tuple[float, float]:
        return self.evaluate(t, y)[1]


def _initial_mode(
    p: RobotParameters, controller: Controller, t: float, state: np.ndarray
) -> tuple[Mode, int, np.ndarray, list[Event]]:
    """Contact mode at the start; a foot at ground level moving down first goes through the impact map."""
    if state[Y] > GROUND_TOL or (state[Y] >= -GROUND_TOL and state[DY] > 0.0):
        return Mode.FLIGHT, 0, state, []
    state = state.copy()
    state[Y] = 0.0
    events: list[Event] = []
    if state[DY] < 0.0:
        res = impact_map(p, state)
        on_touchdown = getattr(controller, "on_touchdown", None)
        if on_touchdown is not None:
            on_touchdown(t, res.state)
        events.append(Event(t, "touchdown", Mode.FLIGHT, res.mode, res.state,
                            _impact_detail(p, res, {"impulse": list(res.impulse)})))
        state = res.state
        if res.mode is Mode.FLIGHT:  # it bounces (restitution > 0)
            return Mode.FLIGHT, 0, state, events
    u = float(controller(t, state, Mode.STANCE))
    mode, direction = consistent_ground_mode(p, state, u)
    return mode, direction, state, events


def _impact_detail(p: RobotParameters, res: ImpactResult, detail: dict) -> dict:
    """``detail`` of a touchdown with ``bounce`` (the foot leaves the ground moving up) and the
    ``restitution`` applied where `impact_map` lowered it to create no energy."""
    if res.mode is Mode.FLIGHT:
        detail["bounce"] = True
    if res.restitution != p.restitution:
        detail["restitution"] = res.restitution
    return detail


def _accumulation_limit(
    p: RobotParameters, controller: Controller, t: float, state: np.ndarray
) -> tuple[np.ndarray, Mode, int]:
    """(limit state, mode, direction) at the limit t [s] of an accumulation of bounces whose last
    post-impact state is ``state``: the foot on the ground (y = dy = 0), the rest as it was, in the
    contact mode consistent there (``FLIGHT``: none is; `twolink.sim.zeno`)."""
    limit = state.copy()
    limit[Y] = 0.0
    limit[DY] = 0.0
    u = float(controller(t, limit, Mode.STANCE))
    mode, direction = consistent_ground_mode(p, limit, u)
    return limit, mode, direction


def _chattering(switch_times: list[float], t: float, options: SimulationOptions) -> int | None:
    """The number of mode changes within ``chatter_window`` up to t [s] when it exceeds ``chatter_count``, else None."""
    recent = sum(1 for s in switch_times if s >= t - options.chatter_window)
    return recent if recent > options.chatter_count else None


def _with_grazing(detail: dict, grazing: str | None) -> dict:
    """``detail`` with ``grazing``: the kind of the guard whose exact zero at the start of the phase
    this event ends was no event, because the guard left it away from its crossing (`twolink.sim.events`)."""
    return {**detail, "grazing": grazing} if grazing is not None else detail


def _after_event(
    p: RobotParameters, controller: Controller, guard: Guard, t: float, state: np.ndarray,
    mode: Mode, direction: int,
) -> tuple[Mode, int, np.ndarray, dict]:
    """Next mode after ``guard`` fired in ``mode`` at (t, state)."""
    detail = dict(guard.detail or {})
    if guard.kind == "cone_exit":
        # At the cone boundary sticking is excluded: its margin is zero to rounding.
        u = float(controller(t, state, Mode.SLIDE))
        new_mode, new_dir = consistent_ground_mode(p, state, u, allow_stance=False)
        if new_mode is Mode.SLIDE:
            detail["direction"] = new_dir
        return new_mode, new_dir, state.copy(), detail
    if guard.kind == "slip_stop":
        state = state.copy()
        state[DX] = 0.0
        u = float(controller(t, state, Mode.STANCE))
        new_mode, new_dir = consistent_ground_mode(p, state, u)
        if new_mode is Mode.SLIDE:
            detail["direction"] = new_dir
        return new_mode, new_dir, state, detail
    if guard.kind == "liftoff":
        state = state.copy()
        state[DY] = 0.0
        return Mode.FLIGHT, 0, state, detail
    if guard.kind == "touchdown":
        state = state.copy()
        state[Y] = 0.0
        res = impact_map(p, state)
        detail["impulse"] = list(res.impulse)
        _impact_detail(p, res, detail)
        post = res.state
        on_touchdown = getattr(controller, "on_touchdown", None)
        if on_touchdown is not None:  # lets the controller switch before the contact mode is chosen
            on_touchdown(t, post)
        if res.mode is Mode.FLIGHT:  # it bounces (restitution > 0)
            return Mode.FLIGHT, 0, post, detail
        u = float(controller(t, post, res.mode))
        new_mode, new_dir = consistent_ground_mode(p, post, u)
        if new_mode is Mode.SLIDE:
            detail["direction"] = new_dir
        elif new_mode is Mode.FLIGHT:
            detail["rebound"] = True  # holding the foot down would need Fy < 0: it leaves at once
        return new_mode, new_dir, post, detail
    raise AssertionError(f"unhandled guard kind {guard.kind}")


class _Recorder:
    """Accumulates output rows in blocks (one block per batch of samples)."""

    def __init__(self, controller: Controller, on_segment: Callable[[Trajectory], None] | None = None):
        self.controller, self.on_segment, self._sent = controller, on_segment, (0, 0)
        self.blocks: list[tuple[np.ndarray, np.ndarray, Mode, np.ndarray, np.ndarray, np.ndarray]] = []
        self.n = 0
        self._reference = getattr(controller, "reference", None)

    def send(self, events: list[Event], outcome: str = "running", message: str = "", reason: str = "") -> None:
        """Hand the rows and events added since the last call to ``on_segment`` (if any)."""
        (i, k) = self._sent
        if self.on_segment is not None and (len(self.blocks) > i or len(events) > k):
            self._sent = (len(self.blocks), len(events))
            piece = _Recorder(self.controller)
            piece.blocks = self.blocks[i:]
            piece.n = sum(len(b[0]) for b in piece.blocks)
            self.on_segment(piece.trajectory(events[k:], outcome, message, reason))

    def add_block(self, ts: np.ndarray, ys: np.ndarray, mode: Mode, u: np.ndarray, force: np.ndarray,
                  ref: np.ndarray) -> None:
        """Rows already evaluated: times (n,), states (n, 8), torques (n,), forces (n, 2), references (n, 4)."""
        if len(ts):
            self.blocks.append((ts, ys, mode, u, force, ref))
            self.n += len(ts)

    def add(self, phase: _Phase, ts: np.ndarray, ys: np.ndarray) -> None:
        """Rows at times ``ts`` with states ``ys`` (8, n), torque and force evaluated in ``phase``."""
        n = len(ts)
        u = np.empty(n)
        force = np.empty((n, 2))
        ref = np.full((n, 4), np.nan)
        for i, (t, y) in enumerate(zip(ts, ys.T)):
            _, f, u[i] = phase.evaluate(float(t), y)
            force[i] = f
            r = self._reference(float(t), phase.mode) if self._reference else None
            if r is not None:
                ref[i] = r
        self.add_block(np.asarray(ts, dtype=float).copy(), np.array(ys.T, dtype=float), phase.mode, u, force, ref)

    def add_unevaluated(self, t: float, state: np.ndarray, mode: Mode) -> None:
        """A row whose torque and force could not be evaluated (the controller failed)."""
        self.add_block(np.array([float(t)]), np.asarray(state, dtype=float).reshape(1, 8).copy(), mode,
                       np.array([np.nan]), np.full((1, 2), np.nan), np.full((1, 4), np.nan))

    def trajectory(self, events: list[Event], outcome: str, message: str, reason: str = "") -> Trajectory:
        self.send(events, outcome, message, reason)  # the last piece

        def cat(i: int, shape: tuple[int, ...]) -> np.ndarray:
            return np.concatenate([b[i] for b in self.blocks]) if self.blocks else np.empty(shape)

        modes: list[Mode] = []
        for b in self.blocks:
            modes.extend([b[2]] * len(b[0]))
        return Trajectory(
            t=cat(0, (0,)), state=cat(1, (0, 8)), mode=modes, u=cat(3, (0,)), force=cat(4, (0, 2)),
            reference=cat(5, (0, 4)), events=events, outcome=outcome, message=message, reason=reason,
        )


class _Budget:
    """Work done so far against `SimulationOptions`' budget, and against the enclosing run's.

    A simulation started while another one runs in the same thread (by the other's controller:
    the predictive rejoin's predictions) is nested in it: it stops where its own budget or what
    is left of the enclosing run's runs out, whichever comes first, and its work counts as the
    enclosing run's too (`simulate` adds it there when the nested run returns). The enclosing
    run waits while the nested one runs, so what it has left is fixed at the nested run's start.
    """

    def __init__(self, options: SimulationOptions, enclosing: _Budget | None = None):
        self.options, self.enclosing = options, enclosing
        self.rhs_evals = 0
        self.steps = 0
        self.start = time.perf_counter()
        self.own_deadline = math.inf if options.max_wall_time is None else self.start + options.max_wall_time
        self.max_rhs_evals: float = options.max_rhs_evals
        self.max_steps: float = math.inf if options.max_steps is None else options.max_steps
        self.deadline = self.own_deadline
        if enclosing is not None:
            self.max_rhs_evals = min(self.max_rhs_evals, enclosing.max_rhs_evals - enclosing.rhs_evals)
            self.max_steps = min(self.max_steps, enclosing.max_steps - enclosing.steps)
            self.deadline = min(self.deadline, enclosing.deadline)

    def wall_exceeded(self) -> bool:
        return time.perf_counter() >= self.deadline

    def exceeded(self, rhs_evals: int, steps: int) -> bool:
        """True when the run, with ``rhs_evals`` / ``steps`` of the current phase added, is over budget."""
        return self.rhs_evals + rhs_evals >= self.max_rhs_evals or self.steps + steps >= self.max_steps

    def message(self, t: float) -> str:
        o = self.options
        if self.rhs_evals >= self.max_rhs_evals:
            what = f"{self.rhs_evals} right-hand-side evaluations ({_limit('max_rhs_evals', o.max_rhs_evals, self.max_rhs_evals)})"
        elif self.steps >= self.max_steps:
            what = f"{self.steps} integration steps ({_limit('max_steps', o.max_steps, self.max_steps)})"
        else:
            left = o.max_wall_time if self.deadline == self.own_deadline else self.deadline - self.start
            what = (f"{time.perf_counter() - self.start:.3g} s of wall time "
                    f"({_limit('max_wall_time', o.max_wall_time, left, ' s')})")
        return f"work budget exceeded at t = {t:.6g} s of t_final = {o.t_final:g} s: {what}"


def _limit(name: str, own: float | None, left: float | None, unit: str = "") -> str:
    """``name = own`` (unit), and what the enclosing run had left where that was less."""
    def text(v: float) -> str:
        return f"{v:g}{unit}" if isinstance(v, float) else f"{v}{unit}"

    limit = f"no {name}" if own is None else f"{name} = {text(own)}"
    if left is None or own is not None and left >= own:
        return limit
    return f"{limit}, what the enclosing run had left: {text(left)}"


#: The budget of the simulation running in this thread (context), if any (`simulate`).
_RUNNING: ContextVar[_Budget | None] = ContextVar("twolink_simulation", default=None)


@dataclass
class _PhaseEnd:
    """How a phase's integration ended: ``finished`` (t_final), ``event``, ``failed``, ``budget``.

    ``passed_zero``: index of the first guard whose exact zero at a step's start the phase did
    not take as an event, because the guard left it away from its crossing (`twolink.sim.events`);
    -1 when none.
    """

    status: str
    t: float
    state: np.ndarray
    index: int = -1
    message: str = ""
    passed_zero: int = -1


def _first_sample_index(t: float, dt: float) -> int:
    """Smallest k with k * dt > t: the next output sample after t (the grid is k * dt)."""
    k = math.floor(t / dt)
    while k * dt <= t:
        k += 1
    while k > 0 and (k - 1) * dt > t:
        k -= 1
    return k


def _guard_root(g: Callable[[float], float], t_lo: float, t: float) -> float:
    """Root of a guard on a step's dense output in [t_lo, t] by brentq (xtol = rtol = 4 eps) [s].

    ``t_lo`` is the step's start, or the probe just after it where the guard was exactly zero at the
    start and left zero away from its crossing (`twolink.sim.events`). The guard changed sign between
    t_lo and the step's end; where, by rounding, it has the same sign at both ends on the dense output
    (brentq refuses), the event is at the step's end, t.
    """
    from scipy.optimize import brentq  # the reference path only

    try:
        return brentq(g, t_lo, t, xtol=4 * _EPS, rtol=4 * _EPS)
    except ValueError:
        if np.sign(g(t_lo)) * np.sign(g(t)) <= 0:
            raise
        return t


def _reference_phase(
    phase: _Phase, guards: list[Guard], t0: float, state: np.ndarray, options: SimulationOptions,
    budget: _Budget, rec: _Recorder, progress: Callable[[float], None] | None,
    t_stop: float | None = None, start_row: bool = True,
) -> _PhaseEnd:
    """One phase on a scipy solver, stepped exactly as `solve_ivp` steps it with terminal events.

    The phase ends (``finished``) at ``t_stop`` (default t_final): a scheduled change of the
    controller's law, where the right-hand side jumps, is the end of an integration interval,
    never inside a step. Output samples k / sample_rate in (t0, t_final), and t_final itself
    when reached, come from each step's dense output as the step passes them (solve_ivp's
    ``t_eval``), so nothing is allocated for the part of the run not reached. ``start_row``:
    a row at t0 (not after a law change, which is not an event: the rows stay the sample grid).
    """
    if start_row:
        rec.add(phase, np.array([t0]), state[:, None])
    rhs = phase.rhs if progress is None else _with_progress(phase.rhs, progress)
    solver = _reference_solver(options.method)(  # compiled falls back to its reference
        rhs, t0, state, options.t_final if t_stop is None else t_stop, max_step=options.max_step,
        rtol=max(options.rtol, 100 * _EPS), atol=options.atol,
    )
    events = [g.fn for g in guards]
    directions = np.array([g.direction for g in guards], dtype=float)
    g = np.array([ev(t0, state) for ev in events], dtype=float)
    dt = 1.0 / options.sample_rate
    k = _first_sample_index(t0, dt)
    steps = 0
    passed = -1
    while True:
        solver.step()
        if solver.status == "failed":
            budget.rhs_evals += solver.nfev
            budget.steps += steps
            return _PhaseEnd("failed", solver.t, solver.y, message=f"t = {solver.t:.6g} s: {solver.message}",
                             passed_zero=passed)
        steps += 1
        t_old, t, y = solver.t_old, solver.t, solver.y
        sol = None
        end = "finished" if solver.status == "finished" else ""
        index = -1
        g_new = np.array([ev(t, y) for ev in events], dtype=float)
        up = (g <= 0) & (g_new >= 0)
        down = (g >= 0) & (g_new <= 0)
        active = np.nonzero(up & (directions > 0) | down & (directions < 0) | (up | down) & (directions == 0))[0]
        if active.size:
            sol = solver.dense_output()
            roots = []
            for i in active:
                lo = t_old
                if g[i] == 0.0:  # a zero at the start is no crossing when the guard leaves it away (events.py)
                    tp = start_probe_time(t_old, t)
                    if leaves_zero_away(events[i](tp, sol(tp)), directions[i]):
                        lo = tp
                        passed = int(i) if passed < 0 else passed
                roots.append(_guard_root(lambda tt, e=events[i]: e(tt, sol(tt)), lo, t))
            first = int(np.argmin(roots))  # the first of equal roots: the lowest guard index
            index, t = int(active[first]), float(roots[first])
            y = sol(t)
            end = "event"
        g = g_new
        times = []
        while k * dt <= t and k * dt < options.t_final:
            times.append(k * dt)
            k += 1
        if t >= options.t_final:
            times.append(options.t_final)
        if times:
            if sol is None:
                sol = solver.dense_output()
            ts = np.array(times)
            rec.add(phase, ts, sol(ts))
        if end == "event":
            rec.add(phase, np.array([t]), y[:, None])
        if end:
            budget.rhs_evals += solver.nfev
            budget.steps += steps
            return _PhaseEnd(end, t, np.array(y, dtype=float), index, passed_zero=passed)
        if budget.exceeded(solver.nfev, steps) or budget.wall_exceeded():
            budget.rhs_evals += solver.nfev
            budget.steps += steps
            return _PhaseEnd("budget", t, np.array(y, dtype=float), passed_zero=passed)


def _compiled_phase(
    law: tuple, p: RobotParameters, controller: Controller, mode: Mode, direction: int, guards: list[Guard],
    t0: float, state: np.ndarray, options: SimulationOptions, budget: _Budget, rec: _Recorder,
    progress: Callable[[float], None] | None, t_stop: float | None = None, start_row: bool = True,
) -> _PhaseEnd:
    """One phase on the compiled RK45 (`twolink.sim.compiled`); the same result as `_reference_phase`."""
    from . import compiled as c
    from ..model.state import MODE_CODE

    kernel, lp = law
    pa = p.array
    code = MODE_CODE[mode]
    codes = np.array([g.code for g in guards], dtype=np.int64)
    dirs = np.array([g.direction for g in guards], dtype=float)
    ws = np.zeros(c.WORKSPACE_BASE + len(guards))
    rtol = max(options.rtol, 100 * _EPS)
    dt = 1.0 / options.sample_rate
    ws[c._T] = float(t0)
    ws[c._Y:c._Y + 8] = state
    start = True
    while True:
        status, index, *rows = c.phase_advance(
            kernel, pa, lp, code, int(direction), codes, dirs, ws, float(options.t_final if t_stop is None else t_stop),
            float(options.t_final),
            rtol, float(options.atol), float(options.max_step), dt, COMPILED_CHUNK_STEPS,
            float(budget.max_rhs_evals - budget.rhs_evals),
            float(min(budget.max_steps, 2**62) - budget.steps), start,
        )
        if start and status == c.LAW_FAILED and np.isnan(rows[2][0]):  # no torque at the start: no row
            _law_failure(controller, float(t0), np.array(state, dtype=float), mode)
        if start and not start_row:
            rows = [r[1:] for r in rows]
        start = False
        rec.add_block(rows[0], rows[1], mode, rows[2], rows[3], rows[4])
        t = float(ws[c._T])
        y = ws[c._Y:c._Y + 8].copy()
        if progress is not None:
            progress(t)
        if status == c.RUNNING and not budget.wall_exceeded():
            continue
        budget.rhs_evals += int(ws[c._NFEV])
        budget.steps += int(ws[c._NSTEP])
        if status == c.LAW_FAILED:
            _law_failure(controller, t, y, mode)
        passed = int(ws[c._Z])
        if status == c.FINISHED:
            return _PhaseEnd("finished", t, y, passed_zero=passed)
        if status == c.EVENT:
            return _PhaseEnd("event", t, y, int(index), passed_zero=passed)
        if status == c.STEP_FAILED:
            return _PhaseEnd("failed", t, y, message=f"t = {t:.6g} s: Required step size is less than spacing "
                                                     "between numbers.", passed_zero=passed)
        return _PhaseEnd("budget", t, y, passed_zero=passed)


def _law_guard_below_zero(guards: list[Guard], t: float, state: np.ndarray) -> int | None:
    """Index of the first controller guard (code GUARD_LAW, falling) already below zero at (t, state), else None.

    Such a guard ends the run where it falls through zero; one that starts a phase below zero has
    no crossing for the integrator to locate, so the phase ends at its start.
    """
    for i, g in enumerate(guards):
        if g.code == GUARD_LAW and g.direction < 0 and g.fn(t, state) < 0.0:
            return i
    return None


def _law_failure(controller: Controller, t: float, state: np.ndarray, mode: Mode) -> None:
    """Raise the controller's own `ControllerFailure` where its compiled law could not give a torque."""
    controller(t, state, mode)
    raise ControllerFailure("controller_singular", f"the compiled control law failed at t = {t:.6g} s",
                            "compiled_law_failed")


def _with_progress(
    f: Callable[[float, np.ndarray], np.ndarray], progress: Callable[[float], None]
) -> Callable[[float, np.ndarray], np.ndarray]:
    """``f`` reporting each evaluation time to ``progress``."""
    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        progress(t)
        return f(t, y)

    return rhs


def _next_law_change(controller: Controller, t: float, state: np.ndarray) -> float | None:
    """Time [s] after t of the controller's next scheduled law change (``next_law_change()``), else None.

    A change already due at t (an event landed exactly on it) is made here, before the phase starts.
    """
    scheduled = getattr(controller, "next_law_change", None)
    t_change = scheduled() if scheduled is not None else None
    if t_change is not None and t_change <= t:
        controller.on_law_change(t, state)  # type: ignore[attr-defined]
        t_change = scheduled()  # type: ignore[misc]
    return t_change if t_change is not None and t_change > t else None


def _mode_after_law_change(
    p: RobotParameters, controller: Controller, t: float, state: np.ndarray, mode: Mode, direction: int,
) -> tuple[Mode, int, str | None]:
    """(mode, direction, event kind) after the controller's law changed at (t, state) in ``mode``.

    The torque jumps there, and with it the contact force: a foot on the ground is checked
    for the contact mode consistent with the new torque (`consistent_ground_mode`). Where it
    differs, the event is the guard that fires at t (the force left the cone, Fy fell below
    zero, the slip stopped); the kind is None where the mode stays.
    """
    if mode is Mode.FLIGHT:
        return mode, direction, None
    u = float(controller(t, state, mode))
    new_mode, new_dir = consistent_ground_mode(p, state, u)
    if (new_mode, new_dir) == (mode, direction):
        return mode, direction, None
    if new_mode is Mode.FLIGHT:
        return new_mode, new_dir, "liftoff"
    return new_mode, new_dir, "cone_exit" if new_mode is Mode.SLIDE else "slip_stop"


def _phase_law(controller: Controller, mode: Mode, guards: list[Guard], options: SimulationOptions) -> tuple | None:
    """The compiled law of this phase, or None when the phase runs on a reference method."""
    if options.method != "compiled" or any(g.code is None for g in guards):
        return None
    compiled_law = getattr(controller, "compiled_law", None)
    return None if compiled_law is None else compiled_law(mode)


def simulate(
    p: RobotParameters,
    controller: Controller,
    initial_state: np.ndarray,
    options: SimulationOptions,
    t0: float = 0.0,
    progress: Callable[[float], None] | None = None,
    on_segment: Callable[[Trajectory], None] | None = None,
) -> Trajectory:
    """Simulate the hybrid robot from ``initial_state`` until ``options.t_final`` or an ending event.

    Returns a `Trajectory` whose ``outcome`` is ``completed`` when t_final is reached,
    ``fell`` when the joint or tip touches the ground, ``chattering`` when modes switch
    faster than ``options.chatter_*`` allow or impacts accumulate where no ground contact mode
    is consistent (an accumulation with a consistent limit is continued from it: event
    ``zeno``, `twolink.sim.zeno`), ``budget_exceeded`` when the work budget of
    ``options`` runs out first (the trajectory then ends at the time reached),
    ``integration_failed`` when the step size underflows, or the outcome of a
    `ControllerFailure`. ``on_segment``, when given, receives the run as it is computed:
    after each continuous phase a `Trajectory` of the samples and events since the last call
    (outcome ``running``; the last piece carries the run's outcome). Concatenated, the pieces
    are the returned trajectory.

    A simulation started while another one runs in this thread (by that run's controller, as
    the predictive rejoin's predictions are) is nested in it: its work counts against the
    enclosing run's budget as well as its own (`_Budget`), so the budget of the outermost run
    bounds the work of all of them; `running_options` gives a controller the options of the
    run it is in, to derive its nested runs' options from.
    """
    budget = _Budget(options, _RUNNING.get())
    token = _RUNNING.set(budget)
    try:
        return _simulate(p, controller, initial_state, options, budget, t0, progress, on_segment)
    finally:
        _RUNNING.reset(token)
        if budget.enclosing is not None:
            budget.enclosing.rhs_evals += budget.rhs_evals
            budget.enclosing.steps += budget.steps


def running_options() -> SimulationOptions | None:
    """The options of the simulation running in this thread (its controller is calling), else None."""
    budget = _RUNNING.get()
    return None if budget is None else budget.options


def _simulate(
    p: RobotParameters, controller: Controller, initial_state: np.ndarray, options: SimulationOptions,
    budget: _Budget, t0: float, progress: Callable[[float], None] | None,
    on_segment: Callable[[Trajectory], None] | None,
) -> Trajectory:
    """`simulate`, counting its work in ``budget``."""
    state = np.asarray(initial_state, dtype=float).copy()
    if state.shape != (8,):
        raise ValueError(f"initial state must have 8 entries, got shape {state.shape}")
    if state[Y] < -GROUND_TOL:
        raise ValueError(f"the foot starts below the ground (y = {state[Y]:.3g} m)")
    t = float(t0)
    events: list[Event] = [Event(t, "start", None, None, state.copy())]
    rec = _Recorder(controller, on_segment)
    on_start = getattr(controller, "on_start", None)
    if on_start is not None:  # first, so that a controller used before forgets that run in any case
        on_start(t, state.copy())
    _, y_joint, y_tip = heights(p, state)
    if min(y_joint, y_tip) < 0.0:
        return rec.trajectory(events, "fell", "a mass starts below the ground")
    on_transition = getattr(controller, "on_transition", None)

    mode = Mode.FLIGHT
    try:
        mode, direction, state, start_events = _initial_mode(p, controller, t, state)
        events.extend(start_events)
        first_mode = Mode.FLIGHT if start_events else mode  # an impact at t0 follows the start
        events[0] = Event(t, "start", None, first_mode, events[0].state,
                          {"direction": direction} if direction and not start_events else {})
        if on_transition is not None:
            on_transition(t, state, None, mode)
    except ControllerFailure as failure:
        rec.add_unevaluated(t, state, mode)
        return rec.trajectory(events, failure.outcome, failure.message, failure.reason)

    switch_times: list[float] = []
    outcome, message, reason = "completed", f"reached t_final = {options.t_final:g} s", ""

    start_row = True
    grazing: str | None = None  # the guard whose zero at a phase start was no event, until an event carries it
    bounces: list[float] = []  # touchdown times of the current run of consecutive bounces (zeno.py)
    zeno = None  # the geometric accumulation those bounces form, if they do
    while True:
        rec.send(events)
        pending: tuple[float, np.ndarray, Mode] | None = None
        located: tuple[float, Guard, np.ndarray] | None = None
        try:
            t_change = _next_law_change(controller, t, state)
            t_stop = options.t_final if t_change is None else min(t_change, options.t_final)
            phase = _Phase(p, controller, mode, direction)
            guards = mode_guards(p, mode, direction, phase.force)
            guards += list(getattr(controller, "guards", lambda m: [])(mode))
            law = _phase_law(controller, mode, guards, options)
            below = _law_guard_below_zero(guards, t, state)
            if below is not None:  # e.g. |beta| already under singular_tol: no crossing left to locate
                rec.add(phase, np.array([t]), state[:, None])
                end = _PhaseEnd("event", t, state.copy(), below)
            elif law is None:
                end = _reference_phase(phase, guards, t, state, options, budget, rec, progress, t_stop, start_row)
            else:
                end = _compiled_phase(law, p, controller, mode, direction, guards, t, state, options, budget,
                                      rec, progress, t_stop, start_row)
            start_row = True
            if end.passed_zero >= 0 and grazing is None:
                grazing = guards[end.passed_zero].kind
            if end.status == "failed":
                outcome, message = "integration_failed", end.message
                break
            if end.status == "finished" and t_stop < options.t_final:  # the controller's law changes here
                t, state = end.t, end.state
                controller.on_law_change(t, state)  # type: ignore[attr-defined]
                new_mode, new_dir, kind = _mode_after_law_change(p, controller, t, state, mode, direction)
                if kind is None:  # the same contact mode: a new integration interval, not an event
                    start_row = False
                    continue
                if mode is Mode.SLIDE and new_mode is Mode.STANCE:
                    state = state.copy()
                    state[DX] = 0.0  # as after a slip_stop event: the foot is pinned
                events.append(Event(t, kind, mode, new_mode, state.copy(), _with_grazing(
                    {"law_change": True, **({"direction": new_dir} if new_mode is Mode.SLIDE else {})}, grazing)))
                grazing = None
                pending = (t, state, new_mode)
                if on_transition is not None:
                    on_transition(t, state, mode, new_mode)
                switch_times.append(t)
                if (many := _chattering(switch_times, t, options)) is not None:
                    outcome = "chattering"
                    message = (f"{many} mode changes within {options.chatter_window:g} s at t = {t:.9g} s "
                               f"(last: {mode.value} -> {new_mode.value} on {kind} at a law change)")
                    break
                mode, direction = new_mode, new_dir
                continue
            if end.status == "finished":
                break
            if end.status == "budget":
                outcome, message = "budget_exceeded", budget.message(end.t)
                events.append(Event(end.t, "budget_exceeded", mode, None, end.state.copy(), _with_grazing({}, grazing)))
                break
            t_ev, y_ev, guard = end.t, end.state, guards[end.index]
            if guard.kind not in ("cone_exit", "slip_stop", "liftoff", "touchdown"):
                detail = dict(guard.detail or {})
                outcome = "fell" if guard.kind == "fell" else guard.kind
                message = f"{guard.kind} at t = {t_ev:.6g} s" + (
                    f" ({guard.detail['mass']} reached the ground)" if guard.kind == "fell" else ""
                )
                if guard.explain is not None:
                    message, reason, more = guard.explain(t_ev, y_ev)
                    detail.update(more)
                events.append(Event(t_ev, guard.kind, mode, None, y_ev.copy(), _with_grazing(detail, grazing)))
                break
            located = (t_ev, guard, y_ev)
            new_mode, new_dir, new_state, detail = _after_event(p, controller, guard, t_ev, y_ev, mode, direction)
            located = None
            events.append(Event(t_ev, guard.kind, mode, new_mode, new_state.copy(), _with_grazing(detail, grazing)))
            grazing = None
            pending = (t_ev, new_state, new_mode)
            if on_transition is not None:
                on_transition(t_ev, new_state, mode, new_mode)
            pending = None
            if detail.get("bounce"):
                bounces.append(t_ev)
            else:
                bounces = []
            zeno = accumulation(bounces, options.zeno_flights, options.zeno_ratio_tol) if bounces else None
            if zeno is not None and zeno.remainder <= options.zeno_horizon and zeno.t_limit < options.t_final:
                t_lim = zeno.t_limit
                limit, z_mode, z_dir = _accumulation_limit(p, controller, t_lim, new_state)
                if z_mode is Mode.FLIGHT:
                    outcome = "chattering"
                    message = (f"{zeno.impacts} impacts accumulate at t = {t_lim:.9g} s (each flight {zeno.ratio:.4g} "
                               "times the one before) and no ground contact mode is consistent at their limit")
                    break
                # the rows each side of the last bounce's post-impact state and of the limit, still in flight
                rec.add(_Phase(p, controller, Mode.FLIGHT, 0), np.array([t_ev, t_lim]),
                        np.column_stack([new_state, limit]))
                z_detail: dict = {"impacts": zeno.impacts, "ratio": zeno.ratio, "t_last_impact": t_ev}
                if z_mode is Mode.SLIDE:
                    z_detail["direction"] = z_dir
                events.append(Event(t_lim, "zeno", Mode.FLIGHT, z_mode, limit.copy(), z_detail))
                pending = (t_lim, limit, z_mode)
                if on_transition is not None:
                    on_transition(t_lim, limit, Mode.FLIGHT, z_mode)
                pending = None
                t_ev, new_state, new_mode, new_dir = t_lim, limit, z_mode, z_dir
                bounces, zeno = [], None
        except ControllerFailure as failure:
            outcome, message, reason = failure.outcome, failure.message, failure.reason
            if located is not None:  # the controller failed while the event was being resolved
                t_ev, guard, y_ev = located
                events.append(Event(t_ev, guard.kind, mode, None, y_ev.copy(),
                                    _with_grazing({"ended": failure.outcome}, grazing)))
            if pending is not None:  # keep a row on the far side of the event that was entered
                rec.add_unevaluated(*pending)
            elif not rec.n:
                rec.add_unevaluated(t, state, mode)
            break
        if zeno is None:  # the bounces of a geometric accumulation are left to it, not to the chatter guard
            switch_times.append(t_ev)
        if (many := _chattering(switch_times, t_ev, options)) is not None:
            outcome = "chattering"
            message = (
                f"{many} mode changes within {options.chatter_window:g} s at t = {t_ev:.9g} s "
                f"(last: {mode.value} -> {new_mode.value} on {guard.kind})"
            )
            break
        t, state, mode, direction = t_ev, new_state, new_mode, new_dir
        if t >= options.t_final:
            break
    return rec.trajectory(events, outcome, message, reason)

