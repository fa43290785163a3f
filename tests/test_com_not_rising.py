"""``no_drift_cancellation`` because ``com_not_rising``: a take-off with the centre of mass falling.

A robot standing near the equilibrium but moving (dtheta1 = -1.6 rad/s, as after a push; its
centre of mass is going down) under a regulator with poles -3: its torque, smooth throughout,
makes the foot slide at t = 0.022 s, and at t = 0.039 s the normal force falls to zero while
the centre of mass is still moving down, so the foot leaves the ground. The flight of
Eqs. 5-6 lasts T = 2 v_y / g, which is not positive: there is no flight to plan. (Found by a
search over starting angles and rates; since the start-in-air change a start that leaves the
ground at once is ``thrown_off`` instead, so only a take-off after the start reaches this.)
"""

from __future__ import annotations

import re

import numpy as np
import pytest

import twolink
from helpers import point_kinematics

PUSHED = {
    "name": "pushed",
    "initial": {"theta1": 0.82, "theta2": 0.93, "dtheta1": -1.6, "dtheta2": 0.48},
    "controller": {"type": "hop", "orbit": {"amplitude": 0.45, "phase": 1.38, "allow_under_ground": True},
                   "poles": [-3, -3, -3, -3]},
    "simulation": {"t_final": 1.5},
    "expect": [{"metric": "outcome", "equals": "no_drift_cancellation"}],
}


@pytest.mark.parametrize("method", ["compiled", "RK45"])
def test_a_take_off_with_the_centre_of_mass_falling(method: str) -> None:
    result = twolink.run({**PUSHED, "simulation": {"t_final": 1.5, "method": method, "sample_rate": 2000.0}})
    assert (result.outcome, result.metrics["reason"]) == ("no_drift_cancellation", "com_not_rising")
    assert result.passed
    kinds = [(e["kind"], e["mode_before"], e["mode_after"]) for e in result.events]
    assert kinds[-1] == ("liftoff", "slide", "flight")
    assert ("cone_exit", "stance", "slide") in kinds[:-1]  # it slid before
    end = result.events[-1]
    state = np.array(end["state"], dtype=float)
    p = result.params
    # the centre of mass velocity, from the hand-written kinematics of the notes' point masses
    _, (vf, vj, vt) = point_kinematics(p, state)
    vy_com = (p.m1 * vf[1] + p.m2 * vj[1] + p.m3 * vt[1]) / (p.m1 + p.m2 + p.m3)
    assert state[1] == 0.0 and state[5] == 0.0  # the foot leaves from the ground, at rest vertically
    assert -0.08 < vy_com < -0.06
    shown = float(re.search(r"v_y = (\S+) m/s", result.message).group(1))
    assert shown == pytest.approx(vy_com, rel=5e-3)
    assert f"t = {end['t']:.6g} s" in result.message
    # the normal force had fallen to zero at the take-off (the row before the event)
    table = result.trajectory
    t, fy, mode = (table[c].to_numpy() for c in ("t", "Fy", "mode"))
    before = np.flatnonzero((t == end["t"]) & (mode == "slide"))
    assert before.size == 1
    weight = (p.m1 + p.m2 + p.m3) * p.g
    assert abs(fy[before[0]]) < 1e-6 * weight
    assert fy[: before[0]].min() >= -1e-6 * weight
    # no torque jump lifts it (a jump of the regulator's wrapped error would): under 2 N m per 0.5 ms
    assert np.abs(np.diff(table["u"].to_numpy()[: before[0] + 1])).max() < 2.0
