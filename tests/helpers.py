"""Shared test material: small spec texts and an independent hand-written kinematics."""

from __future__ import annotations

import math

import numpy as np

from twolink.model.parameters import RobotParameters

FORCES_SPEC = """\
name: forces
kind: orbit_forces
initial: {equilibrium: true}
controller: {type: regulator}
analysis:
  amplitudes: [0.15, 0.35]
  scan: {min: 0.05, max: 0.45, steps: 9}
"""

SWEEP_SPEC = """\
name: masses
kind: sweep
initial: {y: 0.1, theta1: 0.81, theta2: 1.02}
controller: {type: zero}
simulation: {t_final: 0.2}
sweep: {parameter: robot.m1, values: [2.0, 4.0]}
outputs: {recording: false}
"""


DROP_SPEC = """\
name: drop
initial: {y: 0.3, theta1: 0.81, theta2: 1.02}
controller: {type: zero}
simulation: {t_final: 0.3}
outputs: {recording: false}
"""

#: A short drop that writes only spec, summary and dataset (input-handling tests that need a run).
QUICK_DROP_SPEC = """\
name: drop
initial: {y: 0.1, theta1: 0.81, theta2: 1.02}
controller: {type: zero}
simulation: {t_final: 0.2}
outputs: {recording: false, report: false}
"""

#: The drop with an expectation that holds (it falls at t = 0.3986 s).
DROP_SPEC_EXPECTING = DROP_SPEC + """\
expect:
  - {metric: t_end, min: 0.29}
"""


#: The passive drop as a map (it flies, lands and falls within 0.35 s): a cheap point; add a ``grid``.
DROP_MAP_BASE = {
    "name": "dropmap",
    "kind": "map",
    "initial": {"y": 0.1, "theta1": 0.81, "theta2": 1.02},
    "controller": {"type": "zero"},
    "simulation": {"t_final": 0.15},
    "outputs": {"recording": False},
}

#: A hop controller as a map (the orbit of the paper's Section 3.2); add a ``grid``. One point of it
#: (amplitude 0.54, phase 2.7) takes off within 1 s, so the map has a paper-like hop and its command.
HOP_MAP_BASE = {
    "name": "hopmap",
    "kind": "map",
    "initial": {"equilibrium": True},
    "controller": {"type": "hop", "phi": "pi - 0.5",
                   "orbit": {"amplitude": 0.54, "phase": 2.7, "allow_under_ground": True}},
    "simulation": {"t_final": 1.0},
    "outputs": {"recording": False},
}


def point_kinematics(p: RobotParameters, s: np.ndarray):
    """Positions and velocities of foot, joint and tip (model-notes convention), written out by hand."""
    x, y, t1, t2, dx, dy, w1, w2 = s
    foot = np.array([x, y])
    joint = foot + p.l1 * np.array([-math.sin(t1), math.cos(t1)])
    tip = joint + p.l2 * np.array([math.sin(t1 + t2), -math.cos(t1 + t2)])
    vf = np.array([dx, dy])
    vj = vf + p.l1 * w1 * np.array([-math.cos(t1), -math.sin(t1)])
    vt = vj + p.l2 * (w1 + w2) * np.array([math.cos(t1 + t2), math.sin(t1 + t2)])
    return (foot, joint, tip), (vf, vj, vt)


def cross2(a, b) -> float:
    """z-component of the 2-D cross product a x b."""
    return float(a[0] * b[1] - a[1] * b[0])


def point_momenta(p: RobotParameters, s: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(linear momentum, angular momentum about ``point``, angular momentum of the tip about the joint).

    Written out from `point_kinematics`: the balances an impulsive foot impact must satisfy.
    """
    rs, vs = point_kinematics(p, s)
    ms = (p.m1, p.m2, p.m3)
    P = sum(m * v for m, v in zip(ms, vs))
    L = sum(m * cross2(r - point, v) for m, r, v in zip(ms, rs, vs))
    return P, L, p.m3 * cross2(rs[2] - rs[1], vs[2])


def sticking_impulse(p: RobotParameters, pre: np.ndarray) -> np.ndarray:
    """Foot impulse (Lx, Ly) [N s] that stops the foot, from the momentum balances alone.

    Angular momentum about the contact point and of the tip about the joint are conserved
    through the impact; with the foot at rest afterwards they fix the post-impact rates, and the
    impulse is the change of linear momentum.
    """
    foot = pre[:2].copy()
    P0, L0, L30 = point_momenta(p, pre, foot)

    def residuals(w):
        post = pre.copy()
        post[4:6] = 0.0
        post[6:8] = w
        _, L, L3 = point_momenta(p, post, foot)
        return np.array([L - L0, L3 - L30])

    r0 = residuals(np.zeros(2))  # affine in w: three evaluations solve it exactly
    A = np.column_stack([residuals(np.array([1.0, 0.0])) - r0, residuals(np.array([0.0, 1.0])) - r0])
    post = pre.copy()
    post[4:6] = 0.0
    post[6:8] = np.linalg.solve(A, -r0)
    return point_momenta(p, post, foot)[0] - P0


def energy_independent(p: RobotParameters, s: np.ndarray) -> float:
    """Kinetic + potential energy [J] of the three point masses, from `point_kinematics`."""
    rs, vs = point_kinematics(p, s)
    ms = (p.m1, p.m2, p.m3)
    return sum(0.5 * m * v @ v + m * p.g * r[1] for m, r, v in zip(ms, rs, vs))
