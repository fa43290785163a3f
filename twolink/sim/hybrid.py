"""Hybrid, event-driven simulation of the two-link robot.

Each continuous phase is integrated with `scipy.integrate.solve_ivp` (adaptive
Runge-Kutta, tolerances from the caller) until a terminal guard of `twolink.sim.events`
fires; the transition logic here picks the next contact mode, applies the impact map at
touchdown and restarts the integration from the located event state.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .controller import Controller, ControllerFailure
from ..model.contact import consistent_ground_mode, mode_dynamics
from ..model.impact import impact_map
from ..model.kinematics import heights
from ..model.parameters import RobotParameters
from ..model.state import DX, DY, Y, Mode
from .events import Guard, mode_guards
from .trajectory import Event, Trajectory

#: Height below which a foot counts as on the ground at the start of a run [m].
GROUND_TOL = 1e-12


@dataclass(frozen=True)
class SimulationOptions:
    """Integration settings (SI units).

    Attributes
    ----------
    t_final : float
        End time [s].
    rtol, atol : float
        solve_ivp tolerances.
    max_step : float
        Largest integration step [s]; bounds how brief an excursion the guards can miss.
    sample_rate : float
        Output samples per second [Hz] (plus one sample each side of every event).
    method : str
        solve_ivp method (``RK45``, ``DOP853``, ...).
    chatter_window, chatter_count : float, int
        More than ``chatter_count`` mode changes within ``chatter_window`` seconds end the
        run with outcome ``chattering`` instead of looping.
    """

    t_final: float
    rtol: float = 1e-9
    atol: float = 1e-10
    max_step: float = np.inf
    sample_rate: float = 200.0
    method: str = "RK45"
    chatter_window: float = 1e-6
    chatter_count: int = 8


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
        events.append(
            Event(t, "touchdown", Mode.FLIGHT, res.mode, res.state, {"impulse": list(res.impulse)})
        )
        state = res.state
    u = float(controller(t, state, Mode.STANCE))
    mode, direction = consistent_ground_mode(p, state, u)
    return mode, direction, state, events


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
        post = res.state
        on_touchdown = getattr(controller, "on_touchdown", None)
        if on_touchdown is not None:  # lets the controller switch before the contact mode is chosen
            on_touchdown(t, post)
        u = float(controller(t, post, res.mode))
        new_mode, new_dir = consistent_ground_mode(p, post, u)
        if new_mode is Mode.SLIDE:
            detail["direction"] = new_dir
        elif new_mode is Mode.FLIGHT:
            detail["rebound"] = True  # holding the foot down would need Fy < 0: it leaves at once
        return new_mode, new_dir, post, detail
    raise AssertionError(f"unhandled guard kind {guard.kind}")


class _Recorder:
    """Accumulates output rows segment by segment."""

    def __init__(self, controller: Controller, on_segment: Callable[[Trajectory], None] | None = None):
        self.controller, self.on_segment, self._sent = controller, on_segment, (0, 0)
        self.t: list[np.ndarray] = []
        self.states: list[np.ndarray] = []
        self.modes: list[Mode] = []
        self.u: list[float] = []
        self.force: list[tuple[float, float]] = []
        self.ref: list[np.ndarray] = []
        self._reference = getattr(controller, "reference", None)

    def add(self, phase: _Phase, ts: np.ndarray, ys: np.ndarray) -> None:
        nan4 = np.full(4, np.nan)
        for t, y in zip(ts, ys.T):
            _, force, u = phase.evaluate(float(t), y)
            self.t.append(float(t))
            self.states.append(y.copy())
            self.modes.append(phase.mode)
            self.u.append(u)
            self.force.append(force)
            r = self._reference(float(t), phase.mode) if self._reference else None
            self.ref.append(nan4 if r is None else np.asarray(r, dtype=float))

    def add_unevaluated(self, t: float, state: np.ndarray, mode: Mode) -> None:
        """A row whose torque and force could not be evaluated (the controller failed)."""
        self.t.append(float(t))
        self.states.append(state.copy())
        self.modes.append(mode)
        self.u.append(float("nan"))
        self.force.append((float("nan"), float("nan")))
        self.ref.append(np.full(4, np.nan))

    def send(self, events: list[Event], outcome: str = "running", message: str = "", reason: str = "") -> None:
        """Hand the rows and events added since the last call to ``on_segment`` (if any)."""
        (i, k), n = self._sent, len(self.t)
        if self.on_segment is not None and (n > i or len(events) > k):
            self._sent = (n, len(events))
            piece = _Recorder(self.controller)
            piece.t, piece.states, piece.modes = self.t[i:], self.states[i:], self.modes[i:]
            piece.u, piece.force, piece.ref = self.u[i:], self.force[i:], self.ref[i:]
            self.on_segment(piece.trajectory(events[k:], outcome, message, reason))

    def trajectory(self, events: list[Event], outcome: str, message: str, reason: str = "") -> Trajectory:
        self.send(events, outcome, message, reason)  # the last piece
        n = len(self.t)
        return Trajectory(
            t=np.asarray(self.t, dtype=float),
            state=np.asarray(self.states, dtype=float).reshape(n, 8),
            mode=self.modes,
            u=np.asarray(self.u, dtype=float),
            force=np.asarray(self.force, dtype=float).reshape(n, 2),
            reference=np.asarray(self.ref, dtype=float).reshape(n, 4),
            events=events,
            outcome=outcome,
            message=message,
            reason=reason,
        )


def _with_progress(
    f: Callable[[float, np.ndarray], np.ndarray], progress: Callable[[float], None]
) -> Callable[[float, np.ndarray], np.ndarray]:
    """``f`` reporting each evaluation time to ``progress``."""
    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        progress(t)
        return f(t, y)

    return rhs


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
    faster than ``options.chatter_*`` allow, or the outcome of a `ControllerFailure`.
    ``on_segment``, when given, receives the run as it is computed: after each continuous
    phase a `Trajectory` of the samples and events since the last call (outcome
    ``running``; the last piece carries the run's outcome). Concatenated, the pieces are
    the returned trajectory.
    """
    state = np.asarray(initial_state, dtype=float).copy()
    if state.shape != (8,):
        raise ValueError(f"initial state must have 8 entries, got shape {state.shape}")
    if state[Y] < -GROUND_TOL:
        raise ValueError(f"the foot starts below the ground (y = {state[Y]:.3g} m)")
    t = float(t0)
    events: list[Event] = [Event(t, "start", None, None, state.copy())]
    rec = _Recorder(controller, on_segment)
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

    grid = np.arange(0.0, options.t_final + 0.5 / options.sample_rate, 1.0 / options.sample_rate)
    grid = grid[grid <= options.t_final]
    switch_times: list[float] = []
    outcome, message, reason = "completed", f"reached t_final = {options.t_final:g} s", ""

    while True:
        rec.send(events)
        pending: tuple[float, np.ndarray, Mode] | None = None
        located: tuple[float, Guard, np.ndarray] | None = None
        phase = _Phase(p, controller, mode, direction)
        guards = mode_guards(p, mode, direction, phase.force)
        guards += list(getattr(controller, "guards", lambda m: [])(mode))
        t_eval = np.append(grid[(grid > t) & (grid < options.t_final)], options.t_final)
        rhs = phase.rhs if progress is None else _with_progress(phase.rhs, progress)
        try:
            rec.add(phase, np.array([t]), state[:, None])
            sol = solve_ivp(
                rhs, (t, options.t_final), state, method=options.method, t_eval=t_eval,
                events=[g.as_solve_ivp_event() for g in guards], rtol=options.rtol,
                atol=options.atol, max_step=options.max_step,
            )
            if sol.status == -1:
                outcome, message = "integration_failed", f"t = {t:.6g} s: {sol.message}"
                break
            ts, ys = np.asarray(sol.t, dtype=float), np.asarray(sol.y, dtype=float)
            if ts.size:
                rec.add(phase, ts, ys.reshape(8, ts.size))
            if sol.status == 0:
                break
            fired = [(te[0], i) for i, te in enumerate(sol.t_events) if te.size]
            t_ev, idx = min(fired)
            y_ev = sol.y_events[idx][0]
            guard = guards[idx]
            if guard.kind not in ("cone_exit", "slip_stop", "liftoff", "touchdown"):
                events.append(Event(t_ev, guard.kind, mode, None, y_ev.copy(), dict(guard.detail or {})))
                outcome = "fell" if guard.kind == "fell" else guard.kind
                message = f"{guard.kind} at t = {t_ev:.6g} s" + (
                    f" ({guard.detail['mass']} reached the ground)" if guard.kind == "fell" else ""
                )
                rec.add(phase, np.array([t_ev]), y_ev[:, None])
                break
            rec.add(phase, np.array([t_ev]), y_ev[:, None])
            located = (t_ev, guard, y_ev)
            new_mode, new_dir, new_state, detail = _after_event(p, controller, guard, t_ev, y_ev, mode, direction)
            located = None
            events.append(Event(t_ev, guard.kind, mode, new_mode, new_state.copy(), detail))
            pending = (t_ev, new_state, new_mode)
            if on_transition is not None:
                on_transition(t_ev, new_state, mode, new_mode)
            pending = None
        except ControllerFailure as failure:
            outcome, message, reason = failure.outcome, failure.message, failure.reason
            if located is not None:  # the controller failed while the event was being resolved
                t_ev, guard, y_ev = located
                events.append(Event(t_ev, guard.kind, mode, None, y_ev.copy(), {"ended": failure.outcome}))
            if pending is not None:  # keep a row on the far side of the event that was entered
                rec.add_unevaluated(*pending)
            elif not rec.t:
                rec.add_unevaluated(t, state, mode)
            break
        switch_times.append(t_ev)
        recent = [s for s in switch_times if s >= t_ev - options.chatter_window]
        if len(recent) > options.chatter_count:
            outcome = "chattering"
            message = (
                f"{len(recent)} mode changes within {options.chatter_window:g} s at t = {t_ev:.9g} s "
                f"(last: {mode.value} -> {new_mode.value} on {guard.kind})"
            )
            break
        t, state, mode, direction = t_ev, new_state, new_mode, new_dir
        if t >= options.t_final:
            break
    return rec.trajectory(events, outcome, message, reason)
