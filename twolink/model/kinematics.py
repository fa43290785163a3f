"""Kinematics of the three point masses (closed form, SI units).

Convention (``shared/notes/model.md``): foot at ``(x, y)``;
joint = foot + l1 (-sin theta1, cos theta1);
tip = joint + l2 (sin(theta1 + theta2), -cos(theta1 + theta2)).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .jit import jit
from .parameters import RobotParameters


class MassPositions(NamedTuple):
    """Positions [m] of foot, joint, tip and centre of mass, each shape (2,) or (2, N)."""

    foot: np.ndarray
    joint: np.ndarray
    tip: np.ndarray
    com: np.ndarray


def positions(p: RobotParameters, q: np.ndarray) -> MassPositions:
    """Positions of the three masses and the centre of mass.

    ``q`` is ``(x, y, theta1, theta2, ...)``; trailing entries (rates) are ignored, and
    ``q`` may be 2-D of shape (>=4, N) to evaluate many samples at once.
    """
    x, y, th1, th2 = q[0], q[1], q[2], q[3]
    foot = np.array([x, y])
    joint = foot + p.l1 * np.array([-np.sin(th1), np.cos(th1)])
    tip = joint + p.l2 * np.array([np.sin(th1 + th2), -np.cos(th1 + th2)])
    com = (p.m1 * foot + p.m2 * joint + p.m3 * tip) / p.total_mass
    return MassPositions(foot, joint, tip, com)


def velocities(p: RobotParameters, state: np.ndarray) -> MassPositions:
    """Velocities [m/s] of the three masses and the centre of mass (same layout as `positions`)."""
    th1, th2 = state[2], state[3]
    w1, w2 = state[6], state[7]
    w12 = w1 + w2
    foot = np.array([state[4], state[5]])
    joint = foot + p.l1 * w1 * np.array([-np.cos(th1), -np.sin(th1)])
    tip = joint + p.l2 * w12 * np.array([np.cos(th1 + th2), np.sin(th1 + th2)])
    com = (p.m1 * foot + p.m2 * joint + p.m3 * tip) / p.total_mass
    return MassPositions(foot, joint, tip, com)


def accelerations(p: RobotParameters, state: np.ndarray, ddq: np.ndarray) -> MassPositions:
    """Accelerations [m/s^2] of the three masses and the centre of mass (same layout as `positions`).

    ``ddq`` is (x'', y'', theta1'', theta2'') at ``state`` (for example the last four entries of
    a mode's state derivative, `twolink.model.contact.mode_dynamics`); both may be 2-D, one
    column per sample.
    """
    th1, th12 = state[2], state[2] + state[3]
    w1, w12 = state[6], state[6] + state[7]
    a1, a12 = ddq[2], ddq[2] + ddq[3]
    foot = np.array([ddq[0], ddq[1]])
    c1, s1, c12, s12 = np.cos(th1), np.sin(th1), np.cos(th12), np.sin(th12)
    joint = foot + p.l1 * np.array([-a1 * c1 + w1**2 * s1, -a1 * s1 - w1**2 * c1])
    tip = joint + p.l2 * np.array([a12 * c12 - w12**2 * s12, a12 * s12 + w12**2 * c12])
    com = (p.m1 * foot + p.m2 * joint + p.m3 * tip) / p.total_mass
    return MassPositions(foot, joint, tip, com)


@jit
def joint_tip_heights(l1: float, l2: float, y, theta1, theta2):
    """Heights [m] of the joint and the tip for foot height ``y`` (floats or arrays; compiled)."""
    y_joint = y + l1 * np.cos(theta1)
    y_tip = y_joint - l2 * np.cos(theta1 + theta2)
    return y_joint, y_tip


def heights(p: RobotParameters, q: np.ndarray) -> tuple[float, float, float]:
    """Heights above the ground [m] of foot, joint and tip (``q`` may be (>=4,) or (>=4, N))."""
    y, th1, th2 = q[1], q[2], q[3]
    if np.ndim(y) == 0:
        y_joint, y_tip = joint_tip_heights(p.l1, p.l2, float(y), float(th1), float(th2))
    else:  # the same function, uncompiled: numpy evaluates it on the arrays
        y_joint, y_tip = joint_tip_heights.py_func(p.l1, p.l2, np.asarray(y), np.asarray(th1), np.asarray(th2))
    return y, y_joint, y_tip
