"""The trivial controllers (zero and constant torque); the protocol is `twolink.sim.controller`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.state import Mode
from ..sim.controller import Controller, ControllerFailure

__all__ = ["Controller", "ControllerFailure", "ZeroTorque", "ConstantTorque"]


@dataclass(frozen=True)
class ZeroTorque:
    """u = 0: the passive robot."""

    def __call__(self, t: float, state: np.ndarray, mode: Mode) -> float:
        return 0.0

    def compiled_law(self, mode: Mode) -> tuple:
        """(kernel, parameters) for the compiled integrator (`twolink.control.laws`)."""
        from .laws import constant_law

        return constant_law(0.0)


@dataclass(frozen=True)
class ConstantTorque:
    """u = torque [N m] at all times and in every mode."""

    torque: float

    def __call__(self, t: float, state: np.ndarray, mode: Mode) -> float:
        return self.torque

    def compiled_law(self, mode: Mode) -> tuple:
        """(kernel, parameters) for the compiled integrator (`twolink.control.laws`)."""
        from .laws import constant_law

        return constant_law(self.torque)
