"""``torque_limit`` saturates both sides, in every law that honours it, on both paths (issue 19 item 16).

The laws with a limit: the stance regulator (`StanceRegulator`, every target), the computed-torque
flight tracker (`ComputedTorque`, following a flight phase or holding the joint), and the hop
controller, which runs them with the limit of the spec (its excitation, its recovery, the copies
it makes of them, its tracker); the constant law has none. Each is asked at a state where its
unsaturated torque lies far above +limit and at one where it lies far below -limit:

* directly: the Python law (the reference path's torque) and its compiled form (`twolink.control.laws`,
  the compiled path's torque) each give exactly +-limit;
* simulated on both integrators: every logged torque is +-limit, and the run is the run of
  `ConstantTorque` (+-limit) double for double, so the clipped torque is the one applied.

Checked by breaking the code: each clip made one-sided (upper or lower only, in `laws._regulator`,
`laws._tracker`, `StanceRegulator.__call__`, `ComputedTorque.torque`), and the limit dropped where
the hop controller copies a law, compiles its hold or a flight phase, or the spec is built, fails
some of these tests.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from twolink.control.base import ConstantTorque
from twolink.control.leg_motion import TrackedPolynomial
from twolink.control.tracker import ComputedTorque
from twolink.control.hop import HopController
from twolink.control.laws import plan_law
from twolink.control.stance import Approach, StanceRegulator, design_regulator
from twolink.control.zero_dynamics import equilibrium, make_orbit
from twolink.experiment.build import build
from twolink.experiment.loader import validate_mapping
from twolink.model.parameters import RobotParameters
from twolink.model.state import Mode
from twolink.sim.compiled import LAW_OUT_SIZE
from twolink.sim.hybrid import SimulationOptions, simulate

P = RobotParameters()
PHI = math.pi - 0.5
EQ = equilibrium(P, PHI)
DESIGN = design_regulator(P, EQ, [-5.0] * 4)
ORBIT = make_orbit(P, PHI, 0.54, 2.7, allow_under_ground=True)
LIMIT = 5.0  # [N m]; every unsaturated torque below is at least 3 times as large
OPTIONS = SimulationOptions(t_final=0.01, max_step=0.01, sample_rate=1000.0)
METHODS = ("compiled", "RK45")


class Tracking:
    """The tracker following one phase of a flight, as the hop controller runs it in a planned flight
    (`HopController.__call__` and `compiled_law` in flight)."""

    def __init__(self, tracker: ComputedTorque, phase: TrackedPolynomial) -> None:
        self.tracker, self.phase = tracker, phase

    def __call__(self, t: float, state: np.ndarray, mode: Mode) -> float:
        return self.tracker.torque(P, self.phase, t, state)

    def compiled_law(self, mode: Mode) -> tuple:
        return plan_law(self.tracker, self.phase)


def _stance_state(side: int) -> np.ndarray:
    s = EQ.state()
    s[2] += 0.3 * side  # leaning: the regulators push back (those entering smoothly too, by their alpha(x))
    return s


def _flight_state(side: int) -> np.ndarray:
    s = EQ.state()
    s[1], s[6], s[7] = 0.5, 3.0 * side, -9.0 * side  # in the air, theta2 turning: the tracker pushes against it
    return s


def _regulator(target):
    return lambda limit: StanceRegulator(P, DESIGN, target, torque_limit=limit)


def _hop(**kw):
    def make(limit):
        return HopController(StanceRegulator(P, DESIGN, ORBIT, torque_limit=limit),
                             StanceRegulator(P, DESIGN, EQ, torque_limit=limit), ComputedTorque(torque_limit=limit), **kw)
    return make


def _tracking(limit):
    phase = TrackedPolynomial(0.0, 0.4, np.array([EQ.theta2, 2.0]))  # theta2_d rising at 5 rad/s
    return Tracking(ComputedTorque(torque_limit=limit), phase)


def _spec(**controller):
    spec = validate_mapping({"name": "limit", "initial": {"equilibrium": True},
                             "controller": {"torque_limit": LIMIT, **controller}}, "limit.yaml")
    return lambda limit: build(spec if limit is not None else spec.model_copy(update={
        "controller": spec.controller.model_copy(update={"torque_limit": None})})).controller


#: name -> (controller factory of the limit, state of the side (+1: torque above +limit), mode)
CASES = {
    "regulator_orbit": (_regulator(ORBIT), _stance_state, Mode.STANCE),
    "regulator_equilibrium": (_regulator(EQ), _stance_state, Mode.STANCE),
    "regulator_approach": (_regulator(Approach(EQ, 0.0, EQ.state()[2:6] + [0.3, -0.3, 0.0, 0.0], 0.25)),
                           _stance_state, Mode.STANCE),
    "regulator_orbit_entry": (lambda limit: StanceRegulator(P, DESIGN, ORBIT, torque_limit=limit, entry_time=0.3),
                              _stance_state, Mode.STANCE),
    "tracker_flight_phase": (_tracking, _flight_state, Mode.FLIGHT),
    "hop_excitation": (_hop(), _stance_state, Mode.STANCE),
    "hop_excitation_entry": (_hop(excitation_time=0.3), _stance_state, Mode.STANCE),  # its own copy
    "hop_recovery": (_hop(start="landed"), _stance_state, Mode.STANCE),
    "hop_recovery_entry": (_hop(start="landed", recovery_time=0.3), _stance_state, Mode.STANCE),  # its copy
    "hop_flight_hold": (_hop(), _flight_state, Mode.FLIGHT),
    "spec_regulator": (_spec(type="regulator"), _stance_state, Mode.STANCE),
    "spec_hop_flight_hold": (_spec(type="hop", orbit={"amplitude": 0.54, "phase": 2.7, "allow_under_ground": True}),
                             _flight_state, Mode.FLIGHT),
}


def _started(make, limit, state, mode):
    """The controller as the simulator has it at the start of a run at ``state`` in ``mode``."""
    c = make(limit)
    for hook, args in (("on_start", (0.0, state)), ("on_transition", (0.0, state, None, mode))):
        if hasattr(c, hook):
            getattr(c, hook)(*args)
    return c


def _compiled(c, state, mode) -> float:
    kernel, lp = c.compiled_law(mode)
    out = np.empty(LAW_OUT_SIZE)
    return kernel(P.array, lp, 0.0, np.ascontiguousarray(state, dtype=float), out)


@pytest.mark.parametrize("side", [1, -1], ids=["upper", "lower"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_each_law_clips_its_torque_to_exactly_the_limit_on_both_paths(case, side):
    make, state_of, mode = CASES[case]
    s = state_of(side)
    free = _started(make, None, s, mode)
    for unsaturated in (free(0.0, s, mode), _compiled(free, s, mode)):
        assert side * unsaturated > 3 * LIMIT, unsaturated  # far beyond the limit, on this side
    limited = _started(make, LIMIT, s, mode)
    assert limited(0.0, s, mode) == side * LIMIT  # the reference path's torque
    assert _compiled(limited, s, mode) == side * LIMIT  # the compiled path's torque


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("side", [1, -1], ids=["upper", "lower"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_a_run_logs_and_applies_the_clipped_torque(case, side, method):
    make, state_of, mode = CASES[case]
    s = state_of(side)
    options = replace(OPTIONS, method=method)
    tr = simulate(P, make(LIMIT), s, options)
    ref = simulate(P, ConstantTorque(side * LIMIT), s, options)
    assert tr.outcome == ref.outcome == "completed" and (tr.mode[0] is Mode.FLIGHT) == (mode is Mode.FLIGHT)
    assert len(tr.t) >= 11 and np.all(tr.u == side * LIMIT)
    np.testing.assert_array_equal(tr.t, ref.t)
    np.testing.assert_array_equal(tr.state, ref.state)  # the same torque in the dynamics, to the last bit


def test_the_spec_limit_reaches_every_law_of_the_hop_controller():
    hop = _spec(type="hop", orbit={"amplitude": 0.54, "phase": 2.7, "allow_under_ground": True})(LIMIT)
    assert hop.excite.torque_limit == hop.recover.torque_limit == hop.tracker.torque_limit == LIMIT
