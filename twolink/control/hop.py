"""The hopping controller: excite on an orbit, plan and track the flight, recover or hop again.

Phases (Section 3.2): before the first take-off the stance regulator follows an orbit of
Eqs. 1-4; at every take-off a `FlightPlan` is made (Eqs. 5-6) and tracked by computed
torque (its polynomial up to the planned landing, then its extension with the end rate: the
switch, where the torque jumps, is a scheduled law change, `next_law_change`); after
touchdown the regulator steers to the equilibrium (w = the equilibrium point, as in the
paper's Figure 7) or, with ``recovery_time`` > 0, along an `Approach` that leaves the
landing state smoothly.

Every excitation (the start from standing, the end of each rest, the ``continuous`` gait's
rejoin at a landing) begins where the regulator takes over, away from the orbit: at the
equilibrium, or at the landing state. With ``excitation_time`` = 0 (the paper) its reference
is the orbit at once, so the error term k (x - w) makes the torque jump there by up to
hundreds of N m, which mid-run can throw the foot off; with ``excitation_time`` > 0 the
reference is the orbit plus the state's offset from it, decaying critically damped with that
time constant (`Approach`, `StanceRegulator` ``entry_time``), so the torque is continuous.

A gait (``hops`` > 1) repeats the cycle. The paper says that, since the final state equals
the initial one except for x, "this can be repeated as needed for a hopping gait"; two
ways of repeating it:

* ``rest`` (the paper's way): after a landing the robot recovers toward the equilibrium for
  ``rest_time`` seconds, then the regulator excites it again on the orbit, whose clock
  restarts so that the reference begins at the orbit's ``phase`` exactly as at the first
  excitation.
* ``continuous``: at the landing the regulator goes straight back onto the exciting orbit,
  rejoining it at the phase ``rejoin``: ``"nearest"`` (the default) is the phase whose orbit
  state w(phase) is nearest the post-impact state, in the metric
  |dtheta1|^2 + |dtheta2|^2 + (|d(dtheta1)|^2 + |d(dtheta2)|^2) / omega0^2 (angles wrapped,
  rates scaled by the orbit's small-oscillation frequency omega0 so that every term is in
  rad^2), which keeps the jump of the regulator's error, and so of the torque, at the landing
  as small as the orbit allows; a number rejoins at that fixed phase [rad]. ``"predictive"``
  chooses the phase at each landing by prediction (`HopController._predicted_phase`): every
  phase 2 pi k / `PREDICTIVE_PHASES` is tried in a simulation of the next cycle from the
  post-impact state, and the one whose next landing (post-impact) is nearest the run's first
  landing (`landing_distance`) is taken; an event-based controller acting once per hop, on
  the gait's return map. Each prediction is the run's own simulation of that cycle: it takes
  the run's options (tolerances, method, max_step, ...; only t_final differs) and its work
  counts against the run's budget (`twolink.sim.hybrid.simulate`: nested simulations), so a
  spec's ``max_rhs_evals`` bounds the predictions too; when the budget is spent the prediction
  stops and the run ends with outcome ``budget_exceeded`` as any run does.

The flight plan is made anew at every take-off. A failing hop (no solution of Eq. 6, a fall,
an early touchdown) ends the run with that outcome; ``len(landings)`` hops were completed.
After the last hop the robot recovers to the equilibrium until t_final, as after the
single hop.

A run that starts in the air (the foot above the ground) does not start with a take-off:
the flight is not planned; the joint is held at its starting angle by the computed-torque
tracker until the robot lands, then it recovers for ``rest_time`` and is excited as from a
standing start. A run whose first stance torque would need the ground to pull the foot down
(the simulator then starts it in flight at ground level, the centre of mass not rising) is
refused at once with outcome ``thrown_off`` and a message that names the torque, the force
it would need and the remedy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from ..model.contact import flight_dynamics, stance_dynamics
from ..model.kinematics import velocities
from ..model.parameters import RobotParameters
from ..model.state import Mode
from ..sim.events import Guard
from ..sim.controller import ControllerFailure
from ..sim.trajectory import Trajectory
from .flight import FlightPlan, plan_flight
from .leg_motion import TrackedPolynomial
from .stance import StanceRegulator, pinned_state, wrap_angle
from .tracker import ComputedTorque
from .zero_dynamics import Orbit

if TYPE_CHECKING:  # the simulator is imported where a prediction runs, not by 'twolink validate'
    from ..sim.hybrid import SimulationOptions

#: ``rejoin: predictive``: the orbit phases tried at a landing (2 pi k / PREDICTIVE_PHASES), the
#: bound [s] on one predicted cycle, and the rate [rad/s] that counts as 1 rad in `landing_distance`.
PREDICTIVE_PHASES = 36
PREDICTIVE_CYCLE_TIME = 3.0
PREDICTIVE_RATE_SCALE = 5.0


def landing_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Distance of two landing 8-states: theta1, theta2 [rad] (whole turns apart count as none),
    the foot's velocity (dx, dy) [m/s], and the angle rates [rad/s] over `PREDICTIVE_RATE_SCALE`."""
    d = np.concatenate([wrap_angle(np.asarray(a[2:4]) - b[2:4]), np.asarray(a[4:6]) - b[4:6],
                        (np.asarray(a[6:8]) - b[6:8]) / PREDICTIVE_RATE_SCALE])
    return float(np.linalg.norm(d))

#: A touchdown earlier than this fraction of the planned flight counts as the foot reaching the
#: ground before the planned landing (integration and tracking errors shift the landing slightly).
EARLY_TOUCHDOWN_FRACTION = 1e-3
#: Ways of repeating the hop (see the module docstring).
GAITS = ("rest", "continuous")
#: Foot height [m] at or below which a run starting in flight starts at the ground.
START_GROUND_TOL = 1e-12
#: Outcome of a run ended on purpose after the last hop (``stop_after_hops``); not a failure.
HOPS_COMPLETED = "hops_completed"
#: The simulator's outcome of a run whose work budget ran out (`twolink.sim.hybrid.simulate`).
BUDGET_EXCEEDED = "budget_exceeded"


@dataclass(frozen=True)
class _Hold:
    """theta2_d(t) = theta2_hold: a constant joint angle for the computed-torque tracker."""

    theta2: float

    def theta2_d(self, t: float) -> tuple[float, float, float]:
        return self.theta2, 0.0, 0.0


def nearest_orbit_phase(orbit: Orbit, x: np.ndarray, samples: int = 720) -> float:
    """Orbit phase [rad, in [0, 2 pi)] whose state w(phase) is nearest x = (theta1, theta2, dtheta1, dtheta2).

    Distance: wrapped angle errors and rate errors divided by omega0 (see the module
    docstring); the best of ``samples`` phases is refined by a bounded scalar minimisation.
    """
    period, omega0 = orbit.period, orbit.equilibrium.omega0
    x = np.asarray(x, dtype=float)

    def dist2(phase: np.ndarray | float) -> np.ndarray:
        w = orbit.state((np.asarray(phase) - orbit.phase) / (2.0 * math.pi) * period)
        e = (x[:, None] if w.ndim == 2 else x) - w
        return (wrap_angle(e[0]) ** 2 + wrap_angle(e[1]) ** 2
                + (e[2] ** 2 + e[3] ** 2) / omega0**2)

    grid = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
    i = int(np.argmin(dist2(grid)))
    h = 2.0 * math.pi / samples
    from scipy.optimize import minimize_scalar  # here, not at the top: building a hop controller does not call it

    res = minimize_scalar(lambda ph: float(dist2(ph)), bounds=(grid[i] - h, grid[i] + h),
                          method="bounded", options={"xatol": 1e-12})
    return float(res.x % (2.0 * math.pi))


class HopController:
    """u(t, state, mode) for one hop, or a gait of several.

    Parameters
    ----------
    excite : StanceRegulator
        Regulator following the exciting orbit until the first take-off (its ``t_ref0`` sets
        the orbit clock of the first excitation).
    recover : StanceRegulator
        Regulator toward the equilibrium after a landing.
    tracker : ComputedTorque
        Flight tracker gains.
    n_max : int
        Largest |n| searched in Eq. 6.
    coefficients : int
        Number of bump coefficients of theta2_d (see `plan_flight`).
    min_clearance : float
        Clearance [m] a flight plan must keep (see `twolink.control.prediction.clearance_margins`).
    match_takeoff_acceleration : bool
        Plan theta2_d with the joint acceleration of the last stance torque at take-off, so the
        torque is continuous there (otherwise it jumps to whatever the plan's curvature needs).
    recovery_time : float
        0 (the paper): after landing the regulator steers straight to the equilibrium. > 0: its
        reference starts at the landing state and settles on the equilibrium with this time
        constant [s] (`Approach`), which avoids the torque jump that can throw the foot off.
    excitation_time : float
        0 (the paper): an excitation's reference is the orbit from the moment it takes over.
        > 0: it starts at the state where the excitation takes over (the run's standing start,
        a rest's end, the ``continuous`` gait's rejoin right after a landing) and settles on
        the orbit with this time constant [s]: w = orbit + d, d critically damped from the
        state's offset (see the module docstring), so the torque does not jump there.
    hops : int
        Number of excited hops (1: the paper's single hop, the default).
    gait : str
        ``rest`` or ``continuous`` (see the module docstring); used when ``hops`` > 1.
    rest_time : float
        Time [s] spent recovering before the next excitation (``rest`` gait, and after the
        landing of a run that starts in the air). The default, 2 s, lets the paper's regulator
        (four poles at -5 1/s) settle: a drop from 5 m then hops like a standing start.
    rejoin : str or float
        ``"nearest"``, ``"predictive"`` (see the module docstring) or a fixed orbit phase [rad] at
        which the ``continuous`` gait rejoins the orbit after a landing.
    start : str
        ``standing``: the run starts with the excitation (or, in the air, with a held drop);
        ``landed``: the run starts at the landing of a hop of the gait (the state is the pre- or
        post-impact landing state), so it goes on as after a landing. The return map uses it.
        A controller may be reused for another run: it forgets the last one at the start
        (``on_start``).
    stop_after_hops : bool
        End the run at the touchdown that completes the last hop, before its impact, with
        outcome ``hops_completed`` (the return map's one-cycle simulations); otherwise the robot
        recovers until t_final.
    """

    def __init__(
        self, excite: StanceRegulator, recover: StanceRegulator, tracker: ComputedTorque,
        n_max: int = 3, coefficients: int = 1, min_clearance: float = 0.01,
        match_takeoff_acceleration: bool = True, recovery_time: float = 0.0,
        excitation_time: float = 0.0, hops: int = 1, gait: str = "rest", rest_time: float = 2.0,
        rejoin: str | float = "nearest", start: str = "standing", stop_after_hops: bool = False,
    ):
        if int(hops) != hops or hops < 1:
            raise ValueError(f"hops must be a whole number >= 1, got {hops!r}")
        if gait not in GAITS:
            raise ValueError(f"gait must be one of {', '.join(GAITS)}, got {gait!r}")
        if not (rest_time >= 0.0 and math.isfinite(rest_time)):
            raise ValueError(f"rest_time must be a finite number >= 0 [s], got {rest_time!r}")
        fixed = isinstance(rejoin, (int, float)) and math.isfinite(rejoin)
        if rejoin not in ("nearest", "predictive") and not fixed:
            raise ValueError(f"rejoin must be 'nearest', 'predictive' or a finite phase [rad], got {rejoin!r}")
        if start not in ("standing", "landed"):
            raise ValueError(f"start must be 'standing' or 'landed', got {start!r}")
        if not isinstance(excite.target, Orbit):
            raise ValueError("the excite regulator must follow an Orbit")
        if not (excitation_time >= 0.0 and math.isfinite(excitation_time)):
            raise ValueError(f"excitation_time must be a finite number >= 0 [s], got {excitation_time!r}")
        self.p = excite.p
        self.excite, self.recover, self.tracker, self.n_max = excite, recover, tracker, n_max
        self.coefficients, self.min_clearance = coefficients, min_clearance
        self.match_takeoff_acceleration = match_takeoff_acceleration
        self.recovery_time = recovery_time
        self.excitation_time = float(excitation_time)
        # the first excitation from standing: ``excite`` itself, or its copy entering the orbit smoothly
        self._first = excite if self.excitation_time == 0.0 else self._excitation(excite.t_ref0)
        # the law after a landing: ``recover`` itself, or its copy whose reference leaves the landing
        # state (StanceRegulator entry_time, started where it takes over)
        self._landed = recover if recovery_time == 0.0 else _copy(recover, entry_time=recovery_time)
        self.hops, self.gait, self.rest_time, self.rejoin = int(hops), gait, float(rest_time), rejoin
        self.start, self.stop_after_hops = start, stop_after_hops
        self._run_options: SimulationOptions | None = None  # the simulation options of the run this controller is in (on_start)
        self.reset()

    def reset(self) -> None:
        """Forget earlier runs (the simulator calls this through ``on_start`` and ``on_transition`` at the start)."""
        self.plans: list[FlightPlan] = []
        #: Touchdown times [s] of the planned flights that landed (the hops completed).
        self.landings: list[float] = []
        #: (start time [s], orbit clock zero t_ref0 [s]) of every excitation of the run.
        self.excitations: list[tuple[float, float]] = []
        #: Orbit phase [rad] rejoined after each landing of the ``continuous`` gait.
        self.rejoin_phases: list[float] = []
        self._first_landing: np.ndarray | None = None  # the target of rejoin "predictive"
        self._plan: FlightPlan | None = None
        self._plan_ended = False  # the planned landing time has passed: the plan's extension is tracked
        self.excite.release()  # each law fixes its turns when it takes over (StanceRegulator.take_over)
        self._first.release()
        self.recover.release()
        self._landed.release()
        # the stance regulator in use (for a run starting at a landing: set from its first state)
        self._law: StanceRegulator | None = self._first if self.start == "standing" else None
        self._next: tuple[float, StanceRegulator] | None = None  # the law taking over at a time
        self._hold: _Hold | None = None  # joint held in a flight that did not start with a take-off
        self._rest_ends: set[float] = set()

    @property
    def stance(self) -> StanceRegulator | None:
        """The stance regulator in use: excitation, recovery, or (continuous gait) the rejoined orbit.

        During a rest whose end is scheduled this is the recovery regulator; `stance_at`
        gives the law at a given time.
        """
        return self._law

    def stance_at(self, t: float) -> StanceRegulator:  # type: ignore[return]
        """The stance regulator acting at time t [s] (the next excitation once a rest has ended).

        At the rest's end itself the recovery law still acts: the simulator ends the phase there
        (`next_law_change`), so the last step of the rest sees no torque jump.
        """
        if self._next is not None and t > self._next[0]:
            return self._next[1]
        return self._law

    def next_law_change(self) -> float | None:
        """Time [s] of the next scheduled change of the torque law, else None.

        The end of the current rest, or, in a planned flight, the planned landing t_takeoff + T,
        where the tracker switches from the plan's polynomial to its extension (theta2_d'' jumps
        there; the real touchdown comes a little later). The simulator ends the integration
        interval there and calls `on_law_change`.
        """
        times = []
        if self._next is not None:
            times.append(self._next[0])
        if self._plan is not None and not self._plan_ended:
            times.append(self._plan.t_landing)
        return min(times) if times else None

    def on_law_change(self, t: float, state: np.ndarray) -> None:
        """A scheduled change is due at t [s]: the rest has ended (the excitation becomes the stance law),
        or the planned landing has passed (the tracker follows the plan's extension)."""
        if self._next is not None and t >= self._next[0]:
            self._act(self._next[1], t, state)
        if self._plan is not None and not self._plan_ended and t >= self._plan.t_landing:
            self._plan_ended = True

    @property
    def flight_reference(self) -> TrackedPolynomial | None:
        """What the tracker follows in the current planned flight, for every t: the plan's polynomial
        until the planned landing, its extension after it (`FlightPlan.extension`); None without a plan."""
        if self._plan is None:
            return None
        return self._plan.extension if self._plan_ended else self._plan.polynomial

    @property
    def law_changes(self) -> list[float]:
        """Times [s] at which the stance law changed between events: the ends of the rests.

        With ``excitation_time`` 0 the torque jumps there (the excitation's reference starts away
        from the robot), so an integral of it over time is best split there
        (`twolink.control.gait.segment_integral`).
        """
        return sorted(self._rest_ends)

    def __call__(self, t: float, state: np.ndarray, mode: Mode) -> float:
        if self._law is None:  # start="landed": the simulator asks for a torque before the run starts
            self._after_landing(t, state, counted=False)
        if mode is Mode.FLIGHT and self._plan is not None:
            return self.tracker.torque(self.p, self.flight_reference, t, state)  # type: ignore[arg-type]
        if mode is Mode.FLIGHT and self._hold is not None:
            return self.tracker.torque(self.p, self._hold, t, state)  # type: ignore[arg-type]
        return self.stance_at(t)(t, state, mode)

    # ------------------------------------------------------------------ transitions

    def on_start(self, t: float, state: np.ndarray) -> None:
        """Forget earlier runs before the simulator asks for this run's first torque (`reset`), and
        keep the run's simulation options (the predictive rejoin's predictions derive theirs from them)."""
        from ..sim.hybrid import running_options  # the simulator is running: no import cost

        self._run_options = running_options()
        self.reset()

    def on_transition(self, t: float, state: np.ndarray, before: Mode | None, after: Mode) -> None:
        if before is None:  # the start of a run
            self.reset()
            if self.start == "landed":
                self._after_landing(t, state, counted=False)
            elif after is Mode.FLIGHT:
                self._start_in_flight(t, state)
            else:
                self._act(self._first, t, state)
                self.excitations.append((t, self.excite.t_ref0))
            return
        if self._next is not None and t >= self._next[0]:  # a scheduled rest has ended
            self._act(self._next[1], t, state)
        if before is not Mode.FLIGHT and after is Mode.FLIGHT:  # a take-off from the ground
            acc0 = None
            if self.match_takeoff_acceleration:
                u = self.stance_at(t)(t, state, before)  # the torque just before take-off
                acc0 = float(flight_dynamics(self.p, state, u)[0][7])
            self._plan_takeoff(t, state, acc0)

    def _plan_takeoff(self, t: float, state: np.ndarray, acc0: float | None) -> None:
        try:
            self._plan = plan_flight(
                self.p, t, state, self.n_max, self.coefficients, self.min_clearance, acc0,
                max_torque=self.tracker.torque_limit,
            )
        except ControllerFailure as failure:
            raise self._in_gait(failure) from None
        self._plan_ended = False
        if self._next is not None:  # a rest interrupted by a take-off does not excite afterwards
            self._rest_ends.discard(self._next[0])
            self.excitations.pop()
            self._next = None
        self.plans.append(self._plan)

    def _start_in_flight(self, t: float, state: np.ndarray) -> None:
        """A run that starts in flight: a take-off at ground level, a drop, or a foot thrown off."""
        if state[1] > START_GROUND_TOL:
            self._hold = _Hold(float(state[3]))  # a drop: no take-off to plan a flight from
            return
        vy = float(velocities(self.p, state).com[1])
        if vy > 0.0:  # leaving the ground with the centre of mass rising: a take-off
            self.excitations.append((t, self.excite.t_ref0))
            self._plan_takeoff(t, state, None)
            return
        law = self.stance_at(t)
        u = law(t, state, Mode.STANCE)
        fy = stance_dynamics(self.p, state, u)[1][1]
        gap = float(np.max(np.abs(wrap_angle(pinned_state(state)[0:2] - law.w(t)[0:2]))))
        raise ControllerFailure(
            "thrown_off",
            f"at t = {t:.6g} s the stance regulator's torque u = {u:.4g} N m would need the ground to "
            f"pull the foot down (Fy = {fy:.4g} N), so the foot leaves the ground at once with the centre "
            f"of mass not rising (v_y = {vy:.3g} m/s): there is no take-off to plan a flight from. The "
            f"reference starts {gap:.3g} rad from the start state and the regulator's gain is "
            f"|k| = {np.linalg.norm(law.design.k):.3g}; slower poles (controller.poles) or a start "
            f"nearer the reference avoid this",
            "torque_lifts_foot_at_start",
        )

    def on_touchdown(self, t: float, state: np.ndarray) -> None:
        """Landing of a planned flight: check its time, then recover, rest or rejoin the orbit."""
        if self._hold is not None:  # the landing of a drop: recover, then excite
            self._hold = None
            self._rest_then_excite(t, state)
            return
        if self._plan is None or self._plan.t_takeoff > t:  # a bounce, or a plan of an earlier run
            return
        early = self._plan.t_landing - t
        if early > EARLY_TOUCHDOWN_FRACTION * self._plan.T:
            raise self._in_gait(ControllerFailure(
                "fell", f"the foot reached the ground at t = {t:.6g} s, {early:.4g} s before the planned landing",
                "early_touchdown",
            ))
        self.landings.append(t)
        self._plan = None
        if self.stop_after_hops and len(self.landings) >= self.hops:
            raise ControllerFailure(
                HOPS_COMPLETED, f"{len(self.landings)} hop(s) completed at t = {t:.6g} s (stopped at the landing)",
                "stop_after_hops",
            )
        self._after_landing(t, state, counted=True)

    def _after_landing(self, t: float, state: np.ndarray, counted: bool) -> None:
        """The stance law after a landing at (t, post-impact ``state``)."""
        more = not counted or len(self.landings) < self.hops  # another hop of the gait follows
        if more and self.gait == "continuous":
            phase = self._rejoin_phase(t, state)
            orbit: Orbit = self.excite.target  # type: ignore[assignment]
            t_ref0 = t - (phase - orbit.phase) / (2.0 * math.pi) * orbit.period
            self._act(self._excitation(t_ref0), t, state)
            self.excitations.append((t, t_ref0))
            self.rejoin_phases.append(phase)
        elif more:
            self._rest_then_excite(t, state)
        else:
            self._act(self._landed, t, state)

    def _act(self, law: StanceRegulator, t: float, state: np.ndarray) -> None:
        """``law`` takes over at (t, state) as the stance law in force, none scheduled after it."""
        law.take_over(t, state)
        self._law, self._next = law, None

    def _rest_then_excite(self, t: float, state: np.ndarray) -> None:
        self._act(self._landed, t, state)
        t_go = t + self.rest_time
        self._next = (t_go, self._excitation(t_go))
        self.excitations.append((t_go, t_go))
        self._rest_ends.add(t_go)

    def _excitation(self, t_ref0: float) -> StanceRegulator:
        base = self.excite
        return StanceRegulator(base.p, base.design, base.target, torque_limit=base.torque_limit,
                               singular_tol=base.singular_tol, t_ref0=t_ref0, entry_time=self.excitation_time)

    def _rejoin_phase(self, t: float, state: np.ndarray) -> float:
        if self.rejoin == "predictive":
            return self._predicted_phase(t, state)
        if self.rejoin == "nearest":
            return nearest_orbit_phase(self.excite.target, pinned_state(state))  # type: ignore[arg-type]
        return float(self.rejoin)

    def _predicted_phase(self, t: float, state: np.ndarray) -> float:
        """``rejoin: predictive``: of the phases 2 pi k / `PREDICTIVE_PHASES`, the one whose next
        landing, simulated from the post-impact ``state`` at t [s], is nearest (`landing_distance`)
        the run's first landing; ``nearest``'s phase when none of them lands."""
        if self._first_landing is None:
            self._first_landing = np.array(state, dtype=float)
        best: tuple[float, float] | None = None
        for k in range(PREDICTIVE_PHASES):
            phase = 2.0 * math.pi * k / PREDICTIVE_PHASES
            traj = self._predicted_cycle(t, state, phase)
            if traj.outcome == BUDGET_EXCEEDED:  # the run's budget is spent: the run ends at its next step
                break
            landing = _landing(self.p, traj)
            if landing is not None:
                d = landing_distance(landing, self._first_landing)
                if best is None or d < best[0]:
                    best = (d, phase)
        if best is None:
            return nearest_orbit_phase(self.excite.target, pinned_state(state))  # type: ignore[arg-type]
        return best[1]

    def _predicted_landing(self, t: float, state: np.ndarray, phase: float) -> np.ndarray | None:
        """The post-impact state of the next landing after rejoining at ``phase`` at (t, ``state``)
        (`_predicted_cycle`); None if it does not land."""
        return _landing(self.p, self._predicted_cycle(t, state, phase))

    def _predicted_cycle(self, t: float, state: np.ndarray, phase: float) -> Trajectory:
        """The cycle after rejoining at ``phase`` at (t, ``state``) up to its next touchdown, simulated
        with a copy of this controller and the run's options with t_final = t + `PREDICTIVE_CYCLE_TIME`
        (the simulator's defaults for a controller that has not run). Started while the run runs, it is
        nested in it: its work counts against the run's budget."""
        from ..sim.hybrid import SimulationOptions, simulate

        cycle = HopController(
            _copy(self.excite), _copy(self.recover), self.tracker, self.n_max, self.coefficients,
            self.min_clearance, self.match_takeoff_acceleration, self.recovery_time,
            excitation_time=self.excitation_time, hops=1, gait="continuous", rejoin=phase, start="landed",
            stop_after_hops=True)
        run = self._run_options if self._run_options is not None else SimulationOptions(t_final=t)
        return simulate(self.p, cycle, state, replace(run, t_final=t + PREDICTIVE_CYCLE_TIME), t0=t)

    def _in_gait(self, failure: ControllerFailure) -> ControllerFailure:
        """The failure with the number of completed hops in its message (gaits only)."""
        if self.hops == 1:
            return failure
        return ControllerFailure(
            failure.outcome, f"hop {len(self.landings) + 1} of {self.hops} failed "
            f"({len(self.landings)} completed): {failure.message}", failure.reason,
        )

    def reference(self, t: float, mode: Mode) -> np.ndarray | None:
        if mode is Mode.FLIGHT and self._plan is not None:
            th2, dth2, _ = self.flight_reference.theta2_d(t)  # type: ignore[union-attr]
            return np.array([np.nan, th2, np.nan, dth2])
        if mode is Mode.FLIGHT and self._hold is not None:
            return np.array([np.nan, self._hold.theta2, np.nan, 0.0])
        return self.stance_at(t).reference(t, mode)

    def guards(self, mode: Mode) -> list[Guard]:
        return [] if mode is Mode.FLIGHT else self.stance_at(-math.inf).guards(mode)

    def compiled_law(self, mode: Mode) -> tuple | None:
        """(kernel, parameters) of the law now in force in ``mode``, for the compiled integrator.

        The tracker with the current plan's phase (`flight_reference`: its polynomial, or after the
        planned landing its extension) or the joint hold in flight, else the stance regulator in
        use; valid until the next ``on_transition`` / ``on_touchdown`` / ``on_law_change``. While
        a rest lasts it is the recovery law: the simulator ends the phase at the rest's end
        (`next_law_change`). None (the phase then runs on the reference integrator) before the
        first law is chosen.
        """
        from .laws import plan_law, tracker_law

        if mode is Mode.FLIGHT and self._plan is not None:
            return plan_law(self.tracker, self.flight_reference)
        if mode is Mode.FLIGHT and self._hold is not None:
            t = self.tracker
            return tracker_law(t.alpha1, t.alpha2, t.torque_limit, 0.0, 1.0, np.array([self._hold.theta2]))
        if self._law is None:
            return None
        return self._law.compiled_law(mode)


def _landing(p: RobotParameters, cycle: Trajectory) -> np.ndarray | None:
    """The post-impact state at the end of a one-hop ``cycle`` (`stop_after_hops`); None if it did not land."""
    from ..model.impact import impact_map

    if cycle.outcome != HOPS_COMPLETED:
        return None
    return impact_map(p, cycle.state[-1]).state


def _copy(law: StanceRegulator, entry_time: float | None = None) -> StanceRegulator:
    """A fresh regulator with ``law``'s design, target and limits (and its ``entry_time`` unless given)."""
    return StanceRegulator(law.p, law.design, law.target, torque_limit=law.torque_limit, singular_tol=law.singular_tol,
                           t_ref0=law.t_ref0, entry_time=law.entry_time if entry_time is None else entry_time)
