"""The controller protocol the simulator calls, and the failure a controller may raise.

A controller is a callable ``u = controller(t, state, mode)`` returning the joint
torque [N m]. It may also provide

* ``on_start(t, state)`` — called first at the start of a run, before any torque is asked
  (a controller used for an earlier run forgets it here); it should not fail;
* ``on_transition(t, state, mode_before, mode_after)`` — called by the simulator at
  each mode change (the flight planner plans here); it may raise `ControllerFailure`;
* ``on_touchdown(t, state)`` — called at a touchdown with the post-impact state, before the
  simulator chooses the contact mode with the controller's torque (so a controller that
  changes its law at landing is consulted with its landing law);
* ``reference(t, mode)`` — the desired ``(theta1, theta2, dtheta1, dtheta2)`` or ``None``,
  recorded alongside the trajectory;
* ``guards(mode)`` — extra terminal guards (`twolink.sim.events.Guard`) for a phase;
* ``next_law_change()`` and ``on_law_change(t, state)`` — the time [s] of a scheduled change
  of the torque law (or None), where the simulator ends the integration interval (the torque
  jumps there), and the call that makes the change there; the law before it acts up to and
  including that time;
* ``compiled_law(mode)`` — ``(law, parameters)``: the same torque law in compiled form for
  the compiled integrator (`twolink.sim.compiled`), valid until the next ``on_transition`` /
  ``on_touchdown`` / ``on_law_change``; ``law`` is a numba function of signature `LAW_SIGNATURE`,
  ``u = law(pa, lp, t, state, out)`` (see `twolink.sim.compiled` for ``out``). Without it
  (or when it returns None) the phase runs on the scipy reference integrator.

The protocol lives with the simulator (the layer that calls it) so that the simulator does
not import the controllers above it; `twolink.control` implements it.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..model.state import Mode

__all__ = ["Controller", "ControllerFailure", "LAW_SIGNATURE", "LAW_OUT_SIZE", "law_signature"]

#: Length of a law's ``out`` array: reference (4), the law's guard value, a failure flag.
LAW_OUT_SIZE = 6


@lru_cache(maxsize=None)
def law_signature() -> Any:
    """numba signature of a compiled control law: u = law(pa, lp, t, state, out), all arrays float64 contiguous.

    Built on first use (it imports numba); also the module attribute ``LAW_SIGNATURE``.
    """
    from numba import types

    f8 = types.float64[::1]
    return types.float64(f8, f8, types.float64, f8, f8)


def __getattr__(name: str) -> Any:
    if name == "LAW_SIGNATURE":  # built lazily, so that importing the protocol does not import numba
        return law_signature()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
    """``u = controller(t, state, mode)``: the joint torque [N m] at time t [s] in ``mode``."""

    def __call__(self, t: float, state: np.ndarray, mode: Mode) -> float: ...
