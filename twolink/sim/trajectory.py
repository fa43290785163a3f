"""The simulation result: sampled trajectory, phase transitions and the outcome."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.state import Mode


@dataclass(frozen=True)
class Event:
    """A located event of the hybrid simulation.

    Attributes
    ----------
    t : float
        Time [s].
    kind : str
        ``cone_exit``, ``slip_stop``, ``liftoff``, ``touchdown``, ``fell``, ``start`` ...
    mode_before, mode_after : Mode or None
        Contact modes on either side (``mode_after`` is None when the run ends).
    state : ndarray
        State at the event (after any impact map when ``kind == "touchdown"``).
    detail : dict
        Extra facts (impulse, slip direction, which mass fell ...).
    """

    t: float
    kind: str
    mode_before: Mode | None
    mode_after: Mode | None
    state: np.ndarray
    detail: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {
            "t": float(self.t),
            "kind": self.kind,
            "mode_before": None if self.mode_before is None else self.mode_before.value,
            "mode_after": None if self.mode_after is None else self.mode_after.value,
            "state": [float(v) for v in self.state],
            **({"detail": self.detail} if self.detail else {}),
        }


@dataclass
class Trajectory:
    """Sampled hybrid trajectory (output samples plus a sample each side of every event).

    Attributes
    ----------
    t : ndarray (N,)
        Sample times [s], non-decreasing (equal times on either side of an event).
    state : ndarray (N, 8)
        ``(x, y, theta1, theta2, dx, dy, dtheta1, dtheta2)`` [m, rad, m/s, rad/s].
    mode : list of Mode (N,)
    u : ndarray (N,)
        Joint torque [N m].
    force : ndarray (N, 2)
        Ground reaction force (Fx, Fy) on the foot [N]; zero in flight.
    reference : ndarray (N, 4)
        Controller reference (theta1, theta2, dtheta1, dtheta2); NaN where none.
    events : list of Event
    outcome : str
        ``completed`` (t_final reached), ``fell``, ``chattering``, ``controller_singular``, ...
    message : str
        Human-readable explanation of the outcome.
    reason : str
        Short machine-readable cause of a controller failure ("" otherwise).
    """

    t: np.ndarray
    state: np.ndarray
    mode: list[Mode]
    u: np.ndarray
    force: np.ndarray
    reference: np.ndarray
    events: list[Event]
    outcome: str
    message: str = ""
    reason: str = ""

    def __len__(self) -> int:
        return len(self.t)

    def transitions(self) -> list[Event]:
        """Events that change the contact mode."""
        return [
            e
            for e in self.events
            if e.mode_after is not None and e.mode_before is not None and e.mode_after != e.mode_before
        ]

    def time_in_mode(self, mode: Mode) -> float:
        """Total simulated time spent in ``mode`` [s]."""
        modes = self.mode
        dt = np.diff(self.t)
        return float(sum(d for d, m in zip(dt, modes[:-1]) if m is mode))
