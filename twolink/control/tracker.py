"""The flight tracker (Section 2.2): computed torque that makes theta2 follow theta2_d(t), e'' + alpha1 e' + alpha2 e = 0.

The hop controller hands it the phase of the flight plan in force (`twolink.control.flight`,
`twolink.control.leg_motion.TrackedPolynomial`); the compiled path runs the same law from
`twolink.control.laws.plan_law`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..model.contact import flight_joint_response
from ..model.parameters import RobotParameters

if TYPE_CHECKING:
    from .flight import FlightPlan
    from .leg_motion import TrackedPolynomial

__all__ = ["ComputedTorque"]


@dataclass(frozen=True)
class ComputedTorque:
    """Computed-torque tracking of theta2_d in flight: e'' + alpha1 e' + alpha2 e = 0 (Section 2.2).

    The flight dynamics are affine in u, theta2'' = f(x) + g(x) u; the torque
    u = (theta2_d'' - alpha1 e' - alpha2 e - f) / g linearizes the joint's error dynamics.
    Defaults alpha1 = 10, alpha2 = 25 put both error poles at -5 1/s.
    """

    alpha1: float = 10.0
    alpha2: float = 25.0
    torque_limit: float | None = None

    def torque(self, p: RobotParameters, plan: FlightPlan | TrackedPolynomial, t: float, state: np.ndarray) -> float:
        """Joint torque [N m] tracking ``plan.theta2_d(t)``, saturated at ``torque_limit`` when one is set.

        The hop controller passes the phase in force (`FlightPlan.polynomial` or `FlightPlan.extension`).
        """
        f, g = flight_joint_response(p, state)
        th, dth, ddth = plan.theta2_d(t)
        e, de = state[3] - th, state[7] - dth
        u = (ddth - self.alpha1 * de - self.alpha2 * e - f) / g
        if self.torque_limit is not None:
            u = min(max(u, -self.torque_limit), self.torque_limit)
        return u
