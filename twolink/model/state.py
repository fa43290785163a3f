"""Layout of the hybrid state vector and the contact modes.

The state is always the 8-vector ``(x, y, theta1, theta2, dx, dy, dtheta1, dtheta2)``
with ``(x, y)`` the foot position [m], ``theta1`` the angle of link 1 from the upward
vertical (counter-clockwise positive) and ``theta2`` the interior joint angle
(``pi`` = straight) [rad]; rates in m/s and rad/s.
"""

from __future__ import annotations

from enum import Enum

import numpy as np

X, Y, THETA1, THETA2, DX, DY, DTHETA1, DTHETA2 = range(8)
STATE_NAMES = ("x", "y", "theta1", "theta2", "dx", "dy", "dtheta1", "dtheta2")
STATE_SIZE = 8


class Mode(str, Enum):
    """Contact mode of the foot."""

    STANCE = "stance"  # foot pinned: the Acrobot
    SLIDE = "slide"  # foot on the ground, moving in x, dynamic friction
    FLIGHT = "flight"  # foot off the ground, four free coordinates

    def __str__(self) -> str:
        return self.value


#: Integer codes of the modes in compiled code (`twolink.model.contact.mode_dynamics_kernel`).
STANCE_CODE, SLIDE_CODE, FLIGHT_CODE = 0, 1, 2
MODE_CODE = {Mode.STANCE: STANCE_CODE, Mode.SLIDE: SLIDE_CODE, Mode.FLIGHT: FLIGHT_CODE}


def make_state(
    x: float = 0.0,
    y: float = 0.0,
    theta1: float = 0.0,
    theta2: float = np.pi,
    dx: float = 0.0,
    dy: float = 0.0,
    dtheta1: float = 0.0,
    dtheta2: float = 0.0,
) -> np.ndarray:
    """Build a state vector from named components."""
    return np.array([x, y, theta1, theta2, dx, dy, dtheta1, dtheta2], dtype=float)
