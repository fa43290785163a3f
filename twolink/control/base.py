"""Controller interface and the trivial controllers.

A controller is a callable ``u = controller(t, state, mode)`` returning the joint
torque [N m]. It may also provide

* ``on_transition(t, state, mode_before, mode_after)`` — called by the simulator at
  each mode change (the flight planner plans here); it may raise `ControllerFailure`;
* ``on_touchdown(t, state)`` — called at a touchdown with the post-impact state, before the
  simulator chooses the contact mode with the controller's torque (so a controller that
  changes its law at landing is consulted with its landing law);
* ``reference(t, mode)`` — the desired ``(theta1, theta2, dtheta1, dtheta2)`` or ``None``,
  recorded alongside the trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..model.state import Mode


class ControllerFailure(Exception):
    """A controller cannot continue; the simulation ends with ``outcome``.

    Examples: ``controller_singular`` (decoupling term near zero),
    ``no_drift_cancellation`` (Eq. 6 has no solution). ``reason`` is a short machine-readable
    cause (e.g. ``eq6_no_solution``, ``no_clear_leg_motion``).
    """

    def __init__(self, outcome: str, message: str, reason: str = "") -> None:
        super().__init__(message)
        self.outcome = outcome
        self.message = message
        self.reason = reason


@runtime_checkable
class Controller(Protocol):
    def __call__(self, t: float, state: np.ndarray, mode: Mode) -> float: ...


@dataclass(frozen=True)
class ZeroTorque:
    """u = 0: the passive robot."""

    def __call__(self, t: float, state: np.ndarray, mode: Mode) -> float:
        return 0.0


@dataclass(frozen=True)
class ConstantTorque:
    """u = torque [N m] at all times and in every mode."""

    torque: float

    def __call__(self, t: float, state: np.ndarray, mode: Mode) -> float:
        return self.torque
