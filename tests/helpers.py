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
