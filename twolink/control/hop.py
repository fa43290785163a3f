"""The hopping controller: excite on an orbit, plan and track the flight, recover at the equilibrium.

Phases (Section 3.2): before the first take-off the stance regulator follows an orbit of
Eqs. 1-4; at every take-off a `FlightPlan` is made (Eqs. 5-6) and tracked by computed
torque; after touchdown the regulator steers to the equilibrium (w = the equilibrium
point, as in the paper's Figure 7) or, with ``recovery_time`` > 0, along an `Approach`
that leaves the landing state smoothly.
"""

from __future__ import annotations

import numpy as np

from ..model.contact import flight_dynamics
from ..model.state import Mode
from ..sim.events import Guard
from ..sim.controller import ControllerFailure
from .flight import ComputedTorque, FlightPlan, plan_flight
from .stance import Approach, StanceRegulator, pinned_state, wrap_angle
from .zero_dynamics import Equilibrium

#: A touchdown earlier than this fraction of the planned flight counts as the foot reaching the
#: ground before the planned landing (integration and tracking errors shift the landing slightly).
EARLY_TOUCHDOWN_FRACTION = 1e-3


class HopController:
    """u(t, state, mode) for one or more hops.

    Parameters
    ----------
    excite : StanceRegulator
        Regulator following the exciting orbit until the first take-off.
    recover : StanceRegulator
        Regulator toward the equilibrium after a landing.
    tracker : ComputedTorque
        Flight tracker gains.
    n_max : int
        Largest |n| searched in Eq. 6.
    coefficients : int
        Number of bump coefficients of theta2_d (see `plan_flight`).
    min_clearance : float
        Clearance [m] a flight plan must keep (see `twolink.control.flight.clearance_margins`).
    recovery_time : float
        0 (the paper): after landing the regulator steers straight to the equilibrium. > 0: its
        reference starts at the landing state and settles on the equilibrium with this time
        constant [s] (`Approach`), which avoids the torque jump that can throw the foot off.
    match_takeoff_acceleration : bool
        Plan theta2_d with the joint acceleration of the last stance torque at take-off, so the
        torque is continuous there (otherwise it jumps to whatever the plan's curvature needs).
    """

    def __init__(
        self, excite: StanceRegulator, recover: StanceRegulator, tracker: ComputedTorque,
        n_max: int = 3, coefficients: int = 1, min_clearance: float = 0.01,
        match_takeoff_acceleration: bool = True, recovery_time: float = 0.0,
    ):
        self.p = excite.p
        self.excite, self.recover, self.tracker, self.n_max = excite, recover, tracker, n_max
        self.coefficients, self.min_clearance = coefficients, min_clearance
        self.match_takeoff_acceleration = match_takeoff_acceleration
        self.recovery_time = recovery_time
        self.plans: list[FlightPlan] = []
        self.landings: list[float] = []
        self._plan: FlightPlan | None = None
        self._recovery: StanceRegulator | None = None  # the soft-landing regulator, when in use

    def reset(self) -> None:
        """Forget earlier runs (the simulator calls this through ``on_transition`` at the start)."""
        self.plans, self.landings, self._plan, self._recovery = [], [], None, None

    @property
    def stance(self) -> StanceRegulator:
        """The excitation regulator until the first take-off, the recovery regulator after it."""
        if not self.plans:
            return self.excite
        return self._recovery or self.recover

    def __call__(self, t: float, state: np.ndarray, mode: Mode) -> float:
        if mode is Mode.FLIGHT and self._plan is not None:
            return self.tracker.torque(self.p, self._plan, t, state)
        return self.stance(t, state, mode)

    def on_transition(self, t: float, state: np.ndarray, before: Mode | None, after: Mode) -> None:
        if before is None:  # the start of a run
            self.reset()
        if before is not Mode.FLIGHT and after is Mode.FLIGHT:  # a take-off from the ground
            acc0 = None
            if self.match_takeoff_acceleration and before is not None:
                u = self.stance(t, state, before)  # the torque just before take-off
                acc0 = float(flight_dynamics(self.p, state, u)[0][7])
            self._plan = plan_flight(
                self.p, t, state, self.n_max, self.coefficients, self.min_clearance, acc0,
                max_torque=self.tracker.torque_limit,
            )
            self.plans.append(self._plan)

    def on_touchdown(self, t: float, state: np.ndarray) -> None:
        """Landing of a planned flight: check its time, switch to the recovery regulator."""
        if self._plan is None:  # touching down again after a bounce
            return
        early = self._plan.t_landing - t
        if early > EARLY_TOUCHDOWN_FRACTION * self._plan.T:
            raise ControllerFailure(
                "fell", f"the foot reached the ground at t = {t:.6g} s, {early:.4g} s before the planned landing",
                "early_touchdown",
            )
        self.landings.append(t)
        self._plan = None
        if self.recovery_time > 0.0:
            self._recovery = self._approach_from(t, state)

    def _approach_from(self, t: float, state: np.ndarray) -> StanceRegulator:
        """The recovery regulator with an `Approach` reference from the landing state."""
        base = self.recover
        eq = base.target if isinstance(base.target, Equilibrium) else base.target.equilibrium
        x = pinned_state(state).astype(float)
        x[0:2] = np.array([eq.theta1, eq.theta2]) + wrap_angle(x[0:2] - [eq.theta1, eq.theta2])
        return StanceRegulator(
            base.p, base.design, Approach(eq, t, x, self.recovery_time),
            torque_limit=base.torque_limit, singular_tol=base.singular_tol,
        )

    def reference(self, t: float, mode: Mode) -> np.ndarray | None:
        if mode is Mode.FLIGHT and self._plan is not None:
            th2, dth2, _ = self._plan.theta2_d(t)
            return np.array([np.nan, th2, np.nan, dth2])
        return self.stance.reference(t, mode)

    def guards(self, mode: Mode) -> list[Guard]:
        return [] if mode is Mode.FLIGHT else self.stance.guards(mode)
